"""The navigation cost of the ScaTE paper (Sec. IV, eq. ``cost``), per rollout step, evaluated at
every wheel's contact position:

    c_t = a1 * Uncertainty_t + a2 * Stabilizing_t + goal terms_t,   a1 = a2 = 0.5

A **cost profile** (:data:`PROFILES`) chooses which terms the cost has:

- ``paper``: the paper's terms only. Uncertainty is the classification constraint,
  ``hard_penalty`` per wheel and step on a known cell whose query score is below the map's
  ``traversable_threshold`` (the agents calibrate it on the vehicle's own contacts,
  ``contact_share``); Stabilizing (below); the goal terms on the straight-line distance; the
  speed limit. Unseen cells cost nothing and read as flat ground at the static load.
- ``default`` (the ScaTE-Gym navigator): the paper's terms plus four additions of this
  project, each a :class:`NavCostConfig` switch: ``unknown_penalty`` on unseen or out-of-map
  cells within ``unknown_horizon_s`` (2 s of the 3 s horizon: cells farther ahead are scanned
  again before the vehicle gets there, and the unseen ones a rollout meets late are mostly
  shadows behind terrain the LiDAR sees); ``check_body``, ``hard_penalty`` for each point of the
  chassis footprint (corners, axle centres) on a known non-traversable cell (an obstacle
  between the wheels hits the chassis box); ``check_clearance``, ``hard_penalty`` for each
  chassis point over terrain that would strand the vehicle (:class:`ClearanceCheck`: higher
  than the plane through the wheels' map heights by more than the ground clearance plus the
  suspension's extension travel; the LiDAR heights and the vehicle's spec, no learning); and
  ``goal_mode = "cost_to_go"``, the goal distance measured along the shortest path over the
  map round impassable cells (:mod:`scate_model.nav.costtogo`) instead of the straight line.

A profile only sets :class:`NavCostConfig` fields (:func:`profile_config`); fields given
explicitly override it. In both, a wheel whose predicted force is not finite is charged
``hard_penalty`` (a defined cost, never NaN).

**Stabilizing** (the regression head), one of:

- ``roll_pitch`` (policy ``scate``): the roll and pitch impacts. The predicted peak vertical
  forces ``F_w ~ N(mu_w, sigma_w)`` minus the static load ``F_s = m g / W`` act at the wheel
  positions ``(x_w, y_w)`` around the centre of mass ``x_c`` (``VehicleSpec.com_x_m``): roll
  moment ``M_r = sum_w dF_w y_w``, pitch moment ``M_p = -sum_w dF_w (x_w - x_c)`` [N m], and
  angular accelerations ``M / I`` with the vehicle's roll and pitch inertia about its centre of
  mass (the spec's ``chassis_inertia_kgm2`` or a uniform box of the sprung mass, plus the wheel
  masses at their positions) [rad/s^2]. The cost is the expected squared angular acceleration,
  ``(E[a_r^2] + E[a_p^2]) / accel_ref^2`` with ``E[a^2] = mean^2 + var`` (wheel forces
  independent): the heavier, wider vehicle rotates less under the same force.
- ``wheel_impact`` (policy ``wheel_impact``): the sum of the expected wheel impacts,
  ``impact_weight * sum_w E[max(0, F_w / F_s - 1)]`` (closed form for a Gaussian), the env's
  wheel-impact measure.
- :class:`TerrainStability` (the oracle and geometric agents, no regression head): roll and pitch
  of the plane fitted through the wheels' terrain heights, their rates and the plane-fit
  residual (suspension twist).

**Balance of Stabilizing and the goal** (one rule for every vehicle and policy): both force
measures are counted in static loads, one static load of force on one wheel for one step
costing ``stabilizing_weight`` (1), the price of one metre of goal distance for one step.
So ``accel_ref`` defaults to :func:`static_load_accel_radps2` (the rms angular acceleration of
one static load at one wheel) and ``impact_weight`` to 1. The rule was chosen on flat open
ground, where the head predicts a spread of the peak force of about half a static load per
wheel (compact car at 5 m/s): a straight 3 s drive then costs about 0.4 per step in
Stabilizing (after ``a2``), well below its goal gain, while the unseen cells under a standing
vehicle read as the static load with no spread (zero Stabilizing). A much larger weight makes
every rollout onto seen ground dearer than standing still, and a policy without Uncertainty
(which alone charges unseen cells) never leaves its start.

The head is evaluated **once per cost call** for all ``K x T x W`` wheel contacts, each with its
rollout's own speed and heading, over the map's cached cell features (rows wheel-major:
``(W, K, T)`` flattened, so a predictor with one head per wheel sees contiguous blocks).

**Goal terms**: ``goal_weight`` per metre of distance to the goal beyond ``goal_radius_m``, per
step (``goal_mode``: straight line or cost-to-go); ``terminal_weight`` per metre at the last
step; the speed limit ``speed_weight * max(0, v - max_speed)^2`` and ``reverse_weight *
max(0, -v)`` per step (the controller's speed bounds, in every profile).

Policies (:data:`POLICIES`), each removing exactly one of the paper's terms from ``scate``:
``scate`` (a1 = a2 = 0.5, roll/pitch), ``no_classification`` (a1 = 0: no Uncertainty, nor,
in the ``default`` profile, the additions that read the classification: unknown, body and
stranding cells cost nothing, and the cost-to-go sees no impassable cell), ``no_regression``
(a2 = 0: no Stabilizing) and ``wheel_impact`` (Stabilizing = the wheel-impact sum instead of
roll/pitch).
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass
from typing import ClassVar, Literal, Protocol

import numpy as np
import torch

from scate_gym.config import (
    Bound,
    at_least,
    check_bounds,
    finite,
    from_dict,
    non_negative,
    positive,
)
from scate_gym.vehicle import VehicleSpec
from scate_model.learn.protocol import TraversabilityPredictor
from scate_model.nav.costmap import CostMap, MapLookup
from scate_model.nav.costtogo import CostToGo
from scate_model.nav.dynamics import VehicleDynamics

__all__ = [
    "POLICIES",
    "PROFILES",
    "ClearanceCheck",
    "CostProfile",
    "ForceStability",
    "NavCostConfig",
    "NavigationCost",
    "Policy",
    "TerrainStability",
    "clearance_points_m",
    "get_policy",
    "get_profile",
    "profile_config",
    "static_load_accel_radps2",
]


_GOAL_MOVED_M = 0.05
"""A goal that moved less than this is the same goal (it is re-derived from the pose and the
ego-frame observation every step) [m]."""


_NO_PATH_RADIUS_M = 1.0
""":meth:`NavigationCost.no_path` looks for a route from the cells this close to the vehicle
[m]."""


@dataclass(frozen=True)
class Policy:
    """Weights of the two cost components and the stabilizing measure."""

    alpha1: float
    """Weight of Uncertainty."""
    alpha2: float
    """Weight of Stabilizing."""
    stabilizing: Literal["roll_pitch", "wheel_impact"]

    BOUNDS: ClassVar[dict[str, Bound]] = {"alpha1": non_negative(), "alpha2": non_negative()}
    """Accepted values of each numeric field (:func:`scate_gym.config.check_bounds`)."""

    def __post_init__(self) -> None:
        check_bounds(self, self.BOUNDS)
        if self.stabilizing not in ("roll_pitch", "wheel_impact"):
            raise ValueError(
                f"stabilizing must be 'roll_pitch' or 'wheel_impact', got {self.stabilizing!r}"
            )


POLICIES: dict[str, Policy] = {
    "scate": Policy(0.5, 0.5, "roll_pitch"),
    "no_classification": Policy(0.0, 0.5, "roll_pitch"),
    "no_regression": Policy(0.5, 0.0, "roll_pitch"),
    "wheel_impact": Policy(0.5, 0.5, "wheel_impact"),
}
"""Navigation policies by name (paper Sec. IV-B/C)."""


@dataclass(frozen=True)
class CostProfile:
    """A named set of cost terms: the :class:`NavCostConfig` fields it sets."""

    name: str
    description: str
    settings: dict[str, object]
    """:class:`NavCostConfig` field values of the profile (others keep their defaults)."""

    @property
    def terms(self) -> tuple[str, ...]:
        """The terms the profile's cost has (before a policy's ``alpha`` removes any):
        ``classification``, ``stabilizing``, ``goal``, ``speed`` and, where on,
        ``unknown``, ``body``, ``clearance``, ``cost_to_go``."""
        cfg = from_dict(NavCostConfig, dict(self.settings), where=f"profile {self.name!r}")
        out = ["classification", "stabilizing", "goal", "speed"]
        if cfg.unknown_penalty > 0:
            out.append("unknown")
        if cfg.check_body:
            out.append("body")
        if cfg.check_clearance:
            out.append("clearance")
        if cfg.goal_mode == "cost_to_go":
            out.append("cost_to_go")
        return tuple(out)


PROFILES: dict[str, CostProfile] = {
    "paper": CostProfile(
        "paper",
        "the paper's terms: classification constraint, Stabilizing, straight-line goal, speed "
        "limit",
        {
            "unknown_penalty": 0.0,
            "check_body": False,
            "check_clearance": False,
            "goal_mode": "euclidean",
        },
    ),
    "default": CostProfile(
        "default",
        "the paper's terms plus unseen-cell horizon, body and stranding checks, cost-to-go goal",
        {},
    ),
}
"""Cost profiles by name (module docstring); :data:`scate_gym.methods.COST_PROFILES` lists the
same names for the torch-free tools."""


def get_profile(name: str) -> CostProfile:
    """The :class:`CostProfile` called ``name``.

    Raises:
        ValueError: unknown name (lists the valid ones).
    """
    if not isinstance(name, str) or name not in PROFILES:
        raise ValueError(f"unknown cost profile {name!r}; valid profiles are {sorted(PROFILES)}")
    return PROFILES[name]


def profile_config(
    profile: str = "default", config: NavCostConfig | dict | None = None
) -> NavCostConfig:
    """The :class:`NavCostConfig` of ``profile`` with the fields of a ``config`` mapping on
    top; a :class:`NavCostConfig` instance is returned as is (it already says every term).

    Raises:
        ValueError: unknown profile, or an unknown or out-of-bounds field in ``config``.
    """
    prof = get_profile(profile)
    if isinstance(config, NavCostConfig):
        return config
    if config is not None and not isinstance(config, dict):
        raise TypeError(f"cost config must be a NavCostConfig or a dict, got {type(config)}")
    return from_dict(NavCostConfig, {**prof.settings, **(config or {})}, where="cost")


def get_policy(name: str) -> Policy:
    """The :class:`Policy` called ``name``.

    Raises:
        ValueError: unknown name (lists the valid ones).
    """
    if name not in POLICIES:
        raise ValueError(f"unknown policy {name!r}; valid policies are {sorted(POLICIES)}")
    return POLICIES[name]


@dataclass(frozen=True)
class NavCostConfig:
    """Cost weights (cost units per the named quantity)."""

    hard_penalty: float = 1000.0
    """Uncertainty per wheel (or body point) and step on a non-traversable cell."""
    unknown_penalty: float = 100.0
    """Uncertainty per wheel and step on an unseen or out-of-map cell."""
    unknown_horizon_s: float | None = 2.0
    """Charge ``unknown_penalty`` only on the rollout steps the vehicle reaches within this
    time [s]; ``None``: on every step (the whole 3 s horizon). Cells farther ahead will be
    scanned before the vehicle gets there (perception runs at 2-5 Hz), and the ones a rollout
    meets late are mostly the LiDAR's shadows behind terrain it can see, e.g. behind the bumps
    a 6x6 should cross."""
    check_body: bool = True
    """Also charge ``hard_penalty`` for chassis footprint points on non-traversable cells."""
    check_clearance: bool = True
    """Also charge ``hard_penalty`` for each chassis point (:func:`clearance_points_m`) whose
    terrain would strand the vehicle (:class:`ClearanceCheck`: higher than the plane through
    the wheels' map heights plus the ground clearance and the suspension's extension travel).
    The heights are the LiDAR map's; no learning."""
    clearance_margin_m: float = 0.0
    """Added to the stranding height in ``check_clearance`` [m] (negative: stricter)."""
    stabilizing_weight: float = 1.0
    """Multiplies the Stabilizing term (after ``alpha2``): the cost of one static load of force
    on one wheel for one step, in metres of goal distance for one step (module docstring)."""
    accel_ref_radps2: float | None = None
    """Angular acceleration that costs 1 in ``roll_pitch`` [rad/s^2]; default
    :func:`static_load_accel_radps2` of the vehicle (one static load at one wheel)."""
    impact_weight: float = 1.0
    """Cost of one static load of expected excess force on one wheel in ``wheel_impact``."""
    goal_weight: float = 1.0
    """Per metre of distance to the goal, per step."""
    terminal_weight: float = 10.0
    """Per metre of distance to the goal at the last step."""
    goal_radius_m: float = 1.0
    """Distances within this of the goal cost nothing [m]."""
    max_speed_mps: float = 5.0
    """Speeds above this are penalised [m/s]."""
    speed_weight: float = 20.0
    """Per (m/s)^2 above ``max_speed_mps``, per step."""
    reverse_weight: float = 5.0
    """Per m/s of reverse speed, per step."""
    goal_mode: Literal["cost_to_go", "euclidean"] = "cost_to_go"
    """Distance the goal terms charge: the shortest path over the cost map round impassable
    cells (:mod:`scate_model.nav.costtogo`, recomputed after each map update), or the straight
    line. Impassable means Uncertainty would charge the cell, so with ``alpha1 = 0``
    (``no_classification``) both are the same geometric distance."""
    ctg_inflate_m: float | None = None
    """Cells this close to an impassable one cost ``ctg_inflate_weight`` per metre in the
    cost-to-go [m]; default half the vehicle's track plus half a wheel width."""
    ctg_inflate_weight: float = 2.0
    ctg_unknown_weight: float = 1.0
    """Per-metre weight of unseen cells in the cost-to-go (1: optimistic)."""
    ctg_unreachable_m: float = 50.0
    """Added to the straight-line distance where the cost-to-go has no path [m]."""

    BOUNDS: ClassVar[dict[str, Bound]] = {
        "hard_penalty": non_negative(),
        "unknown_penalty": non_negative(),
        "unknown_horizon_s": positive(none="every step of the horizon"),
        # negative margins make the stranding check stricter, positive ones looser
        "clearance_margin_m": finite(),
        "stabilizing_weight": non_negative(),
        "accel_ref_radps2": positive(none="one static load at one wheel"),
        "impact_weight": non_negative(),
        "goal_weight": non_negative(),
        "terminal_weight": non_negative(),
        "goal_radius_m": non_negative(),
        "max_speed_mps": positive(),
        "speed_weight": non_negative(),
        "reverse_weight": non_negative(),
        "ctg_inflate_m": non_negative(none="half the track plus half a wheel width"),
        "ctg_inflate_weight": at_least(1),
        "ctg_unknown_weight": at_least(1),
        "ctg_unreachable_m": non_negative(),
    }
    """Accepted values of each numeric field (:func:`scate_gym.config.check_bounds`)."""

    def __post_init__(self) -> None:
        check_bounds(self, self.BOUNDS)
        if self.goal_mode not in ("cost_to_go", "euclidean"):
            raise ValueError(
                f"goal_mode must be 'cost_to_go' or 'euclidean', got {self.goal_mode!r}"
            )


class Stability(Protocol):
    """A Stabilizing measure: ``(K, T, W)`` map samples at the wheels and ``(K, T, nx)`` states
    -> ``stabilizing (K, T)`` [cost units before ``alpha2``] and ``invalid (K, T, W)`` bool
    (wheels whose prediction was not finite)."""

    def __call__(
        self, wheels: MapLookup, states: torch.Tensor, costmap: CostMap
    ) -> tuple[torch.Tensor, torch.Tensor]: ...


def vehicle_inertia_kgm2(spec: VehicleSpec) -> tuple[float, float]:
    """Roll and pitch inertia about the whole vehicle's centre of mass [kg m^2]: the chassis
    (``chassis_inertia_kgm2`` or a uniform box of the sprung mass) plus each wheel's unsprung
    mass at its position."""
    ixx, iyy, _ = spec.sprung_inertia_kgm2
    wheels = np.asarray(spec.wheel_positions_m)
    ixx += spec.wheel_mass_kg * float(np.sum(wheels[:, 1] ** 2))
    iyy += spec.wheel_mass_kg * float(np.sum((wheels[:, 0] - spec.com_x_m) ** 2))
    return ixx, iyy


def static_load_accel_radps2(spec: VehicleSpec) -> float:
    """The rms over the wheels of the angular acceleration (roll and pitch together) that one
    static load ``F_s`` of force at that wheel gives the vehicle,
    ``F_s * sqrt(mean_w((y_w / I_roll)^2 + ((x_w - x_c) / I_pitch)^2))`` [rad/s^2]: the
    ``roll_pitch`` Stabilizing's unit (5.1 rad/s^2 for the compact car)."""
    ixx, iyy = vehicle_inertia_kgm2(spec)
    wheels = np.asarray(spec.wheel_positions_m, dtype=np.float64)
    arm_sq = (wheels[:, 1] / ixx) ** 2 + ((wheels[:, 0] - spec.com_x_m) / iyy) ** 2
    return float(spec.static_wheel_load_n * math.sqrt(float(np.mean(arm_sq))))


class ForceStability:
    """Stabilizing from the predictor's ``wheel_force`` head (``roll_pitch`` or
    ``wheel_impact``, see the module docstring).

    Args:
        predictor: the head's owner; ``num_wheels`` must match the vehicle.
        spec: the vehicle (geometry, mass, inertia).
        mode: ``"roll_pitch"`` or ``"wheel_impact"``.
        accel_ref_radps2: angular acceleration that costs 1 (``roll_pitch``) [rad/s^2];
            ``None``: :func:`static_load_accel_radps2` of ``spec``.
        impact_weight: cost per static load of expected excess (``wheel_impact``).
    """

    def __init__(
        self,
        predictor: TraversabilityPredictor,
        spec: VehicleSpec,
        mode: Literal["roll_pitch", "wheel_impact"] = "roll_pitch",
        *,
        accel_ref_radps2: float | None = None,
        impact_weight: float = 1.0,
    ) -> None:
        if predictor.num_wheels != spec.num_wheels:
            raise ValueError(
                f"predictor has {predictor.num_wheels} wheels, vehicle {spec.name!r} has "
                f"{spec.num_wheels}"
            )
        if mode not in ("roll_pitch", "wheel_impact"):
            raise ValueError(f"mode must be 'roll_pitch' or 'wheel_impact', got {mode!r}")
        self.predictor = predictor
        self.mode = mode
        self.static_n = spec.static_wheel_load_n
        ixx, iyy = vehicle_inertia_kgm2(spec)
        wheels = np.asarray(spec.wheel_positions_m)
        self.roll_arm = torch.as_tensor(wheels[:, 1] / ixx, dtype=torch.float32)
        """(W,) roll acceleration per newton at each wheel [rad/s^2/N]."""
        self.pitch_arm = torch.as_tensor(-(wheels[:, 0] - spec.com_x_m) / iyy, dtype=torch.float32)
        """(W,) pitch acceleration per newton at each wheel [rad/s^2/N]."""
        if accel_ref_radps2 is None:
            accel_ref_radps2 = static_load_accel_radps2(spec)
        self.accel_ref = float(accel_ref_radps2)
        self.impact_weight = float(impact_weight)
        self.num_wheels = spec.num_wheels
        self.last_force_n: torch.Tensor | None = None
        self._wheel_index: torch.Tensor | None = None

    def forces(
        self, wheels: MapLookup, states: torch.Tensor, costmap: CostMap
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Mean and std ``(K, T, W)`` [N] of every wheel's peak force from one head call, and
        ``invalid (K, T, W)``; unknown cells and non-finite outputs read as the static load."""
        k, t, w = wheels.index.shape
        idx = wheels.index.permute(2, 0, 1).reshape(-1)
        speed = states[..., 3].expand(w, k, t).reshape(-1)
        heading = states[..., 2].expand(w, k, t).reshape(-1)
        if self._wheel_index is None or self._wheel_index.numel() != w * k * t:
            self._wheel_index = torch.arange(w, dtype=torch.int64).repeat_interleave(k * t)
        by_cell = getattr(self.predictor, "wheel_force_cells", None)
        if by_cell is not None:  # the head's feature half once per touched cell
            cells, rows = costmap.distinct_cells(idx)
            feats = costmap.features_at(cells)
            mean, std = by_cell(feats, rows, speed, heading, self._wheel_index)
        else:
            feats = costmap.features_at(idx)
            mean, std = self.predictor.wheel_force(feats, speed, heading, self._wheel_index)
        mean = torch.as_tensor(mean, dtype=states.dtype).reshape(w, k, t).permute(1, 2, 0)
        std = torch.as_tensor(std, dtype=states.dtype).reshape(w, k, t).permute(1, 2, 0).abs()
        invalid = ~torch.isfinite(mean + std) & wheels.known
        use = wheels.known & ~invalid
        static = torch.full_like(mean, self.static_n)
        mean = torch.where(use, mean, static)
        std = torch.where(use, std, torch.zeros_like(std))
        return mean, std, invalid

    def __call__(
        self, wheels: MapLookup, states: torch.Tensor, costmap: CostMap
    ) -> tuple[torch.Tensor, torch.Tensor]:
        mean, std, invalid = self.forces(wheels, states, costmap)
        self.last_force_n = mean
        if self.mode == "wheel_impact":
            m = mean / self.static_n - 1.0
            s = (std / self.static_n).clamp_min(1e-6)
            z = m / s
            normal = torch.distributions.Normal(0.0, 1.0)
            expected = m * normal.cdf(z) + s * torch.exp(-0.5 * z * z) / math.sqrt(2 * math.pi)
            return self.impact_weight * expected.clamp_min(0.0).sum(-1), invalid
        delta = mean - self.static_n
        var = std.square()
        roll_arm, pitch_arm = self.roll_arm.to(mean.dtype), self.pitch_arm.to(mean.dtype)
        roll = (delta * roll_arm).sum(-1)
        pitch = (delta * pitch_arm).sum(-1)
        roll_var = (var * roll_arm.square()).sum(-1)
        pitch_var = (var * pitch_arm.square()).sum(-1)
        expected_sq = roll.square() + roll_var + pitch.square() + pitch_var
        return expected_sq / self.accel_ref**2, invalid


def filled_wheel_heights(wheels: MapLookup) -> tuple[torch.Tensor, torch.Tensor]:
    """The wheels' map heights ``(..., W)`` [m], unknown wheels at the mean of the known ones,
    and ``(..., 1)`` bool: at least one wheel is known (else all heights are 0)."""
    known = wheels.known.to(wheels.height_m.dtype)
    n_known = known.sum(-1, keepdim=True)
    mean_h = (wheels.height_m * known).sum(-1, keepdim=True) / n_known.clamp_min(1.0)
    return torch.where(wheels.known, wheels.height_m, mean_h), n_known > 0


class TerrainStability:
    """Stabilizing from terrain heights alone (oracle and geometric agents): the plane fitted
    through the wheels' cell heights gives roll and pitch; the cost is
    ``(roll^2 + pitch^2) / angle_ref^2 + (roll_rate^2 + pitch_rate^2) / rate_ref^2 +
    (rms residual / twist_ref)^2``. Unknown wheels take the mean height of the known ones.

    Args:
        spec: the vehicle (wheel layout).
        dt_s: rollout step [s].
        angle_ref_rad: tilt that costs 1 [rad].
        rate_ref_radps: tilt rate that costs 1 [rad/s].
        twist_ref_m: rms distance of the wheels from their plane that costs 1 [m]; default the
            spec's suspension compression travel.
    """

    def __init__(
        self,
        spec: VehicleSpec,
        dt_s: float = 0.1,
        *,
        angle_ref_rad: float = 0.15,
        rate_ref_radps: float = 0.5,
        twist_ref_m: float | None = None,
    ) -> None:
        wheels = np.asarray(spec.wheel_positions_m)[:, :2]
        centred = wheels - wheels.mean(axis=0)
        self.wx = torch.as_tensor(centred[:, 0] / np.sum(centred[:, 0] ** 2), dtype=torch.float32)
        self.wy = torch.as_tensor(centred[:, 1] / np.sum(centred[:, 1] ** 2), dtype=torch.float32)
        self.cx = torch.as_tensor(centred[:, 0], dtype=torch.float32)
        self.cy = torch.as_tensor(centred[:, 1], dtype=torch.float32)
        self.dt_s = dt_s
        self.angle_ref = angle_ref_rad
        self.rate_ref = rate_ref_radps
        self.twist_ref = twist_ref_m if twist_ref_m is not None else spec.suspension_travel_m[0]

    def __call__(
        self, wheels: MapLookup, states: torch.Tensor, costmap: CostMap
    ) -> tuple[torch.Tensor, torch.Tensor]:
        h, _ = filled_wheel_heights(wheels)
        hc = h - h.mean(-1, keepdim=True)
        slope_x = (hc * self.wx).sum(-1)  # dz/dx in the body frame
        slope_y = (hc * self.wy).sum(-1)
        pitch, roll = torch.atan(slope_x), torch.atan(slope_y)
        resid = hc - slope_x[..., None] * self.cx - slope_y[..., None] * self.cy
        twist = resid.square().mean(-1)
        rate = torch.zeros_like(roll)
        if roll.shape[-1] > 1:
            d_roll = torch.diff(roll, dim=-1, prepend=roll[..., :1]) / self.dt_s
            d_pitch = torch.diff(pitch, dim=-1, prepend=pitch[..., :1]) / self.dt_s
            rate = (d_roll.square() + d_pitch.square()) / self.rate_ref**2
        cost = (roll.square() + pitch.square()) / self.angle_ref**2 + rate
        cost = cost + twist / self.twist_ref**2
        return cost, torch.zeros_like(wheels.known)


def body_footprint_m(spec: VehicleSpec) -> np.ndarray:
    """(P, 2) chassis-frame points checked for obstacles: the four corners of the chassis box,
    the middle of its front and rear edges and the centre of each axle [m]."""
    length, width, _ = spec.chassis_size_m
    hl, hw = 0.5 * length, 0.5 * width
    pts = [(hl, hw), (hl, -hw), (-hl, hw), (-hl, -hw), (hl, 0.0), (-hl, 0.0)]
    pts += [(x, 0.0) for x in spec.axles_x_m]
    return np.asarray(pts, dtype=np.float64)


def clearance_points_m(spec: VehicleSpec) -> np.ndarray:
    """(P, 2) chassis-frame points checked for ground clearance [m]: the
    :func:`body_footprint_m` points plus, along the centre line and at both sides, the middle
    of every pair of neighbouring axles (where a bump between the axles touches first)."""
    _, width, _ = spec.chassis_size_m
    axles = list(spec.axles_x_m)
    mids = [0.5 * (a + b) for a, b in itertools.pairwise(axles)]
    pts = [(x, y) for x in mids for y in (0.0, 0.5 * width, -0.5 * width)]
    return np.concatenate([body_footprint_m(spec), np.asarray(pts, dtype=np.float64)])


class ClearanceCheck:
    """Chassis points over terrain that would strand the vehicle (see
    :attr:`NavCostConfig.check_clearance`).

    The ground under a point ``(x, y)`` of the chassis frame, as the wheels see it, is the
    least-squares plane ``h = c0 + c1 x + c2 y`` through the wheels' contact heights; its value
    at every point is a fixed linear map of the wheel heights, ``h_points = h_wheels @ M`` with
    ``M = pinv([1, x_w, y_w]).T @ [1, x_p, y_p].T`` ``(W, P)``. The chassis bottom is
    ``ground_clearance_m`` above it. Terrain above the bottom touches the chassis; the vehicle
    is stranded only once the chassis is lifted beyond the suspension's extension travel
    (``suspension_travel_m[1]``), when the wheels hang and lose their grip. So a point costs
    where its terrain is higher than plane + clearance + extension travel (+ ``margin_m``):
    0.21 m for the compact car, 0.32 m for the suv, 0.55 m for the 6x6. Wheels on unknown
    cells take the mean height of the known ones; unknown points are never charged.

    Args:
        spec: the vehicle (wheel layout, ground clearance, suspension travel).
        margin_m: added to the stranding height [m].
    """

    def __init__(self, spec: VehicleSpec, margin_m: float = 0.0) -> None:
        wheels = np.asarray(spec.wheel_positions_m, dtype=np.float64)[:, :2]
        points = clearance_points_m(spec)
        a = np.column_stack([np.ones(len(wheels)), wheels])
        b = np.column_stack([np.ones(len(points)), points])
        self.points_body = torch.as_tensor(points, dtype=torch.float32)
        """(P, 2) the checked chassis points [m]; the first ones are :func:`body_footprint_m`'s."""
        self.plane = torch.as_tensor(np.linalg.pinv(a).T @ b.T, dtype=torch.float32)
        """(W, P) wheel heights -> plane height under each point."""
        self.strand_height_m = float(
            spec.ground_clearance_m + spec.suspension_travel_m[1] + margin_m
        )
        """Terrain this far above the wheels' plane strands the vehicle [m]."""

    def strikes(self, wheels: MapLookup, points: MapLookup) -> torch.Tensor:
        """``(K, T)`` number of points whose terrain would strand the vehicle, from the
        wheels' ``(K, T, W)`` and the points' ``(K, T, P)`` map lookups."""
        h, any_known = filled_wheel_heights(wheels)
        limit = h @ self.plane.to(h.dtype) + self.strand_height_m
        hit = points.known & (points.height_m > limit) & any_known
        return hit.sum(-1)


class NavigationCost:
    """``cost(states (K, T, nx), actions (K, T, nu)) -> (K,)`` for :class:`~scate_model.nav.smppi.
    SMPPI` (see the module docstring).

    Args:
        dynamics: the planner's vehicle model (wheel positions).
        costmap: the map the cost reads.
        stability: a Stabilizing measure (:class:`ForceStability`, :class:`TerrainStability`).
        policy: a :data:`POLICIES` name.
        config: a :class:`NavCostConfig` (used as is) or a mapping of its fields (on top of
            ``profile``'s).
        profile: a :data:`PROFILES` name.
    """

    def __init__(
        self,
        dynamics: VehicleDynamics,
        costmap: CostMap,
        stability: Stability | None,
        policy: str = "scate",
        config: NavCostConfig | dict | None = None,
        *,
        profile: str = "default",
    ) -> None:
        self.profile = get_profile(profile).name
        self.config = profile_config(profile, config)
        self.policy_name = policy
        self.policy = get_policy(policy)
        self.dynamics = dynamics
        self.costmap = costmap
        self.stability = stability
        self.body_points = torch.as_tensor(body_footprint_m(dynamics.spec), dtype=dynamics.dtype)
        self.clearance: ClearanceCheck | None = None
        if self.config.check_clearance:
            self.clearance = ClearanceCheck(dynamics.spec, self.config.clearance_margin_m)
        self.goal_xy: torch.Tensor | None = None
        self.terms: dict[str, torch.Tensor] = {}
        """Per term, ``(K,)`` summed over the horizon, of the last call."""
        cfg = self.config
        inflate = cfg.ctg_inflate_m
        if inflate is None:
            inflate = 0.5 * dynamics.spec.track_m + 0.5 * dynamics.spec.wheel_width_m
        self.cost_to_go = CostToGo(
            costmap.n,
            costmap.cell_size_m,
            inflate_m=inflate,
            inflate_weight=cfg.ctg_inflate_weight,
            unknown_weight=cfg.ctg_unknown_weight,
        )
        self._ctg: torch.Tensor | None = None
        """``(n * n + 1,)`` cost-to-go of the map's cells [m] (inf: no path; last entry -1,
        the outside-the-window sentinel), or ``None`` before :meth:`plan_goal`."""
        self._ctg_origin: np.ndarray | None = None

    def set_goal(self, goal_xy: tuple[float, float] | np.ndarray | torch.Tensor) -> None:
        """World goal (x, y) [m]."""
        goal = torch.as_tensor(np.asarray(goal_xy, dtype=np.float64), dtype=self.dynamics.dtype)
        if goal.shape != (2,) or not bool(torch.isfinite(goal).all()):
            raise ValueError(f"goal must be a finite (x, y), got {goal.tolist()}")
        if self.goal_xy is not None:
            if float(torch.linalg.vector_norm(goal - self.goal_xy)) <= _GOAL_MOVED_M:
                return  # the same goal, recomputed from the pose: keep the cost-to-go
            self._ctg = None  # another goal: the old cost-to-go no longer applies
        self.goal_xy = goal

    def plan_goal(self) -> None:
        """Recompute the cost-to-go over the cost map's current layers (call after every map
        update; a no-op with ``goal_mode = "euclidean"`` or before :meth:`set_goal`)."""
        if self.config.goal_mode != "cost_to_go" or self.goal_xy is None:
            self._ctg = None
            return
        cm = self.costmap
        known = cm.known.numpy()
        if self.policy.alpha1 > 0:
            blocked = known & (cm.q_score.numpy() < cm.config.traversable_threshold)
        else:
            blocked = np.zeros_like(known)
        dist = self.cost_to_go.compute(
            blocked, known, cm.origin_m, self.goal_xy.numpy(), self.config.goal_radius_m
        )
        flat = np.concatenate([dist.ravel(), [-1.0]])
        self._ctg = torch.as_tensor(flat, dtype=self.dynamics.dtype)
        self._ctg_origin = np.array(cm.origin_m, dtype=np.float64)

    def goal_distance(self, xy: torch.Tensor) -> torch.Tensor:
        """Distance to the goal region of world positions ``xy (..., 2)`` [m]: the cost-to-go
        inside the map window (straight line + ``ctg_unreachable_m`` where it has no path),
        the straight line outside it or without a cost-to-go."""
        assert self.goal_xy is not None
        cfg = self.config
        euclid = (
            torch.linalg.vector_norm(xy - self.goal_xy, dim=-1) - cfg.goal_radius_m
        ).clamp_min(0.0)
        ctg = self._ctg
        if ctg is None or not np.array_equal(self._ctg_origin, self.costmap.origin_m):
            return euclid
        index, inside = self.costmap.flat_index(xy)
        rows = torch.where(inside, index, torch.full_like(index, ctg.numel() - 1))
        d = ctg.index_select(0, rows.reshape(-1)).reshape(index.shape)
        d = torch.where(torch.isfinite(d), d, euclid + cfg.ctg_unreachable_m)
        return torch.where(d < 0, euclid, d)

    def no_path(self, xy: torch.Tensor) -> bool:
        """Whether the cost-to-go finds no route to the goal from world position ``xy`` (2,)
        [m]: no cell within ``_NO_PATH_RADIUS_M`` of it has a finite cost-to-go (the vehicle's
        own cell may be an inflated obstacle cell). ``False`` without a cost-to-go
        (``goal_mode = "euclidean"``, before :meth:`plan_goal`) or outside the map window."""
        ctg = self._ctg
        if ctg is None or not np.array_equal(self._ctg_origin, self.costmap.origin_m):
            return False
        index, inside = self.costmap.flat_index(torch.as_tensor(xy, dtype=self.dynamics.dtype))
        if not bool(inside):
            return False
        n = self.costmap.n
        row, col = divmod(int(index), n)
        r = max(1, math.ceil(_NO_PATH_RADIUS_M / self.costmap.cell_size_m))
        grid = ctg[: n * n].reshape(n, n)
        near = grid[max(0, row - r) : row + r + 1, max(0, col - r) : col + r + 1]
        return not bool(torch.isfinite(near).any())

    def uncertainty_parts(
        self, wheels: MapLookup, body: MapLookup | None, chassis: MapLookup | None = None
    ) -> dict[str, torch.Tensor]:
        """The summands of :meth:`uncertainty`, each ``(K, T)``: ``wheels_blocked`` (wheels on
        non-traversable cells), ``wheels_unseen`` (wheels on unknown cells, within
        ``unknown_horizon_s``), and, where given, ``body_blocked`` (``body`` footprint points
        on non-traversable cells) and ``clearance`` (``chassis``, the lookups at
        :attr:`ClearanceCheck.points_body`, over stranding terrain)."""
        cfg = self.config
        thr = self.costmap.config.traversable_threshold
        blocked = wheels.known & (wheels.score < thr)
        unknown = (~wheels.known).sum(-1)
        if cfg.unknown_horizon_s is not None:
            reached = self.dynamics.dt_s * torch.arange(1, unknown.shape[-1] + 1)
            unknown = torch.where(reached <= cfg.unknown_horizon_s + 1e-9, unknown, 0)
        parts = {
            "wheels_blocked": cfg.hard_penalty * blocked.sum(-1),
            "wheels_unseen": cfg.unknown_penalty * unknown,
        }
        if body is not None:
            parts["body_blocked"] = cfg.hard_penalty * (body.known & (body.score < thr)).sum(-1)
        if chassis is not None and self.clearance is not None:
            parts["clearance"] = cfg.hard_penalty * self.clearance.strikes(wheels, chassis)
        return parts

    def uncertainty(
        self, wheels: MapLookup, body: MapLookup | None, chassis: MapLookup | None = None
    ) -> torch.Tensor:
        """``(K, T)`` Uncertainty before ``alpha1``: the sum of :meth:`uncertainty_parts`."""
        cost = sum(self.uncertainty_parts(wheels, body, chassis).values())
        return cost.to(self.dynamics.dtype)

    def lookups(self, states: torch.Tensor) -> tuple[MapLookup, MapLookup | None, MapLookup | None]:
        """Map lookups of rollouts ``states`` (K, T, state_dim): the wheels, the body footprint
        (``None`` without ``check_body``) and the chassis points (``None`` without
        ``check_clearance``), as the Uncertainty term reads them."""
        cfg = self.config
        wheels = self.costmap.lookup(self.dynamics.wheel_positions(states))
        body, chassis = None, None
        if self.clearance is not None:
            # the clearance points start with the body footprint: one lookup for both
            chassis = self.costmap.lookup(
                self.dynamics.body_points(states, self.clearance.points_body)
            )
            if cfg.check_body:
                p = len(self.body_points)
                body = MapLookup(*(field[..., :p] for field in chassis))
        elif cfg.check_body:
            body = self.costmap.lookup(self.dynamics.body_points(states, self.body_points))
        return wheels, body, chassis

    def __call__(self, states: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
        cfg, pol = self.config, self.policy
        dtype = self.dynamics.dtype
        zeros = torch.zeros(states.shape[:-1], dtype=dtype)
        uncertainty = zeros
        invalid_cost = zeros
        stabilizing = zeros
        if pol.alpha1 > 0:
            wheels, body, chassis = self.lookups(states)
            uncertainty = self.uncertainty(wheels, body, chassis)
        else:
            wheels = self.costmap.lookup(self.dynamics.wheel_positions(states))
        if pol.alpha2 > 0 and self.stability is not None:
            stabilizing, invalid = self.stability(wheels, states, self.costmap)
            stabilizing = cfg.stabilizing_weight * stabilizing.to(dtype)
            invalid_cost = cfg.hard_penalty * invalid.sum(-1).to(dtype)
        goal = zeros
        terminal = torch.zeros(states.shape[0], dtype=dtype)
        if self.goal_xy is not None:
            dist = self.goal_distance(states[..., :2])
            goal = cfg.goal_weight * dist
            terminal = cfg.terminal_weight * dist[:, -1]
        v = states[..., 3]
        speed = cfg.speed_weight * (v - cfg.max_speed_mps).clamp_min(0.0).square()
        speed = speed + cfg.reverse_weight * (-v).clamp_min(0.0)
        per_step = pol.alpha1 * uncertainty + pol.alpha2 * stabilizing + invalid_cost
        total = (per_step + goal + speed).sum(-1) + terminal
        total = torch.nan_to_num(total, nan=math.inf)
        self.terms = {
            "uncertainty": (pol.alpha1 * uncertainty).sum(-1),
            "stabilizing": (pol.alpha2 * stabilizing).sum(-1),
            "invalid": invalid_cost.sum(-1),
            "goal": goal.sum(-1) + terminal,
            "speed": speed.sum(-1),
        }
        return total
