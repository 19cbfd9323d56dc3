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
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from scate_gym.collect.runner import RunRecord

__all__ = ["LABEL_FIELDS", "WheelTrack", "label_points", "wheel_tracks"]

LABEL_FIELDS = ("force_mean_n", "force_peak_n", "imu_peak_z_mps2", "speed_mps", "heading_rad")


@dataclass
class WheelTrack:
    """Densified contact samples of one wheel over all runs: ``xyz`` (S, 3) [m] and one value
    per sample for each of :data:`LABEL_FIELDS`."""

    xyz: np.ndarray
    values: dict[str, np.ndarray]


def wheel_tracks(runs: list[RunRecord], spacing_m: float) -> list[WheelTrack]:
    """Contact tracks per wheel, with samples at most ``spacing_m`` apart along each step."""
    n_wheels = runs[0].in_contact.shape[1] if runs else 0
    tracks = []
    for w in range(n_wheels):
        xyz_parts: list[np.ndarray] = []
        val_parts: dict[str, list[np.ndarray]] = {k: [] for k in LABEL_FIELDS}
        for run in runs:
            per_step = {
                "force_mean_n": run.force_mean_n[:, w],
                "force_peak_n": run.force_peak_n[:, w],
                "imu_peak_z_mps2": run.imu_peak_z_mps2,
                "speed_mps": run.speed_mps,
                "heading_rad": run.heading_rad,
            }
            touch = run.in_contact[:, w]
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
