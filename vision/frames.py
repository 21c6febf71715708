"""Reference frames: NED inertial, body (x forward, y right wing, z down), and rotations.

One definition for the whole project: the SITL's dynamics and renderer, the vision
geometry and the guidance laws all take their rotations from here.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]


def rotation_ned_from_body(roll_rad: float, pitch_rad: float, yaw_rad: float) -> FloatArray:
    """Rotation matrix taking body-frame vectors to NED, Euler 3-2-1 (yaw, pitch, roll).

    The standard matrix of Beard & McLain ch. 2 (seed A.3 carries typos; see the seed guide).
    """
    cr, sr = np.cos(roll_rad), np.sin(roll_rad)
    cp, sp = np.cos(pitch_rad), np.sin(pitch_rad)
    cy, sy = np.cos(yaw_rad), np.sin(yaw_rad)
    return np.array(
        [
            [cp * cy, sr * sp * cy - cr * sy, cr * sp * cy + sr * sy],
            [cp * sy, sr * sp * sy + cr * cy, cr * sp * sy - sr * cy],
            [-sp, sr * cp, cr * cp],
        ]
    )


def rotation_ned_from_body_batch(
    roll_rad: FloatArray, pitch_rad: FloatArray, yaw_rad: FloatArray
) -> FloatArray:
    """Vectorised `rotation_ned_from_body` over N attitudes: returns an (N, 3, 3) array."""
    cr, sr = np.cos(roll_rad), np.sin(roll_rad)
    cp, sp = np.cos(pitch_rad), np.sin(pitch_rad)
    cy, sy = np.cos(yaw_rad), np.sin(yaw_rad)
    out = np.empty((np.shape(roll_rad)[0], 3, 3))
    out[:, 0, 0] = cp * cy
    out[:, 0, 1] = sr * sp * cy - cr * sy
    out[:, 0, 2] = cr * sp * cy + sr * sy
    out[:, 1, 0] = cp * sy
    out[:, 1, 1] = sr * sp * sy + cr * cy
    out[:, 1, 2] = cr * sp * sy - sr * cy
    out[:, 2, 0] = -sp
    out[:, 2, 1] = sr * cp
    out[:, 2, 2] = cr * cp
    return out


def euler_from_rotation(r_ned_from_body: FloatArray) -> tuple[float, float, float]:
    """Inverse of `rotation_ned_from_body`: (roll, pitch, yaw) in radians, yaw in (-pi, pi]."""
    pitch = float(-np.arcsin(np.clip(r_ned_from_body[2, 0], -1.0, 1.0)))
    roll = float(np.arctan2(r_ned_from_body[2, 1], r_ned_from_body[2, 2]))
    yaw = float(np.arctan2(r_ned_from_body[1, 0], r_ned_from_body[0, 0]))
    return roll, pitch, yaw


def quaternion_from_euler(roll_rad: float, pitch_rad: float, yaw_rad: float) -> FloatArray:
    """Unit quaternion [w, x, y, z] of a 3-2-1 attitude (MAVLink's convention for `q`)."""
    cr, sr = np.cos(roll_rad / 2), np.sin(roll_rad / 2)
    cp, sp = np.cos(pitch_rad / 2), np.sin(pitch_rad / 2)
    cy, sy = np.cos(yaw_rad / 2), np.sin(yaw_rad / 2)
    return np.array(
        [
            cr * cp * cy + sr * sp * sy,
            sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy,
        ]
    )


def euler_from_quaternion(q: FloatArray) -> tuple[float, float, float]:
    """(roll, pitch, yaw) in radians of a unit quaternion [w, x, y, z]."""
    w, x, y, z = (float(v) for v in q)
    roll = float(np.arctan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y)))
    pitch = float(np.arcsin(np.clip(2 * (w * y - z * x), -1.0, 1.0)))
    yaw = float(np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z)))
    return roll, pitch, yaw


def wrap_pi(angle_rad: float) -> float:
    """The angle wrapped into [-pi, pi)."""
    return float((angle_rad + np.pi) % (2 * np.pi) - np.pi)
