"""Linear ride model: how far a vehicle's body leaves its static pose while it drives.

:mod:`scate_gym.ground_truth` puts the body on the least-squares plane through the wheels'
contact heights, the rest position of equal springs. Driven at speed over a ridge, into a
pothole or onto a ramp, the sprung body lags and overshoots that plane and the chassis comes
down closer to the ground than at rest. This module gives that deviation for a straight pass.

The model: the chassis a rigid body of the spec's sprung mass and inertia
(:attr:`~scate_gym.vehicle.VehicleSpec.sprung_inertia_kgm2`, the URDF's) on one spring-damper
per wheel (the suspension in series with the tyre's radial spring, the suspension's damping),
heave, pitch and roll about the wheels'
centroid (where the spec puts the centre of mass), small angles, no wheel mass, no travel
stops (:mod:`scate_gym.ground_truth` lifts the body where a wheel tops out its travel). With
``Phi`` the (W, 3) rows ``(1, u_w, v_w)`` of the wheel offsets from the centroid and ``y`` the
(W,) wheel contact heights,

    ``M q'' + c Phi^T Phi q' + k Phi^T Phi q = Phi^T (k y + c y')``,   ``M = diag(m, I_yy, I_xx)``

for the body plane ``q = (heave, pitch slope, roll slope)``. At rest ``q = pinv(Phi) y``, the
static plane. The vehicle drives at ``speed_mps`` over inputs sampled every ``spacing_m``
along its path; the model is discretised exactly for inputs linear between samples (zero-order
hold of ``y`` and of its finite difference), and its response to each wheel's unit input is
kept for ``duration_s`` as a causal FIR kernel (:func:`ride_kernel`), so that the deviation of
a whole pass, or of every pass on a grid, is a convolution (:func:`ride_deviation`).

Units SI; frames: ``u`` forward, ``v`` left, in whatever frame the wheel offsets are given.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.linalg import expm
from scipy.ndimage import correlate1d

from scate_gym.vehicle import VehicleSpec

__all__ = ["RIDE_MEMORY_S", "ride_deviation", "ride_kernel"]

RIDE_MEMORY_S = 3.0
"""How long a wheel input is remembered [s]: the shipped vehicles' ride modes (damping ratios
0.3-0.35 at 1.1-1.3 Hz) decay to under 2 % of their amplitude in it."""


def ride_kernel(
    spec: VehicleSpec,
    wheel_uv_m: np.ndarray,
    *,
    speed_mps: float,
    spacing_m: float,
    duration_s: float = RIDE_MEMORY_S,
) -> np.ndarray:
    """FIR kernel of the body plane's deviation from the static plane.

    Args:
        spec: the vehicle (mass, inertia, spring, damper, tyre).
        wheel_uv_m: (W, 2) wheel offsets (u forward along the path, v left) [m], in the frame
            the plane coefficients are wanted in; the centre of mass is their centroid.
        speed_mps: driving speed along the path [m/s], > 0.
        spacing_m: distance between input samples along the path [m], > 0.
        duration_s: kernel length [s].

    Returns:
        (L, 3, W) float64 ``K`` such that the deviation of the plane coefficients ``(a0, a1,
        a2)`` (height at the frame's origin [m], slope along u, slope along v) at sample ``n``
        is ``sum_k sum_w K[k, :, w] * y_w[n - k]``, for a vehicle that was at rest on its
        static plane before the first sample; ``L = ceil(duration_s * speed / spacing) + 1``.

    Raises:
        ValueError: a non-positive or non-finite speed, spacing or duration, or wheel offsets
            not (W, 2) with W >= 3.
    """
    for name, value in (("speed_mps", speed_mps), ("spacing_m", spacing_m)):
        if not (math.isfinite(value) and value > 0.0):
            raise ValueError(f"{name} must be a finite number > 0, got {value!r}")
    if not (math.isfinite(duration_s) and duration_s > 0.0):
        raise ValueError(f"duration_s must be a finite number > 0 [s], got {duration_s!r}")
    uv = np.asarray(wheel_uv_m, np.float64)
    if uv.ndim != 2 or uv.shape[1] != 2 or len(uv) < 3:
        raise ValueError(f"wheel_uv_m must be (W, 2) with W >= 3, got shape {uv.shape}")
    n_w = len(uv)
    centre = uv.mean(axis=0)
    phi = np.column_stack([np.ones(n_w), uv - centre])  # (W, 3) about the centre of mass
    k_s, k_t = spec.suspension_stiffness_n_per_m, spec.tire_stiffness_n_per_m
    k = k_s * k_t / (k_s + k_t)
    c = spec.suspension_damping_ns_per_m
    ixx, iyy, _ = spec.sprung_inertia_kgm2
    m_inv = np.diag([1.0 / spec.sprung_mass_kg, 1.0 / iyy, 1.0 / ixx])
    ptp = phi.T @ phi
    a = np.zeros((6, 6))
    a[:3, 3:] = np.eye(3)
    a[3:, :3] = -k * m_inv @ ptp
    a[3:, 3:] = -c * m_inv @ ptp
    b = np.zeros((6, 2 * n_w))
    b[3:, :n_w] = k * m_inv @ phi.T
    b[3:, n_w:] = c * m_inv @ phi.T
    dt = spacing_m / speed_mps
    block = np.zeros((6 + 2 * n_w, 6 + 2 * n_w))
    block[:6, :6], block[:6, 6:] = a * dt, b * dt
    e = expm(block)
    ad, bd = e[:6, :6], e[:6, 6:]
    pinv = np.linalg.pinv(phi)  # (3, W)
    length = math.ceil(duration_s / dt) + 1
    # response to a unit input at sample 0 (zero before): y = [1, 0, 0, ...], y' = dy / dt
    kern = np.zeros((length, 3, n_w))
    x = np.zeros((6, n_w))
    for i in range(length):
        y = 1.0 if i == 0 else 0.0
        dy = (1.0 if i == 0 else -1.0 if i == 1 else 0.0) / dt
        x = ad @ x + bd[:, :n_w] * y + bd[:, n_w:] * dy
        kern[i] = x[:3] - pinv * y
    # what the truncation leaves of the decayed response (under 1e-4 of the input) goes to the
    # last tap, so that level ground gives no deviation however high it lies
    kern[-1] -= kern.sum(axis=0)
    # back to the frame of wheel_uv_m: a0 = heave - pitch * u_c - roll * v_c
    kern[:, 0] -= centre[0] * kern[:, 1] + centre[1] * kern[:, 2]
    return kern


def ride_deviation(kernel: np.ndarray, heights_m: np.ndarray, axis: int = -1) -> np.ndarray:
    """Deviation of the body plane from the static plane along passes, by :func:`ride_kernel`.

    Args:
        kernel: (L, 3, W) from :func:`ride_kernel`.
        heights_m: (W, ...) wheel contact heights [m]; along ``axis`` of the trailing
            dimensions lie consecutive samples of the path in driving order.
        axis: the path axis of the trailing dimensions (of ``heights_m[0]``).

    Returns:
        (3, ...) deviation of ``(a0, a1, a2)``; the vehicle is taken to have driven up to the
        first sample on level ground at that sample's heights (edge padding), so a pass that
        starts on a slope starts at rest.
    """
    z = np.asarray(heights_m)
    if z.shape[0] != kernel.shape[2]:
        raise ValueError(f"heights_m has {z.shape[0]} wheels, the kernel {kernel.shape[2]}")
    lag = kernel.shape[0]
    out = np.zeros((3, *z.shape[1:]), dtype=np.result_type(z.dtype, np.float32))
    ax = axis % (z.ndim - 1)
    for w in range(z.shape[0]):
        for j in range(3):
            # causal: out[n] = sum_k kernel[k] z[n - k]; correlate1d centres weights of odd
            # length 2L - 1 on index L - 1, so the reversed kernel goes first.
            weights = np.concatenate([kernel[::-1, j, w], np.zeros(lag - 1)])
            out[j] += correlate1d(z[w], weights, axis=ax, mode="nearest")
    return out
