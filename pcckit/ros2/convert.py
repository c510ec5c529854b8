"""ROS 2 message numbers to pcckit's and back, without rclpy: what an IMU message says about its
disk's tilt, the checks every incoming message passes, and the names of the joints pcckit
publishes (the MCAP recording's). Python 3.11 and 3.12 alike; the nodes are `pcckit.ros2.node`."""

from __future__ import annotations

import math
import struct

import numpy as np

from pcckit.geometry import quaternion_to_rotation, roll_pitch_of_gravity

#: a quaternion whose norm is further than this from 1 is refused, not normalised (a sender's bug)
QUATERNION_NORM_TOL = 1e-3
#: accelerations below this (m/s^2) carry no direction: a free-falling or broken sensor
MIN_ACCELERATION = 0.5


class BadMessage(ValueError):
    """A message pcckit will not use (the message says why); reported on /diagnostics."""


def finite(values, what: str) -> np.ndarray:
    """The numbers as an array, refused unless every one is finite."""
    if not all(map(math.isfinite, values)):
        raise BadMessage(f"{what} is not finite")
    return np.array(values, dtype=float)


def unit_quaternion(w: float, x: float, y: float, z: float, what: str = "quaternion") -> np.ndarray:
    """(w, x, y, z) checked finite and of unit norm (within QUATERNION_NORM_TOL), then normalised."""
    if not all(map(math.isfinite, (w, x, y, z))):
        raise BadMessage(f"{what} is not finite")
    norm = math.hypot(w, x, y, z)
    if abs(norm - 1.0) > QUATERNION_NORM_TOL:
        raise BadMessage(f"{what} has norm {norm:.6g}, not 1")
    return np.array((w / norm, x / norm, y / norm, z / norm))


#: the fields of sensor_msgs/Imu after its header, as CDR lays them out (doubles, 8-byte aligned):
#: orientation (x, y, z, w), its covariance, angular velocity, its covariance, linear
#: acceleration, its covariance
_IMU_BODY = struct.Struct("<4d9d3d9d3d9d")
_CDR_LE = b"\x00\x01"  # the encapsulation of little-endian plain CDR (XCDR1), what rmw_fastrtps writes


class ImuReading(tuple):
    """What pcckit reads of a sensor_msgs/Imu: (frame_id, orientation (x, y, z, w), the
    orientation covariance's first element, angular velocity (x, y, z), linear acceleration
    (x, y, z))."""

    __slots__ = ()


def read_imu(buffer: bytes, fallback=None) -> ImuReading:
    """An Imu message's numbers straight from its serialized CDR bytes (a subscription's raw
    message): about 2 us, where rclpy's deserialization into a message object takes about 60.
    A buffer in another encapsulation is handed to ``fallback`` (bytes -> Imu message), and a
    buffer too short for its own frame_id and fields is a BadMessage."""
    if buffer[:2] != _CDR_LE or len(buffer) < 16:
        if fallback is None:
            raise BadMessage(f"an Imu of {len(buffer)} bytes in an encapsulation pcckit does not read")
        m = fallback(buffer)
        o, w, a = m.orientation, m.angular_velocity, m.linear_acceleration
        return ImuReading((m.header.frame_id, (o.x, o.y, o.z, o.w), float(m.orientation_covariance[0]),
                           (w.x, w.y, w.z), (a.x, a.y, a.z)))
    n = struct.unpack_from("<I", buffer, 12)[0]  # frame_id's length, its terminating NUL included
    start = 16 + n
    start += -(start - 4) % 8  # the doubles align to 8 within the payload (after the 4-byte encapsulation)
    if n < 1 or len(buffer) < start + _IMU_BODY.size:
        raise BadMessage(f"an Imu of {len(buffer)} bytes is too short for its fields")
    try:
        frame_id = buffer[16:16 + n - 1].decode()
    except UnicodeDecodeError:
        raise BadMessage("an Imu whose frame_id is not UTF-8") from None
    v = _IMU_BODY.unpack_from(buffer, start)
    return ImuReading((frame_id, v[0:4], v[4], v[13:16], v[25:28]))


def imu_roll_pitch(orientation, orientation_covariance, linear_acceleration) -> tuple[float, float]:
    """The roll and pitch of an IMU (sensor_msgs/Imu numbers: orientation (x, y, z, w), its
    covariance's first element, linear acceleration (x, y, z)): from the orientation, or from the
    specific force when the covariance says there is no orientation (-1, REP 145). Both give the
    direction opposite gravity in the IMU's frame: the third row of its rotation, or the
    accelerometer's reading."""
    if orientation_covariance == -1:
        a = finite(linear_acceleration, "linear_acceleration")
        norm = float(np.linalg.norm(a))
        if not norm >= MIN_ACCELERATION:
            raise BadMessage(f"linear_acceleration of {norm:.3g} m/s^2 gives no direction")
        up = a / norm
    else:
        x, y, z, w = orientation
        up = quaternion_to_rotation(unit_quaternion(w, x, y, z, "orientation"))[2]
    roll, pitch = roll_pitch_of_gravity(up)
    return float(roll), float(pitch)


def imu_orientation(roll: float, pitch: float) -> tuple[float, float, float, float]:
    """The (x, y, z, w) orientation an IMU reading roll and pitch (yaw 0) reports, as the MCAP
    recording writes it: Rz(0) Ry(pitch) Rx(roll)."""
    cr, sr, cp, sp = math.cos(roll / 2), math.sin(roll / 2), math.cos(pitch / 2), math.sin(pitch / 2)
    return (sr * cp, cr * sp, -sr * sp, cr * cp)


def imu_specific_force(roll: float, pitch: float, g: float) -> tuple[float, float, float]:
    """What an accelerometer at rest with that roll and pitch reads (m/s^2), as the recording writes it."""
    return (-g * math.sin(pitch), g * math.cos(pitch) * math.sin(roll), g * math.cos(pitch) * math.cos(roll))


def configuration_names(n_sections: int) -> list[str]:
    """alpha_1, beta_1, alpha_2, ... (the recording's /pcckit/configuration/* joint names)."""
    return [f"{c}_{i}" for i in range(1, n_sections + 1) for c in ("alpha", "beta")]


def tendon_names(n_tendons: int) -> list[str]:
    return [f"tendon_{j}" for j in range(1, n_tendons + 1)]
