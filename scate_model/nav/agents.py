"""Navigation agents on ``ScaTE-OffRoad-v0``: LiDAR -> cost map -> Smooth MPPI -> action.

Every agent has ``reset()``, ``act(obs, info) -> action`` (``(2,)`` float32 in [-1, 1], never
NaN), ``debug()`` (the recorder's agent-debug dict, see :mod:`scate_gym.recording`) and a
``for_vehicle(vehicle)`` factory, so the benchmark runner and ``scate-drive`` take them by import
string (``"scate_model.nav.agents:OracleAgent"``). They read from ``info``: ``position_m``,
``rpy_rad``, ``body_velocity_mps``, ``steer_angle_rad`` and ``lidar_points_world`` (plus
``lidar_semantic`` for the oracle), and ``obs["goal"]`` and ``obs["mask"]``.

- :class:`SMPPIAgent`: the ScaTE navigator; a learned :class:`TraversabilityPredictor` (from a
  checkpoint, or given) fills the map, the cost is :class:`~scate_model.nav.costs.NavigationCost`
  with the chosen policy and the head-based Stabilizing term.
- :class:`OracleAgent`: the same map and controller from the simulator's ground truth: given the
  episode's ``terrain``, each LiDAR point scores 1 where this vehicle can drive on it and 0
  where not (:func:`scate_gym.ground_truth.point_labels`: obstacle classes, and terrain too
  steep, too high a step or stranding for its spec), heights are the true terrain's; without a
  terrain, points of TREE, BUSH, PILLAR or ROCK score 0 and heights are the noise-free LiDAR
  points'. Stabilizing from terrain geometry
  (:class:`~scate_model.nav.costs.TerrainStability`).
- :class:`GeometricAgent`: no learning: a cell is non-traversable where the LiDAR height map is
  too steep, has too big a step or is too rough for the vehicle; Stabilizing from terrain
  geometry.

Every agent takes a cost ``profile`` (:data:`~scate_model.nav.costs.PROFILES`: ``paper`` or
``default``, the default) and recovers when it stands still (:mod:`scate_model.nav.recovery`:
relax the map threshold, back off, widen the search; ``recovery=`` settings, on by default);
``agent.recovery`` counts what it did in the episode.

Perception runs every ``perception_every`` control steps (default 2: 5 Hz at the env's 10 Hz
control; the :class:`SMPPIAgent` 5, 2 Hz, on a local map fused from its last 8 scans,
:mod:`scate_model.nav.fusion`), control every step. All randomness comes from one
``torch.Generator`` seeded by ``seed`` at every ``reset()``: same seed, same actions, bitwise.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path
from typing import Any, Literal

import numpy as np
import torch
import torch.nn.functional as F

from scate_gym.config import from_dict
from scate_gym.ground_truth import GroundTruth, ground_truth, point_labels
from scate_gym.semantics import OBSTACLE_CLASSES
from scate_gym.terrain import Terrain
from scate_gym.vehicle import VehicleSpec, load_vehicle
from scate_model.learn.protocol import TraversabilityPredictor
from scate_model.nav.costmap import CostMap, CostMapConfig
from scate_model.nav.costs import (
    ForceStability,
    NavCostConfig,
    NavigationCost,
    Stability,
    TerrainStability,
    get_policy,
    get_profile,
)
from scate_model.nav.dynamics import VehicleDynamics, state_from_info
from scate_model.nav.fusion import FusionConfig, ScanFusion
from scate_model.nav.recovery import Recovery, RecoveryConfig
from scate_model.nav.smppi import SMPPI, SMPPIConfig

__all__ = [
    "DEFAULT_CONTACT_SHARE",
    "FUSED_PERCEPTION_EVERY",
    "GeometricAgent",
    "OracleAgent",
    "SMPPIAgent",
    "load_predictor",
]

_REAR_SKIP_M = 0.5
"""A back-off's path is checked from this far behind the vehicle [m]."""

_SAFE_ACTION = np.array([-1.0, 0.0], dtype=np.float32)
"""Brake, steer straight: what an agent returns if planning produced a non-finite action."""


def load_predictor(checkpoint: str | Path, vehicle: str) -> TraversabilityPredictor:
    """``scate_model.learn.predictor.Predictor.from_checkpoint(checkpoint)``, checked for
    ``vehicle``.

    Raises:
        ImportError: ``scate_model.learn.predictor`` is not available.
        ValueError: the checkpoint was trained for another vehicle.
    """
    try:
        from scate_model.learn.predictor import Predictor  # lazy: heavy, and optional here
    except ImportError as exc:
        raise ImportError(
            f"cannot load checkpoint {str(checkpoint)!r}: scate_model.learn.predictor is not "
            f"available ({exc}); pass predictor= to use another TraversabilityPredictor"
        ) from exc
    predictor = Predictor.from_checkpoint(checkpoint)
    if predictor.vehicle != vehicle:
        raise ValueError(
            f"checkpoint {str(checkpoint)!r} was trained for vehicle {predictor.vehicle!r}, "
            f"not {vehicle!r}; use a checkpoint of {vehicle!r}"
        )
    return predictor


FUSED_PERCEPTION_EVERY = 5
"""The :class:`SMPPIAgent`'s control steps between map updates: 2 Hz at the env's 10 Hz, the
rate ``scate-collect`` fuses its training maps at; each update encodes the fused local map
(:mod:`scate_model.nav.fusion`), which took 1 to 5 times a single scan's encode time in
``benchmarks/results/perf/fusion.json`` (measured beside other jobs)."""

DEFAULT_CONTACT_SHARE = 0.99
"""The ``contact_share`` an :class:`SMPPIAgent` calibrates its threshold on by default: a cell
is traversable where it scores at least as high as 99 % of the vehicle's own wheel contacts
(the 1 % quantile, ``Predictor.from_checkpoint(path).positive_score_quantile(0.01)``: 0.225
compact car, 0.228 suv, 0.195 6x6 with the shipped ScaTE checkpoints)."""


def _auto_contact_share(
    predictor: TraversabilityPredictor, costmap: CostMapConfig | dict | None
) -> float | None:
    """:data:`DEFAULT_CONTACT_SHARE` where it applies (stored quantiles, no threshold set in
    a ``costmap`` mapping, no :class:`CostMapConfig` given), else ``None``."""
    if isinstance(costmap, CostMapConfig):
        return None
    if costmap is not None and "traversable_threshold" in costmap:
        return None
    meta = getattr(predictor, "meta", None)
    if not isinstance(meta, dict) or meta.get("positive_score_quantiles") is None:
        return None
    if not hasattr(predictor, "positive_score_quantile"):
        return None
    return DEFAULT_CONTACT_SHARE


def _calibrated_costmap(
    predictor: TraversabilityPredictor, contact_share: float, costmap: CostMapConfig | dict | None
) -> CostMapConfig:
    """``costmap`` with ``traversable_threshold`` at the score that ``contact_share`` of the
    predictor's training positives reach (see ``SMPPIAgent``)."""
    if not 0.0 < contact_share < 1.0:
        raise ValueError(f"contact_share must be in (0, 1), got {contact_share!r}")
    quantile = getattr(predictor, "positive_score_quantile", None)
    if quantile is None:
        raise ValueError(
            f"contact_share needs a predictor with positive_score_quantile(); "
            f"{type(predictor).__name__} has none"
        )
    if isinstance(costmap, CostMapConfig):
        base = costmap  # its threshold is replaced
    else:
        if costmap is not None and "traversable_threshold" in costmap:
            raise ValueError("give either contact_share or costmap.traversable_threshold, not both")
        base = from_dict(CostMapConfig, dict(costmap or {}), where="costmap")
    try:
        threshold = float(quantile(1.0 - contact_share))
    except ValueError as exc:  # PredictionError (a ValueError): no stored quantiles
        raise ValueError(f"contact_share={contact_share}: {exc}") from exc
    threshold = min(max(threshold, 1e-6), 1.0)
    return dataclasses.replace(base, traversable_threshold=threshold)


class _MapAgent:
    """Shared loop: perceive into the cost map, plan with SMPPI, act (see the module doc)."""

    def __init__(
        self,
        vehicle: VehicleSpec | str,
        policy: str = "scate",
        *,
        seed: int = 0,
        smppi: SMPPIConfig | dict | None = None,
        costmap: CostMapConfig | dict | None = None,
        cost: NavCostConfig | dict | None = None,
        profile: str = "default",
        recovery: RecoveryConfig | dict | None = None,
        perception_every: int = 2,
        feature_dim: int = 0,
        dt_s: float = 0.1,
    ) -> None:
        self.spec = load_vehicle(vehicle) if isinstance(vehicle, str) else vehicle
        get_policy(policy)
        self.profile = get_profile(profile).name
        """The cost profile (:data:`~scate_model.nav.costs.PROFILES`)."""
        if perception_every < 1:
            raise ValueError(f"perception_every must be >= 1, got {perception_every}")
        self.policy = policy
        self.seed = int(seed)
        self.perception_every = int(perception_every)
        self.dynamics = VehicleDynamics(self.spec, dt_s=dt_s)
        if isinstance(smppi, dict):
            smppi = from_dict(SMPPIConfig, {"dt_s": dt_s, **smppi}, where="smppi")
        self.smppi_config = smppi or SMPPIConfig(dt_s=dt_s)
        self.costmap = CostMap(costmap, feature_dim=feature_dim)
        self.cost = NavigationCost(
            self.dynamics, self.costmap, None, policy, cost, profile=self.profile
        )
        self.cost_config = self.cost.config
        self.cost.stability = self._stability()
        self.generator = torch.Generator().manual_seed(self.seed)
        self.controller = SMPPI(
            self.dynamics,
            self.cost,
            self.dynamics.nx,
            self.dynamics.action_min,
            self.dynamics.action_max,
            self.dynamics.action_rate_max,
            self.smppi_config,
            generator=self.generator,
        )
        self._steps = 0
        self._debug: dict[str, Any] | None = None
        self._point_scores: np.ndarray | None = None
        if isinstance(recovery, dict):
            recovery = from_dict(RecoveryConfig, recovery, where="recovery")
        self.recovery_config = recovery or RecoveryConfig()
        levels = self._relax_levels() if get_policy(policy).alpha1 > 0 else []
        self._recovery = Recovery(
            self.recovery_config,
            dt_s,
            levels=levels,
            set_threshold=self._set_threshold,
            base_threshold=self.costmap.config.traversable_threshold,
            set_search=self.controller.set_search,
        )

    @property
    def recovery(self) -> dict[str, int]:
        """How often each recovery behaviour happened this episode
        (:data:`~scate_model.nav.recovery.RECOVERY_COUNTS`)."""
        return dict(self._recovery.counts)

    @property
    def traversable_threshold(self) -> float:
        """The map threshold in force (lower than the agent's own while relaxed)."""
        return self.costmap.config.traversable_threshold

    @classmethod
    def for_vehicle(cls, vehicle: VehicleSpec | str, **kwargs: Any) -> Any:
        """An agent for ``vehicle`` (the runner's factory convention)."""
        return cls(vehicle, **kwargs)

    # hooks ------------------------------------------------------------------
    def _stability(self) -> Stability | None:
        return TerrainStability(self.spec, self.dynamics.dt_s)

    def _perceive(self, obs: dict[str, np.ndarray], info: dict[str, Any], xy: np.ndarray) -> None:
        raise NotImplementedError

    def _relax_levels(self) -> list[float]:
        """The relaxed map thresholds, loosest last (none by default)."""
        return []

    def _set_threshold(self, threshold: float) -> None:
        self.costmap.set_threshold(threshold)
        self.cost.plan_goal()

    def _rear_clear(self, state: torch.Tensor, distance_m: float) -> bool:
        """Whether reversing straight ``distance_m`` from ``state`` keeps the wheels (and the
        body footprint, with ``check_body``) off non-traversable cells of the map, from
        :data:`_REAR_SKIP_M` behind the vehicle on (where it stands may be an inflated obstacle
        cell it must leave); always ``True`` for a policy without the classification term."""
        if get_policy(self.policy).alpha1 <= 0:
            return True
        start = min(_REAR_SKIP_M, float(distance_m))
        n = max(2, math.ceil((distance_m - start) / (0.5 * self.costmap.cell_size_m)) + 1)
        back = torch.linspace(start, float(distance_m), n, dtype=state.dtype)
        states = state.reshape(1, 1, -1).repeat(1, n, 1)
        yaw = state[2]
        states[0, :, 0] = state[0] - back * torch.cos(yaw)
        states[0, :, 1] = state[1] - back * torch.sin(yaw)
        wheels, body, _ = self.cost.lookups(states)
        parts = self.cost.uncertainty_parts(wheels, body)
        hits = parts["wheels_blocked"].sum()
        if "body_blocked" in parts:
            hits = hits + parts["body_blocked"].sum()
        return not bool(hits > 0)

    # loop -------------------------------------------------------------------
    def reset(self) -> None:
        """Forget the map, the plan and the recovery state; reseed the generator with
        ``seed``."""
        self.generator.manual_seed(self.seed)
        self.costmap.reset()
        self._recovery.reset()
        self.controller.reset()
        self._steps = 0
        self._debug = None
        self._point_scores = None

    def act(self, obs: dict[str, np.ndarray], info: dict[str, Any] | None = None) -> np.ndarray:
        """Action ``(2,)`` float32 = (throttle, steer) in [-1, 1], never NaN.

        Raises:
            ValueError: ``info`` lacks the pose or the LiDAR points (env made with
                ``lidar=None``).
        """
        if info is None or "position_m" not in info:
            raise ValueError("act() needs the env's info dict (position_m, rpy_rad, ...)")
        state = state_from_info(info)
        xy = state[:2].double().numpy()
        yaw = float(state[2])
        gx, gy = (float(v) for v in np.nan_to_num(np.asarray(obs["goal"], dtype=np.float64)))
        c, s = math.cos(yaw), math.sin(yaw)
        self.cost.set_goal((xy[0] + c * gx - s * gy, xy[1] + s * gx + c * gy))
        if self._steps % self.perception_every == 0:
            if "lidar_points_world" not in info:
                raise ValueError(
                    "info has no 'lidar_points_world': make the env with a LiDAR (lidar='hdl32')"
                )
            self.costmap.recentre(xy)
            self._perceive(obs, info, xy)
            self.cost.plan_goal()
        self._steps += 1
        reverse = self._recovery.update(
            xy,
            float(np.hypot(gx, gy)),
            self.cost.no_path(state[:2]),
            lambda d: self._rear_clear(state, d),
            float(state[3]),
        )
        if reverse and self.controller.states is not None:
            action = np.array([self.recovery_config.backoff_throttle, 0.0], dtype=np.float32)
            self.controller.hold(torch.as_tensor(action))  # the next plan starts from it
            self._record_debug()
            return action
        action = self.controller.command(state).numpy().astype(np.float32)
        if not np.isfinite(action).all():
            action = _SAFE_ACTION.copy()
            self.controller.reset(torch.as_tensor(action))
        action = np.clip(action, -1.0, 1.0)
        self._record_debug()
        return action

    def _record_debug(self) -> None:
        ctl = self.controller
        assert ctl.states is not None and ctl.costs is not None and ctl.weights is not None
        weights = ctl.weights
        terms = {
            name: float((weights * torch.nan_to_num(v, posinf=0.0)).sum())
            for name, v in self.cost.terms.items()
        }
        self._debug = {
            "costmap": self.costmap.debug(),
            "rollouts": ctl.states[..., :2].numpy(),
            "rollout_costs": torch.nan_to_num(ctl.costs, posinf=1e12).numpy(),
            "plan": ctl.nominal_states[:, :2].numpy() if ctl.nominal_states is not None else None,
            "costs": terms,
        }
        if self._point_scores is not None:
            self._debug["point_scores"] = self._point_scores
        self._debug = {k: v for k, v in self._debug.items() if v is not None}

    def debug(self) -> dict[str, Any] | None:
        """The recorder's agent-debug dict of the last ``act`` (costmap, rollouts, plan,
        costs, point_scores), or ``None`` before the first."""
        return self._debug

    @staticmethod
    def _valid_points(obs: dict[str, np.ndarray], info: dict[str, Any]) -> np.ndarray:
        pts = np.asarray(info["lidar_points_world"], dtype=np.float32)
        mask = obs.get("mask")
        keep = np.ones(len(pts), bool) if mask is None else np.asarray(mask).astype(bool)
        return keep & np.isfinite(pts).all(axis=1)


class SMPPIAgent(_MapAgent):
    """The ScaTE navigator (module docstring): learned map, SMPPI, policy by name.

    Args:
        vehicle: vehicle spec or shipped name; must be the predictor's vehicle.
        checkpoint: path of a ``scate_model.learn.predictor.Predictor`` checkpoint (loaded at
            construction, the module imported only then).
        policy: ``scate`` (default), ``no_classification``, ``no_regression``, ``wheel_impact``.
        predictor: a :class:`TraversabilityPredictor` instead of a checkpoint.
        seed: seed of the controller's generator (re-applied at every ``reset``).
        smppi, costmap, cost: :class:`SMPPIConfig`, :class:`CostMapConfig`,
            :class:`NavCostConfig` or mappings of their fields.
        contact_share: calibrate the cost map's ``traversable_threshold`` on the vehicle's own
            wheel contacts instead of the classifier's 0.5: a cell is traversable where its
            score is at least that of this share (in (0, 1)) of the training positives, read
            from the checkpoint's ``positive_score_quantiles`` (:mod:`scate_model.learn.calibrate`;
            no label involved). ``"auto"`` (default): :data:`DEFAULT_CONTACT_SHARE` (0.99)
            where the predictor has stored quantiles and ``costmap`` sets no threshold, else
            the costmap config's threshold; ``None``: always the config's threshold (0.5
            unless set, the paper's).
        fusion: :class:`~scate_model.nav.fusion.FusionConfig` or a mapping of its fields: the
            predictor reads a local map of the latest scans (default 8 scans within 24 m),
            the density it was trained on; ``{"scans": 1}``: each scan alone.
        perception_every: control steps between cost-map updates (default
            :data:`FUSED_PERCEPTION_EVERY`, 5: 2 Hz, the rate the collection fuses scans at;
            the other agents' default is 2).

    Raises:
        ValueError: neither or both of ``checkpoint`` and ``predictor``; a predictor (or
            checkpoint) for another vehicle or wheel count; unknown policy; ``contact_share``
            outside (0, 1), given with a ``costmap`` mapping that sets
            ``traversable_threshold`` (a :class:`CostMapConfig` instance has its threshold
            replaced), or with a predictor without stored quantiles.
        ImportError: ``checkpoint`` given and ``scate_model.learn.predictor`` missing.
    """

    def __init__(
        self,
        vehicle: VehicleSpec | str,
        checkpoint: str | Path | None = None,
        policy: str = "scate",
        *,
        predictor: TraversabilityPredictor | None = None,
        contact_share: float | Literal["auto"] | None = "auto",
        fusion: FusionConfig | dict | None = None,
        perception_every: int = FUSED_PERCEPTION_EVERY,
        **kwargs: Any,
    ) -> None:
        spec = load_vehicle(vehicle) if isinstance(vehicle, str) else vehicle
        get_policy(policy)
        if (checkpoint is None) == (predictor is None):
            raise ValueError(
                "SMPPIAgent needs exactly one of checkpoint= (a Predictor checkpoint path) or "
                "predictor= (a TraversabilityPredictor)"
            )
        if predictor is None:
            assert checkpoint is not None
            predictor = load_predictor(checkpoint, spec.name)
        if predictor.vehicle != spec.name:
            raise ValueError(
                f"predictor was trained for vehicle {predictor.vehicle!r}, not {spec.name!r}"
            )
        if predictor.num_wheels != spec.num_wheels:
            raise ValueError(
                f"predictor has {predictor.num_wheels} wheels, {spec.name!r} has {spec.num_wheels}"
            )
        self.predictor = predictor
        self.checkpoint = checkpoint
        if contact_share == "auto":
            contact_share = _auto_contact_share(predictor, kwargs.get("costmap"))
        elif isinstance(contact_share, str):
            raise ValueError(
                f"contact_share must be a number in (0, 1), 'auto' or None, got {contact_share!r}"
            )
        self.contact_share = contact_share
        """The share the map's threshold was calibrated on (``None``: not calibrated)."""
        if contact_share is not None:
            kwargs["costmap"] = _calibrated_costmap(predictor, contact_share, kwargs.get("costmap"))
        self.skipped_scans = 0
        """Scans the network could not process (too few points), map left unchanged."""
        if isinstance(fusion, dict):
            fusion = from_dict(FusionConfig, fusion, where="fusion")
        self.fusion = ScanFusion(fusion)
        """The local map of the latest scans fed to the predictor (:mod:`~.fusion`)."""
        super().__init__(
            spec,
            policy,
            feature_dim=int(predictor.feature_dim),
            perception_every=perception_every,
            **kwargs,
        )

    @classmethod
    def for_vehicle(
        cls,
        vehicle: VehicleSpec | str,
        checkpoint: str | Path | None = None,
        policy: str = "scate",
        *,
        model: str = "scate",
        **kwargs: Any,
    ) -> SMPPIAgent:
        """The navigator for ``vehicle`` with ``checkpoint``, by default the shipped checkpoint
        of ``model`` (``scate``, ``svdd``, ``soft_svdd``, ``nnpu``: that method's classifier
        and its regression heads in the ScaTE cost), see
        :func:`scate_model.learn.shipped.require_checkpoint`.

        Raises:
            FileNotFoundError: the checkpoint is missing (the message gives the command that
                trains it).
        """
        from scate_model.learn.shipped import require_checkpoint

        spec = load_vehicle(vehicle) if isinstance(vehicle, str) else vehicle
        if checkpoint is None and kwargs.get("predictor") is None:
            checkpoint = require_checkpoint(spec.name, model)
        return cls(spec, checkpoint, policy, **kwargs)

    def reset(self) -> None:
        """As :meth:`_MapAgent.reset`, and forget the fused scans."""
        super().reset()
        self.fusion.reset()

    def _relax_levels(self) -> list[float]:
        """The scores that :attr:`RecoveryConfig.relax_shares` of the vehicle's training
        contacts reach, where the map is calibrated on them (``contact_share``); else none."""
        share = self.contact_share
        quantile = getattr(self.predictor, "positive_score_quantile", None)
        if share is None or quantile is None:
            return []
        shares = [s for s in self.recovery_config.relax_shares if s > share]
        return [min(max(float(quantile(1.0 - s)), 1e-6), 1.0) for s in shares]

    def _stability(self) -> Stability | None:
        cfg = self.cost_config
        mode = get_policy(self.policy).stabilizing
        return ForceStability(
            self.predictor,
            self.spec,
            mode,
            accel_ref_radps2=cfg.accel_ref_radps2,
            impact_weight=cfg.impact_weight,
        )

    def _perceive(self, obs: dict[str, np.ndarray], info: dict[str, Any], xy: np.ndarray) -> None:
        keep = self._valid_points(obs, info)
        pts = np.asarray(info["lidar_points_world"], dtype=np.float32)[keep]
        from scate_model.learn.predictor import PredictionError

        try:
            self.costmap.integrate(self.predictor, self.fusion.add(pts, xy))
        except PredictionError:
            # a scan too sparse for the network (e.g. pointing at the sky after a jump): keep
            # the map as it was; the planner goes on with what it has seen
            self.skipped_scans += 1
            return
        look = self.costmap.lookup(torch.as_tensor(pts[:, :2]))
        self._point_scores = np.where(look.known.numpy(), look.score.numpy(), 0.0)


class OracleAgent(_MapAgent):
    """The cost map from ground truth (module docstring), same controller and cost structure.

    Args:
        vehicle: vehicle spec or shipped name.
        policy: a policy name (Stabilizing is geometric whatever the policy).
        terrain: the episode's :class:`Terrain` (the episode runner sets it after each reset);
            when given, map heights are its true heights and, with ``vehicle_truth``, point
            scores this vehicle's ground truth; else the LiDAR points' heights and the
            obstacle classes.
        vehicle_truth: score points by :func:`scate_gym.ground_truth.point_labels` (computed
            once per terrain) where the terrain is known; ``False``: obstacle or not.
        **kwargs: as :class:`SMPPIAgent` (seed, smppi, costmap, cost, profile, recovery,
            perception_every).
    """

    def __init__(
        self,
        vehicle: VehicleSpec | str,
        policy: str = "scate",
        *,
        terrain: Terrain | None = None,
        vehicle_truth: bool = True,
        **kwargs: Any,
    ) -> None:
        costmap = kwargs.pop("costmap", None)
        if isinstance(costmap, dict):
            costmap = {"score_reduce": "min", **costmap}
        costmap = costmap or CostMapConfig(score_reduce="min")
        super().__init__(vehicle, policy, costmap=costmap, **kwargs)
        self.vehicle_truth = bool(vehicle_truth)
        self._truth: GroundTruth | None = None
        self._truth_of: Terrain | None = None
        self.terrain = terrain
        self._obstacle_lut = np.zeros(256, dtype=bool)
        for c in OBSTACLE_CLASSES:
            self._obstacle_lut[c % 256] = True

    def truth(self) -> GroundTruth | None:
        """The vehicle's ground truth of :attr:`terrain` (computed on first use per terrain),
        or ``None`` without a terrain or ``vehicle_truth``."""
        if self.terrain is None or not self.vehicle_truth:
            return None
        if self._truth is None or self._truth_of is not self.terrain:
            self._truth = ground_truth(self.terrain, self.spec)
            self._truth_of = self.terrain
        return self._truth

    def point_scores(self, points: np.ndarray, semantic: np.ndarray) -> np.ndarray:
        """(N,) float32 score of world points (N, 3) [m] with their classes (N,): 1 where the
        vehicle can drive on them, else 0 (module docstring)."""
        truth = self.truth()
        if truth is not None:
            assert self.terrain is not None
            ok = point_labels(self.terrain, self.spec, points, semantic, truth=truth)
        else:
            ok = ~(self._obstacle_lut[semantic % 256] & (semantic >= 0))
        return ok.astype(np.float32)

    def _perceive(self, obs: dict[str, np.ndarray], info: dict[str, Any], xy: np.ndarray) -> None:
        if "lidar_semantic" not in info:
            raise ValueError("OracleAgent needs info['lidar_semantic'] (an env with a LiDAR)")
        keep = self._valid_points(obs, info)
        pts = np.asarray(info["lidar_points_world"], dtype=np.float32)[keep]
        sem = np.asarray(info["lidar_semantic"]).astype(np.int64)[keep]
        scores = torch.as_tensor(self.point_scores(pts, sem))
        self.costmap.insert(pts, None, scores)
        if self.terrain is not None:
            cx, cy = self.costmap.cell_centres()
            true_h = torch.as_tensor(self.terrain.height_at(cx, cy), dtype=self.costmap.dtype)
            seen = self.costmap.seen
            self.costmap.height_mean_m = torch.where(seen, true_h, self.costmap.height_mean_m)
            self.costmap.refresh()
        self._point_scores = scores.numpy()


class GeometricAgent(_MapAgent):
    """Cost from the slope, step and roughness of the LiDAR height map (module docstring).

    A cell's score is ``clamp(1 - 0.5 * max(slope / max_slope, step / max_step, std /
    max_roughness), 0, 1)``, so it is non-traversable (< 0.5) exactly where one measure
    exceeds its limit: slope of the mean-height surface (central differences), step = the
    larger of the cell's vertical point extent and the largest mean-height difference to a
    neighbour, roughness = the points' height standard deviation in the cell.

    Args:
        vehicle: vehicle spec or shipped name.
        policy: a policy name (Stabilizing is geometric whatever the policy).
        max_slope_deg: default half the spec's static tipping angle [deg].
        max_step_m: default the smaller of the ground clearance and half the wheel radius [m].
        max_roughness_m: default half of ``max_step_m`` [m].
        **kwargs: as :class:`SMPPIAgent`.
    """

    def __init__(
        self,
        vehicle: VehicleSpec | str,
        policy: str = "scate",
        *,
        max_slope_deg: float | None = None,
        max_step_m: float | None = None,
        max_roughness_m: float | None = None,
        **kwargs: Any,
    ) -> None:
        super().__init__(vehicle, policy, **kwargs)
        spec = self.spec
        self.max_slope_deg = (
            0.5 * spec.static_tipping_angle_deg if max_slope_deg is None else max_slope_deg
        )
        self.max_step_m = (
            min(spec.ground_clearance_m, 0.5 * spec.wheel_radius_m)
            if max_step_m is None
            else max_step_m
        )
        self.max_roughness_m = 0.5 * self.max_step_m if max_roughness_m is None else max_roughness_m
        for key in ("max_slope_deg", "max_step_m", "max_roughness_m"):
            value = getattr(self, key)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"{key} must be > 0, got {value!r}")

    def _relax_levels(self) -> list[float]:
        """Thresholds at which a cell is non-traversable only where a measure exceeds its
        limit times one of :attr:`RecoveryConfig.relax_limit_factors`."""
        base = self.costmap.config.traversable_threshold
        return [1.0 - f * (1.0 - base) for f in self.recovery_config.relax_limit_factors]

    def geometric_score(self, costmap: CostMap) -> torch.Tensor:
        """``(n, n)`` score from the height layers of ``costmap`` (1 where unseen)."""
        seen = costmap.seen
        h = costmap.q_height_m
        known = costmap.known
        c = costmap.cell_size_m
        hp = F.pad(h[None, None], (1, 1, 1, 1), mode="replicate")[0, 0]
        kp = F.pad(known[None, None].float(), (1, 1, 1, 1))[0, 0] > 0
        step = torch.zeros_like(h)
        grad_x = torch.zeros_like(h)
        grad_y = torch.zeros_like(h)
        n = costmap.n
        for di, dj in ((-1, 0), (1, 0), (0, -1), (0, 1), (-1, -1), (-1, 1), (1, -1), (1, 1)):
            nb = hp[1 + di : 1 + di + n, 1 + dj : 1 + dj + n]
            nk = kp[1 + di : 1 + di + n, 1 + dj : 1 + dj + n] & known
            step = torch.maximum(step, torch.where(nk, (nb - h).abs(), torch.zeros_like(h)))
        right, left = hp[1:-1, 2:], hp[1:-1, :-2]
        up, down = hp[2:, 1:-1], hp[:-2, 1:-1]
        kr, kl, ku, kd = kp[1:-1, 2:], kp[1:-1, :-2], kp[2:, 1:-1], kp[:-2, 1:-1]
        grad_x = torch.where(kr & kl, (right - left) / (2 * c), grad_x)
        grad_y = torch.where(ku & kd, (up - down) / (2 * c), grad_y)
        slope_deg = torch.rad2deg(torch.atan(torch.sqrt(grad_x.square() + grad_y.square())))
        extent = torch.where(seen, costmap.height_max_m - costmap.height_min_m, 0.0)
        step = torch.maximum(step, extent)
        ratio = torch.maximum(
            torch.maximum(slope_deg / self.max_slope_deg, step / self.max_step_m),
            costmap.height_std_m / self.max_roughness_m,
        )
        score = (1.0 - 0.5 * ratio).clamp(0.0, 1.0)
        return torch.where(seen, score, torch.ones_like(score))

    def _perceive(self, obs: dict[str, np.ndarray], info: dict[str, Any], xy: np.ndarray) -> None:
        keep = self._valid_points(obs, info)
        pts = np.asarray(info["lidar_points_world"], dtype=np.float32)[keep]
        self.costmap.insert(pts, None, torch.ones(len(pts)))
        self.costmap.set_score(self.geometric_score(self.costmap))
        look = self.costmap.lookup(torch.as_tensor(pts[:, :2]))
        self._point_scores = np.where(look.known.numpy(), look.score.numpy(), 0.0)
