"""pcckit.geometry: the conventions every other package shares, numeric (numpy): rotation
matrices and unit quaternions (w, x, y, z), rotation and vector angles, IMU mountings,
the Euler ZYX, cross-product and rotation-vector builders numeric and symbolic code share
(`rotations`), bending vectors and their (alpha, beta) pairs (`bending`), and the gravity
direction an IMU reads from its roll and pitch (`gravity`)."""

from pcckit.geometry.bending import paper_to_alpha_beta, rotation_to_axis_angle_bending, to_alpha_beta, to_bending
from pcckit.geometry.gravity import (gravity_direction, gravity_from_roll_pitch, gravity_rows, roll_pitch_of_gravity,
                                     roll_pitch_rates)
from pcckit.geometry.rotations import (euler_zyx, mounting_matrices, quaternion_to_rotation, quaternions_to_rotations,
                                       rotation_angle_between, rotation_angles, rotation_to_quaternion,
                                       rotation_vector_matrix, rotations_to_quaternions, skew, vector_angle)

__all__ = ["gravity_direction", "roll_pitch_of_gravity", "euler_zyx", "rotation_vector_matrix", "skew", "gravity_from_roll_pitch", "gravity_rows", "mounting_matrices", "paper_to_alpha_beta", "quaternion_to_rotation",
           "quaternions_to_rotations", "rotation_angle_between", "rotation_angles", "rotation_to_axis_angle_bending",
           "rotation_to_quaternion", "rotations_to_quaternions", "to_alpha_beta", "to_bending", "vector_angle"]
