"""Rotations: the one module for Euler angles, rotation matrices and quaternions.

Conventions: quaternions are ``(x, y, z, w)`` (PyBullet's and Rerun's order); Euler angles are
PyBullet's roll, pitch, yaw [rad], i.e. ``R = Rz(yaw) @ Ry(pitch) @ Rx(roll)``; a matrix maps
body-frame vectors to the world frame (``v_world = R @ v_body``). Nothing here imports
PyBullet, so a rotation can be computed without a physics client.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = [
    "level_rotation",
    "matrix_from_quat",
    "quat_from_matrix",
    "quat_mul",
    "rpy_matrix",
]


def rpy_matrix(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """``(3, 3)`` body-to-world rotation ``Rz(yaw) @ Ry(pitch) @ Rx(roll)`` of angles [rad]."""
    cr, sr, cp, sp, cy, sy = (
        math.cos(roll),
        math.sin(roll),
        math.cos(pitch),
        math.sin(pitch),
        math.cos(yaw),
        math.sin(yaw),
    )
    return np.array(
        [
            [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
            [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
            [-sp, cp * sr, cp * cr],
        ]
    )


def level_rotation(roll: float, pitch: float) -> np.ndarray:
    """``(3, 3)`` rotation from the chassis frame to the heading frame, ``Ry(pitch) @ Rx(roll)``
    (:func:`rpy_matrix` with the yaw left out) of angles [rad]."""
    cr, sr = math.cos(roll), math.sin(roll)
    cp, sp = math.cos(pitch), math.sin(pitch)
    rx = np.array([[1.0, 0.0, 0.0], [0.0, cr, -sr], [0.0, sr, cr]])
    ry = np.array([[cp, 0.0, sp], [0.0, 1.0, 0.0], [-sp, 0.0, cp]])
    return ry @ rx


def matrix_from_quat(q_xyzw: np.ndarray) -> np.ndarray:
    """``(3, 3)`` rotation matrix of a unit ``(x, y, z, w)`` quaternion."""
    x, y, z, w = (float(v) for v in q_xyzw)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def quat_from_matrix(rot: np.ndarray) -> list[float]:
    """Quaternion ``[x, y, z, w]`` of a ``(3, 3)`` rotation matrix (Shepperd's method: the
    largest of the trace and the diagonal picks the branch, so no division by a small
    number)."""
    m = rot
    tr = m[0, 0] + m[1, 1] + m[2, 2]
    if tr > 0:
        s = math.sqrt(tr + 1.0) * 2
        w, x = 0.25 * s, (m[2, 1] - m[1, 2]) / s
        y, z = (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s
    elif m[0, 0] > m[1, 1] and m[0, 0] > m[2, 2]:
        s = math.sqrt(1.0 + m[0, 0] - m[1, 1] - m[2, 2]) * 2
        w, x = (m[2, 1] - m[1, 2]) / s, 0.25 * s
        y, z = (m[0, 1] + m[1, 0]) / s, (m[0, 2] + m[2, 0]) / s
    elif m[1, 1] > m[2, 2]:
        s = math.sqrt(1.0 + m[1, 1] - m[0, 0] - m[2, 2]) * 2
        w, x = (m[0, 2] - m[2, 0]) / s, (m[0, 1] + m[1, 0]) / s
        y, z = 0.25 * s, (m[1, 2] + m[2, 1]) / s
    else:
        s = math.sqrt(1.0 + m[2, 2] - m[0, 0] - m[1, 1]) * 2
        w, x = (m[1, 0] - m[0, 1]) / s, (m[0, 2] + m[2, 0]) / s
        y, z = (m[1, 2] + m[2, 1]) / s, 0.25 * s
    return [x, y, z, w]


def quat_mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product ``a * b`` of ``(..., 4)`` xyzw quaternions (broadcasting)."""
    ax, ay, az, aw = np.moveaxis(a, -1, 0)
    bx, by, bz, bw = np.moveaxis(b, -1, 0)
    return np.stack(
        [
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
            aw * bw - ax * bx - ay * by - az * bz,
        ],
        axis=-1,
    )
