"""Record episodes to Rerun ``.rrd`` files: what the vehicle saw, what the model predicted and what
the controller considered, step by step.

:class:`EpisodeRecorder` holds its own :class:`rerun.RecordingStream` (never the global one) and
writes one ``.rrd`` file offline. It reads only what the env and the agent hand it: the
observation and ``info`` of each step, the public :class:`~scate_gym.terrain.Terrain` and
:class:`~scate_gym.vehicle.VehicleSpec`, and an optional agent debug dict (below); never the
simulator. rerun-sdk is the ``viz`` extra and is imported lazily: ``scate_gym`` imports without it.

Entity tree (world frame, ``ViewCoordinates.RIGHT_HAND_Z_UP``; metres)::

    world                     annotation context: SemanticClass id -> label, colour
    world/terrain/height      static Mesh3D, decimated to RecorderConfig.terrain_cell_m,
                              coloured by height
    world/terrain/semantic    the same mesh, coloured by SemanticClass (vertex class ids)
    world/terrain/goal        static goal circle (goal radius) and start marker
    world/obstacles/{boxes,cylinders,ellipsoids}   static primitives, class ids
    world/vehicle             Transform3D per step (chassis pose)
    world/vehicle/chassis     static Boxes3D: the chassis collision boxes (chassis frame)
    world/vehicle/wheels      Cylinders3D per step: suspension travel and Ackermann steer angle
    world/lidar/semantic      Points3D (world frame), class ids of what each ray hit
    world/lidar/predicted     the same points coloured by agent_debug["point_scores"]
    world/contacts            wheel contact points, coloured and sized by vertical force
    world/costmap             agent_debug["costmap"] draped on the terrain, coloured by cost
    world/plan/rollouts       agent_debug["rollouts"], coloured by agent_debug["rollout_costs"]
    world/plan/chosen         agent_debug["plan"]
    plots/vehicle/{speed_mps, roll_deg, pitch_deg}, plots/goal/distance_m
    plots/wheel_force_n/{mean, peak}      one series per wheel (VehicleSpec wheel order)
    plots/reward/{total, <term>}          the reward and each of info["reward_terms"]
    plots/action/{throttle, steer}        the action chosen at that step (log_agent)
    plots/costs/<name>                    agent_debug["costs"]
    events                    TextLog: chassis strikes, collisions, the outcome

Timelines: ``step`` (sequence; 0 is the reset, then one per ``env.step``) and ``sim_time``
(duration, ``info["time_s"]``). The default blueprint opens on a 3D view of ``world`` (tabs: by
height, by semantic class, by the model's prediction) beside time-series views of ``plots``.

**Agent debug dict** (every key optional; nothing is logged for a missing key, and an entity
that had data is cleared when its key goes missing). All positions are in the world frame [m]:

- ``point_scores``: ``(N,)`` per-point score in [0, 1] (1 = normal/traversable, green; 0 = red),
  aligned with the rows of ``obs["points"]`` (N = rays, masked like the points) or with the valid
  rows only (N = ``obs["mask"].sum()``).
- ``costmap``: mapping with ``values`` ``(H, W)`` float (row i along +y, column j along +x; NaN =
  unknown, not drawn), ``origin_m`` ``(2,)`` world (x, y) of the centre of cell [0, 0],
  ``cell_size_m`` float, optional ``yaw_rad`` (rotation of the grid's +x axis about z, default 0)
  and ``range`` ``(lo, hi)`` (colour scale; default the finite min and max of ``values``). Drawn
  0.05 m above the terrain.
- ``rollouts``: ``(K, T, 2 | 3)`` sampled rollout positions; 2D ones are drawn 0.15 m above the
  terrain. At most ``RecorderConfig.max_rollouts`` are logged (the cheapest when ``rollout_costs``
  is given, else every k-th).
- ``rollout_costs``: ``(K,)`` total cost of each rollout (colour: low green, high red).
- ``plan``: ``(T, 2 | 3)`` the chosen path.
- ``costs``: mapping name -> float, e.g. ``{"uncertainty": .., "stabilizing": ..}``.

Agents hand it over by a ``debug() -> dict | None`` method, called after ``act``
(:func:`agent_debug` reads it). It is logged at the step of the observation the agent acted on,
together with the action it chose (``plots/action``).

Modules: :mod:`~scate_gym.recording.config` (:class:`RecorderConfig`, the lazy rerun import),
:mod:`~scate_gym.recording.scene` (terrain, goal, obstacles: static),
:mod:`~scate_gym.recording.vehicle` (pose, wheels, LiDAR, contacts, plots, events),
:mod:`~scate_gym.recording.planner` (the agent debug dict: scores, cost map, rollouts, plan),
:mod:`~scate_gym.recording.blueprint` (the viewer layout), :mod:`~scate_gym.recording.colors`
and :mod:`~scate_gym.recording.recorder` (:class:`EpisodeRecorder`, which logs them all).

Example::

    obs, info = env.reset(seed=0)  # the terrain exists after the reset
    with EpisodeRecorder("ep.rrd", env.unwrapped.terrain, env.unwrapped.vehicle) as rec:
        rec.log_reset(obs, info)
        done = False
        while not done:
            action = agent.act(obs, info)
            rec.log_agent(action=action, agent_debug=agent_debug(agent))
            obs, reward, terminated, truncated, info = env.step(action)
            rec.log_step(obs, info, reward=reward)
            done = terminated or truncated
"""

from __future__ import annotations

from scate_gym.recording.blueprint import blueprint
from scate_gym.recording.colors import CLASS_COLORS
from scate_gym.recording.config import INSTALL_HINT, RecorderConfig, require_rerun
from scate_gym.recording.planner import AGENT_DEBUG_KEYS, agent_debug
from scate_gym.recording.recorder import EpisodeRecorder

__all__ = [
    "AGENT_DEBUG_KEYS",
    "CLASS_COLORS",
    "INSTALL_HINT",
    "EpisodeRecorder",
    "RecorderConfig",
    "agent_debug",
    "blueprint",
    "require_rerun",
]
