"""The paper's Algorithms 1 and 2 as its authors ran them, one source for the Python solvers, the
C runtime (codegen writes them into pcc_model.h as PCC_PAPER_*) and the experiments.

The paper's lengths are in decimetres: its Fig. 9 path is [0.27 sin t, 0.27 cos t, 3.3 + 0.02 sin t]
for a robot 0.36 m long (a 27 mm circle at 0.33 m). Algorithm 2's step size was tuned by the sweep of
its Fig. 7 with positions in that unit, and a step of gradient descent scales with the square of
the unit, so Algorithm 2 runs with its position rows in decimetres (``ik_paper``), while its
inputs, outputs and tolerances stay in metres.
"""

from __future__ import annotations

#: m: the paper's length unit (decimetres), that of Algorithm 2's position rows
LENGTH_UNIT = 0.1
#: Algorithm 2's step size, the best of the paper's Fig. 7 sweep
MU = 0.0515
#: the step sizes of the paper's Fig. 7 sweep
STEP_SIZES = (0.0015, 0.0115, 0.0515, 0.1015)
#: Algorithm 1's step size (FK: orientations only, so no length unit)
EPS = 0.05

#: (C name, value, is an integer) in the order pcc_model.h lists them
C_CONSTANTS = (("PCC_PAPER_MU", MU, False), ("PCC_PAPER_LENGTH_UNIT", LENGTH_UNIT, False),
               ("PCC_PAPER_EPS", EPS, False))
