"""scate_gym.rotation against PyBullet's own conversions and against each other."""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np
import pybullet
import pytest
from pybullet_utils.bullet_client import BulletClient

from scate_gym.rotation import (
    level_rotation,
    matrix_from_quat,
    quat_from_matrix,
    quat_mul,
    rpy_matrix,
)


@pytest.fixture(scope="module")
def client() -> Iterator[BulletClient]:
    c = BulletClient(pybullet.DIRECT)
    yield c
    c.disconnect()


ANGLES = [(0.0, 0.0, 0.0), (0.1, -0.2, 0.3), (-1.2, 0.7, 3.0), (0.4, 1.4, -2.5), (3.1, 0.0, 1.6)]


@pytest.mark.parametrize("rpy", ANGLES)
def test_rpy_matrix_is_pybullets_euler_convention(client: BulletClient, rpy) -> None:
    quat = client.getQuaternionFromEuler(rpy)
    expected = np.array(client.getMatrixFromQuaternion(quat)).reshape(3, 3)
    assert np.allclose(rpy_matrix(*rpy), expected, atol=1e-12)
    assert np.allclose(matrix_from_quat(np.array(quat)), expected, atol=1e-12)


@pytest.mark.parametrize("rpy", ANGLES)
def test_level_rotation_is_rpy_without_the_yaw(rpy) -> None:
    roll, pitch, _ = rpy
    assert np.allclose(level_rotation(roll, pitch), rpy_matrix(roll, pitch, 0.0), atol=1e-15)


def test_quat_from_matrix_inverts_matrix_from_quat_on_every_branch() -> None:
    rng = np.random.default_rng(3)
    quats = rng.normal(size=(400, 4))
    # the four branches: trace > 0, then the largest of x, y, z
    quats[:4] = [[0.1, 0.0, 0.0, 0.99], [0.99, 0.1, 0.0, 0.0], [0.0, 0.99, 0.1, 0.0],
                 [0.0, 0.0, 0.99, 0.1]]  # fmt: skip
    quats /= np.linalg.norm(quats, axis=1, keepdims=True)
    for q in quats:
        back = np.array(quat_from_matrix(matrix_from_quat(q)))
        assert np.allclose(back, q, atol=1e-12) or np.allclose(back, -q, atol=1e-12)


def test_quat_mul_composes_rotations_and_broadcasts() -> None:
    rng = np.random.default_rng(4)
    a = rng.normal(size=(5, 4))
    b = rng.normal(size=4)
    a /= np.linalg.norm(a, axis=1, keepdims=True)
    b /= np.linalg.norm(b)
    ab = quat_mul(a, b)
    assert ab.shape == (5, 4)
    for qa, qab in zip(a, ab, strict=True):
        assert np.allclose(matrix_from_quat(qab), matrix_from_quat(qa) @ matrix_from_quat(b))
    identity = np.array([0.0, 0.0, 0.0, 1.0])
    assert np.array_equal(quat_mul(identity, b), b)
