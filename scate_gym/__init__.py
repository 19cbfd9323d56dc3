"""ScaTE-Gym: off-road navigation with self-supervised, vehicle-specific traversability.

Importing the package registers the environments:

- ``ScaTE-OffRoad-v0`` (compact car by default; every keyword of
  :class:`scate_gym.env.EnvConfig` is accepted by ``gym.make``),
- ``ScaTE-OffRoad-CompactCar-v0``, ``ScaTE-OffRoad-SUV-v0``, ``ScaTE-OffRoad-6x6-v0``: the same
  class with ``vehicle`` preset.
"""

from __future__ import annotations

from gymnasium.envs.registration import register, registry

__version__ = "0.2.0"

ENV_IDS: dict[str, dict[str, str]] = {
    "ScaTE-OffRoad-v0": {},
    "ScaTE-OffRoad-CompactCar-v0": {"vehicle": "compact_car"},
    "ScaTE-OffRoad-SUV-v0": {"vehicle": "suv"},
    "ScaTE-OffRoad-6x6-v0": {"vehicle": "offroad_6x6"},
}
"""Registered environment ids and the keywords each one presets."""

for _env_id, _kwargs in ENV_IDS.items():
    if _env_id not in registry:
        register(id=_env_id, entry_point="scate_gym.env:OffRoadEnv", kwargs=dict(_kwargs))
