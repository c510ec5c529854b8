"""pcckit.ros2: pcckit on a ROS 2 graph. `node` holds the kinematics node and the simulated robot
(rclpy: ROS 2 Jazzy, Python 3.12, ``pip install "pcckit[ros2]"``), `convert` the message checks and
conversions they use (no rclpy), `run` the `pcckit ros2` command's process."""
