"""pcckit.sim: simulation: the PCC and rod plants with their motors and sensors (`plant`,
`rod_plant`), the controllers (`control`), closed-loop runs (`simulate`) and calibration data
from the plants (`collect`)."""
