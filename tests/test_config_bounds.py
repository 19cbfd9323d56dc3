"""Every numeric field of the env, world, LiDAR, BEV, cost, cost-map, SMPPI and suite configs
refuses NaN, infinities and values outside its range with an error naming the field."""

from __future__ import annotations

import dataclasses
import math
import re
import types
import typing
from typing import Any

import gymnasium as gym
import pytest

import scate_gym  # noqa: F401 - registers the env ids
from scate_gym.bench.suite import Suite, parse_suite
from scate_gym.config import Bound, check_bounds
from scate_gym.env import EnvConfig, RewardConfig
from scate_gym.lidar import LidarConfig
from scate_gym.observations import BevConfig
from scate_gym.world import WorldConfig
from scate_model.nav.costmap import CostMapConfig
from scate_model.nav.costs import POLICIES, NavCostConfig, Policy
from scate_model.nav.recovery import RecoveryConfig
from scate_model.nav.smppi import SMPPIConfig

SUITE = {
    "name": "t",
    "vehicles": ["suv"],
    "scenes": ["scenario_1"],
    "methods": ["pure_pursuit"],
    "seeds": 2,
}

BASES: dict[type, Any] = {
    EnvConfig: EnvConfig(),
    RewardConfig: RewardConfig(),
    WorldConfig: WorldConfig(),
    LidarConfig: LidarConfig(),
    BevConfig: BevConfig(),
    Policy: POLICIES["scate"],
    NavCostConfig: NavCostConfig(),
    CostMapConfig: CostMapConfig(),
    SMPPIConfig: SMPPIConfig(),
    RecoveryConfig: RecoveryConfig(),
    Suite: parse_suite(SUITE),
}

FINITE_ONLY: dict[tuple[type, str], str] = {
    **{
        (RewardConfig, name): "a terminal reward is a bonus or a penalty: either sign is meant"
        for name in (
            "success",
            "collision",
            "rollover",
            "out_of_bounds",
            "stuck",
            "timeout",
            "physics_diverged",
        )
    },
    (LidarConfig, "mount_xyz_m"): "a sensor may sit anywhere on or off the chassis [m]",
    (LidarConfig, "mount_rpy_deg"): "any orientation is a rotation; angles wrap [deg]",
    (BevConfig, "height_range_m"): "any window with low < high (checked apart) [m]",
    (NavCostConfig, "clearance_margin_m"): "negative is stricter, positive looser [m]",
}
"""Numeric fields that accept every finite value, and why."""


def _numeric(tp: Any) -> tuple[type, bool] | None:
    """(int or float, is_tuple) for a numeric annotation (optionally ``| None``)."""
    if typing.get_origin(tp) in (typing.Union, types.UnionType):
        rest = [a for a in typing.get_args(tp) if a is not type(None)]
        return _numeric(rest[0]) if len(rest) == 1 else None
    if tp in (int, float):
        return tp, False
    if typing.get_origin(tp) is tuple:
        args = [a for a in typing.get_args(tp) if a is not Ellipsis]
        if args and all(a in (int, float) for a in args):
            return (int if all(a is int for a in args) else float), True
    return None


def _fields(cls: type) -> dict[str, tuple[type, bool]]:
    hints = typing.get_type_hints(cls)
    return {
        f.name: kind
        for f in dataclasses.fields(cls)
        if (kind := _numeric(hints[f.name])) is not None
    }


CASES = [(cls, name) for cls in BASES for name in _fields(cls)]


def _with(cls: type, name: str, value: Any) -> Any:
    base = BASES[cls]
    kind, is_tuple = _fields(cls)[name]
    if is_tuple:
        current = getattr(base, name) or ((1.0 if kind is float else 1),) * 3
        value = (value, *current[1:])
    return dataclasses.replace(base, **{name: value})


def _refused(cls: type, name: str, value: Any) -> str:
    with pytest.raises(ValueError, match=rf"\b{re.escape(name)}\b") as info:
        _with(cls, name, value)
    return str(info.value)


def _out_of_range(bound: Bound, integer: bool) -> list[float]:
    step = 1 if integer else 0.5
    out = []
    if bound.lo > -math.inf:
        out.append(bound.lo if bound.lo_open else bound.lo - step)
    if bound.hi < math.inf:
        out.append(bound.hi if bound.hi_open else bound.hi + step)
    return [int(v) if integer else float(v) for v in out]


@pytest.mark.parametrize("cls", list(BASES), ids=lambda c: c.__name__)
def test_every_numeric_field_has_a_bound(cls: type) -> None:
    assert set(cls.BOUNDS) == set(_fields(cls))
    for name, bound in cls.BOUNDS.items():
        assert (not bound.bounded) == ((cls, name) in FINITE_ONLY), (cls.__name__, name)
    check_bounds(BASES[cls], cls.BOUNDS)  # the defaults are valid


@pytest.mark.parametrize(("cls", "name"), CASES, ids=[f"{c.__name__}.{n}" for c, n in CASES])
def test_bad_numbers_are_refused_naming_the_field(cls: type, name: str) -> None:
    bound = cls.BOUNDS[name]
    kind, _ = _fields(cls)[name]
    integer = kind is int
    for bad in (math.nan, math.inf, -math.inf):
        message = _refused(cls, name, bad)
        assert bound.describe(integer) in message
    for bad in _out_of_range(bound, integer):
        message = _refused(cls, name, bad)
        assert f"got {bad!r}" in message and bound.describe(integer) in message
    if integer:
        assert "an integer" in _refused(cls, name, 2.5)
        assert "an integer" in _refused(cls, name, True)
    if bound.none is None:
        with pytest.raises(ValueError, match=rf"\b{re.escape(name)}\b.*got None"):
            dataclasses.replace(BASES[cls], **{name: None})
    else:
        assert getattr(dataclasses.replace(BASES[cls], **{name: None}), name) is None


def test_none_is_refused_where_it_means_nothing() -> None:
    with pytest.raises(ValueError, match=r"stuck_time_s must be > 0, got None"):
        EnvConfig(stuck_time_s=None)
    assert EnvConfig(time_limit_s=None).time_limit_s is None


def test_gym_make_names_the_field_and_range() -> None:
    with pytest.raises(
        ValueError, match=r"time_limit_s must be > 0 \(or None for the scene default\), got -5\.0"
    ):
        gym.make("ScaTE-OffRoad-v0", time_limit_s=-5.0)
    with pytest.raises(ValueError, match=r"reward: success must be a finite number, got nan"):
        gym.make("ScaTE-OffRoad-v0", reward={"success": math.nan})
    with pytest.raises(ValueError, match=r"physics_hz \(240\) must be a multiple of control_hz"):
        gym.make("ScaTE-OffRoad-v0", control_hz=7)
    with pytest.raises(ValueError, match=r"noise_sigma\[1\] must be > 0, got -1\.0"):
        SMPPIConfig(noise_sigma=(1.0, -1.0))


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ({"sensor": {"range_noise_std_m": math.nan}}, r"range_noise_std_m must be a finite"),
        ({"sensor": {"range_noise_std_m": math.inf}}, r"range_noise_std_m must be a finite"),
        ({"env": {"stuck_time_s": -1.0}}, r"\[env\]: stuck_time_s must be > 0, got -1\.0"),
        ({"env": {"lidar": {"max_range_m": math.inf}}}, r"lidar: max_range_m must be > 0"),
        ({"max_steps": True}, r"max_steps must be an integer >= 1"),
    ],
)
def test_suite_numbers_are_checked_when_parsed(change: dict[str, Any], message: str) -> None:
    with pytest.raises(ValueError, match=message):
        parse_suite({**SUITE, **change})
