"""What every ray-casting kernel shares: the numba options and the slab clip of a segment."""

from __future__ import annotations

import numba

JIT = {"cache": True, "fastmath": False, "nogil": True, "error_model": "numpy"}
"""Options of every ``numba.njit`` of the caster (cached on disk, IEEE arithmetic)."""

NUDGE_CELLS = 1e-9
"""How far past a block boundary a ray's position is probed to find the next block [cells]."""

MAX_STEPS = 1_000_000
"""Safety cap on traversal steps per ray (never reached by finite rays in a finite map)."""


@numba.njit(**JIT)
def slab(s: float, d: float, lo: float, hi: float, t0: float, t1: float) -> tuple[float, float]:
    """Clip the parameter interval ``[t0, t1]`` of ``s + t d`` to ``lo <= . <= hi``; an empty
    interval comes back as ``(1, 0)`` when ``d`` is 0 and ``s`` lies outside."""
    if d == 0.0:
        if s < lo or s > hi:
            return 1.0, 0.0
        return t0, t1
    ta = (lo - s) / d
    tb = (hi - s) / d
    if ta > tb:
        ta, tb = tb, ta
    return max(t0, ta), min(t1, tb)
