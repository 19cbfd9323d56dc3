"""Positive-unlabeled labels from the wheels' contact regions (paper Sec. III-A).

Each wheel's contact region over time is its track of contact points, densified between
consecutive control steps of one episode so that no gap exceeds a quarter of the wheel width.
A map point closer than half the wheel width to a wheel's track is *positive for that wheel* and
gets that wheel's experience at contact:

- ``force_mean_n``: mean over the contacts of the period-mean vertical force [N],
- ``force_peak_n``: largest filtered peak vertical force over the contacts [N],
- ``imu_peak_z_mps2``: largest vertical acceleration over the contacts [m/s^2],
- ``speed_mps``, ``heading_rad``: the vehicle state at the nearest contact.

A wheel that never touched a point leaves NaN there, so a point may carry labels for several
wheels. Points no wheel touched are unlabeled. Arrays are ``(N, W)`` for N points, W wheels.

Safe positives (:func:`unsafe_steps`): a vehicle feels when a crossing went wrong. Contacts of
control steps with a chassis strike, and of the ``window_s`` before and after one within the
same episode (the wheels climbing onto the feature that caused it), are left out of the tracks,
so those points stay unlabeled instead of becoming positive. Where a throttle command per step
is known, a stall (speed below :data:`STALL_SPEED_MPS` for over :data:`STALL_TIME_S` while the
throttle exceeds :data:`STALL_THROTTLE`) is unsafe too, with the same window.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import ndimage
from scipy.spatial import cKDTree

from scate_gym.collect.runner import STALL_SPEED_MPS, RunRecord

__all__ = [
    "LABEL_FIELDS",
    "MAX_UNSAFE_WINDOW_S",
    "STALL_SPEED_MPS",
    "STALL_THROTTLE",
    "STALL_TIME_S",
    "WheelTrack",
    "label_points",
    "unsafe_steps",
    "wheel_tracks",
]

LABEL_FIELDS = ("force_mean_n", "force_peak_n", "imu_peak_z_mps2", "speed_mps", "heading_rad")

MAX_UNSAFE_WINDOW_S = 10.0
"""Largest accepted unsafe window on each side of an unsafe step [s]."""
STALL_TIME_S = 2.0
"""A stall: forward speed below :data:`STALL_SPEED_MPS` (shared with the stranding reset) for
longer than this [s] ..."""
STALL_THROTTLE = 0.3
"""... while the throttle command (in [-1, 1]) exceeds this."""


def unsafe_steps(
    run: RunRecord,
    control_hz: float,
    window_s: float,
    *,
    throttle: np.ndarray | None = None,
) -> np.ndarray:
    """Control steps (T,) bool whose wheel contacts must not become positives.

    Unsafe are the steps with ``run.chassis_strike`` and, given ``throttle`` (T,) (the commanded
    throttle per step, in [-1, 1]), the steps of a stall; each widened by ``window_s`` [s]
    before and after, never across an episode restart (``run.segment``). ``window_s = 0``
    marks the unsafe steps alone.

    Raises:
        ValueError: ``control_hz`` not > 0, ``window_s`` outside [0, MAX_UNSAFE_WINDOW_S], or
            ``throttle`` not of shape (T,) or not finite.
    """
    if not (np.isfinite(control_hz) and control_hz > 0):
        raise ValueError(f"control_hz must be a finite number > 0 [Hz], got {control_hz}")
    if not (np.isfinite(window_s) and 0.0 <= window_s <= MAX_UNSAFE_WINDOW_S):
        raise ValueError(f"unsafe window must be in [0, {MAX_UNSAFE_WINDOW_S}] s, got {window_s}")
    seed = np.asarray(run.chassis_strike, bool).copy()
    steps = len(seed)
    segment = np.asarray(run.segment)
    bounds = np.flatnonzero(np.diff(segment) != 0) + 1
    parts = np.split(np.arange(steps), bounds)
    if throttle is not None:
        throttle = np.asarray(throttle, float)
        if throttle.shape != (steps,) or not np.isfinite(throttle).all():
            raise ValueError(
                f"throttle must be a finite (T,) = ({steps},) array, got shape {throttle.shape}"
            )
        low = (np.asarray(run.speed_mps) < STALL_SPEED_MPS) & (throttle > STALL_THROTTLE)
        min_len = STALL_TIME_S * control_hz  # a stall lasts more than this many steps
        for idx in parts:
            spans, n = ndimage.label(low[idx])
            if n:
                length = np.bincount(spans)[1:]
                seed[idx] |= np.isin(spans, np.flatnonzero(length > min_len) + 1)
    reach = round(window_s * control_hz)
    if reach == 0:
        return seed
    out = np.zeros(steps, bool)
    structure = np.ones(2 * reach + 1, bool)
    for idx in parts:
        if len(idx):
            out[idx] = ndimage.binary_dilation(seed[idx], structure=structure)
    return out


@dataclass
class WheelTrack:
    """Densified contact samples of one wheel over all runs: ``xyz`` (S, 3) [m] and one value
    per sample for each of :data:`LABEL_FIELDS`."""

    xyz: np.ndarray
    values: dict[str, np.ndarray]


def wheel_tracks(
    runs: list[RunRecord], spacing_m: float, unsafe: list[np.ndarray] | None = None
) -> list[WheelTrack]:
    """Contact tracks per wheel, with samples at most ``spacing_m`` [m] apart along each step.

    ``unsafe``: one (T,) bool mask per run (:func:`unsafe_steps`); contacts of masked steps are
    left out (and no track joins across them). ``None`` keeps every contact.
    """
    if unsafe is not None:
        if len(unsafe) != len(runs):
            raise ValueError(f"unsafe needs one mask per run: {len(unsafe)} for {len(runs)} runs")
        for i, (run, mask) in enumerate(zip(runs, unsafe, strict=True)):
            if np.shape(mask) != run.in_contact.shape[:1]:
                raise ValueError(
                    f"unsafe mask {i} has shape {np.shape(mask)}, run {i} has "
                    f"{run.in_contact.shape[0]} steps"
                )
    n_wheels = runs[0].in_contact.shape[1] if runs else 0
    tracks = []
    for w in range(n_wheels):
        xyz_parts: list[np.ndarray] = []
        val_parts: dict[str, list[np.ndarray]] = {k: [] for k in LABEL_FIELDS}
        for r, run in enumerate(runs):
            per_step = {
                "force_mean_n": run.force_mean_n[:, w],
                "force_peak_n": run.force_peak_n[:, w],
                "imu_peak_z_mps2": run.imu_peak_z_mps2,
                "speed_mps": run.speed_mps,
                "heading_rad": run.heading_rad,
            }
            touch = run.in_contact[:, w]
            if unsafe is not None:
                touch = touch & ~np.asarray(unsafe[r], bool)
            p = run.contact_xyz[:, w]
            idx = np.nonzero(touch)[0]
            xyz_parts.append(p[idx])
            for k in LABEL_FIELDS:
                val_parts[k].append(per_step[k][idx])
            # Densify between consecutive touching steps of the same episode.
            pair = idx[1:][(np.diff(idx) == 1) & (run.segment[idx[1:]] == run.segment[idx[:-1]])]
            if len(pair):
                a, b = p[pair - 1], p[pair]
                gaps = np.linalg.norm(b - a, axis=1)
                pieces = np.maximum(np.ceil(gaps / spacing_m).astype(int), 1)
                owner = np.repeat(np.arange(len(pair)), pieces - 1)
                frac = np.concatenate([np.arange(1, m) / m for m in pieces]) if len(owner) else []
                frac = np.asarray(frac)[:, None]
                xyz_parts.append(a[owner] + frac * (b[owner] - a[owner]))
                for k in LABEL_FIELDS:
                    val_parts[k].append(per_step[k][pair][owner])
        tracks.append(
            WheelTrack(
                xyz=np.concatenate(xyz_parts) if xyz_parts else np.zeros((0, 3)),
                values={k: np.concatenate(v) if v else np.zeros(0) for k, v in val_parts.items()},
            )
        )
    return tracks


def label_points(
    points: np.ndarray, tracks: list[WheelTrack], radius_m: float
) -> dict[str, np.ndarray]:
    """Labels of map points (N, 3) [m]: each of :data:`LABEL_FIELDS` as (N, W) float32, NaN
    where wheel W never came within ``radius_m`` of the point."""
    n, n_wheels = len(points), len(tracks)
    out = {k: np.full((n, n_wheels), np.nan, np.float32) for k in LABEL_FIELDS}
    if n == 0:
        return out
    cloud = cKDTree(points)
    for w, track in enumerate(tracks):
        if len(track.xyz) == 0:
            continue
        samples = cKDTree(track.xyz)
        # Sparse (point, sample) pairs within the radius.
        pairs = cloud.query_ball_tree(samples, radius_m)
        counts = np.fromiter((len(p) for p in pairs), dtype=np.int64, count=n)
        hit = np.nonzero(counts)[0]
        if not len(hit):
            continue
        flat = np.fromiter((s for i in hit for s in pairs[i]), dtype=np.int64)
        owner = np.repeat(np.arange(len(hit)), counts[hit])
        fm = np.bincount(owner, weights=track.values["force_mean_n"][flat])
        out["force_mean_n"][hit, w] = fm / counts[hit]
        peak = np.full(len(hit), -np.inf)
        np.maximum.at(peak, owner, track.values["force_peak_n"][flat])
        out["force_peak_n"][hit, w] = peak
        imu = np.full(len(hit), -np.inf)
        np.maximum.at(imu, owner, track.values["imu_peak_z_mps2"][flat])
        out["imu_peak_z_mps2"][hit, w] = imu
        _, nearest = samples.query(points[hit])
        out["speed_mps"][hit, w] = track.values["speed_mps"][nearest]
        out["heading_rad"][hit, w] = track.values["heading_rad"][nearest]
    return out
