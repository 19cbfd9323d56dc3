"""Train an RL baseline (PPO or SAC, stable-baselines3) on ``ScaTE-OffRoad-v0`` with the BEV
observation of :mod:`scate_gym.observations`, and evaluate saved policies.

Output folder of :func:`train`::

    manifest.json          config, seed, versions, vehicle spec, observation layout, eval seeds,
                           status ("running" / "done"), timesteps of the last checkpoint
    policy.zip             the final model (when done)
    checkpoints/last.zip   the last checkpoint (and last_replay.pkl for SAC)
    checkpoints/last_state.json  what else resuming needs: the global RNG states (torch, numpy,
                           random), each training env's replay record
                           (:class:`~scate_model.rl.envs.Replayable`), the episode counters
    train.csv              one row per finished training episode
    eval.csv               one row per periodic evaluation and scene
    learning_curve.png     episode return and evaluation rates against env steps

Every file is written atomically (temp file + rename). Rerunning :func:`train` on the same folder
with the same config and seed resumes from the last checkpoint (``steps`` may grow; the one
place that uses SB3's own ``load``, which unpickles, on a folder this run wrote: a policy is
loaded for acting without unpickling, see :mod:`scate_model.rl.agent`); CSV rows
after that checkpoint are dropped, so nothing is counted twice.

Exact resume (PPO): checkpoints are taken at rollout boundaries (the first rollout start at or
after every ``checkpoint_every_steps``, and at the end), where the rollout buffer is empty.
Each holds the model and optimiser (``last.zip``), the torch / numpy / ``random`` RNG states,
every env's replay record (the RNG states before its current episode's reset and the actions
since, replayed into the fresh envs of the resumed run) and the ``VecMonitor`` episode
counters. A resumed PPO run therefore continues bit for bit: the same weights, the same
``train.csv`` rows, as the uninterrupted run (``tests/scate_model/rl/test_resume.py``), given the
same config, machine and thread counts. What is not restored: wall-clock fields (``wall_s``,
the progress bar); the ScaTE channels' per-terrain prediction cache (``rl_ppo_scate``: a
replayed perception may run the network where the original reused the cache, so that run
resumes from the replayed observation, logged as not bit for bit); for SAC, nothing beyond the
replay buffer is guaranteed bitwise. A
checkpoint without its state file (an older run) resumes as before: RNGs reseeded with
``seed + timesteps`` and envs reset.

Seeds: training env ``i`` resets first with ``seed + i`` (``split="train"``: terrain seeds of a
``random``-layout scene from its train range), SB3 is seeded with ``seed`` (SB3 itself also seeds
the global ``random``/numpy/torch RNGs there). Periodic and CLI evaluations use reset seeds
``eval_seed + k`` on ``split="test"``: a ``random``-layout scene draws its terrains from the
held-out test range; a fixed-layout scene (``train``, ``scenario_*``) only varies the start
jitter.

The run is split by concern: :mod:`~scate_model.rl.config` (:class:`TrainConfig`),
:mod:`~scate_model.rl.envs` (env factories), :mod:`~scate_model.rl.evaluation`
(:func:`evaluate`), :mod:`~scate_model.rl.artifacts` (manifest, CSVs, learning curve, policy
files) and this module, the training loop; the names of all five are importable from here.
"""

from __future__ import annotations

import json
import math
import os
import random
import time
from collections import deque
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from scate_gym.io import atomic_write, atomic_write_json
from scate_gym.lidar import make_lidar_config
from scate_gym.progress import progress_bar
from scate_gym.terrain import load_scene
from scate_gym.vehicle import load_vehicle
from scate_model.rl.agent import LAST_CHECKPOINT, MANIFEST, POLICY_FILE, RLAgent
from scate_model.rl.agent import policy_kwargs as network_kwargs
from scate_model.rl.artifacts import (
    EVAL_CSV,
    TRAIN_CSV,
    RunCsv,
    check_resume,
    new_manifest,
    plot_learning_curve,
    save_inference_policy,
    save_policy,
    slim_policy,
)
from scate_model.rl.config import ENV_ID, TrainConfig, make_train_config
from scate_model.rl.envs import (
    get_env_states,
    make_encoder,
    make_env,
    make_vec_env,
    set_env_states,
)
from scate_model.rl.evaluation import EvalResult, evaluate

__all__ = [
    "ENV_ID",
    "EvalResult",
    "TrainConfig",
    "evaluate",
    "make_encoder",
    "make_env",
    "make_train_config",
    "make_vec_env",
    "plot_learning_curve",
    "save_inference_policy",
    "save_policy",
    "slim_policy",
    "train",
]

LAST_STATE = Path("checkpoints") / "last_state.json"
"""The resume state next to ``checkpoints/last.zip`` (see the module docstring)."""


def rng_state() -> dict[str, Any]:
    """JSON-able states of the global torch, numpy and ``random`` generators."""
    import torch

    # SB3 draws minibatch permutations from numpy's global generator
    kind, keys, pos, has_gauss, gauss = np.random.get_state()  # noqa: NPY002
    version, internal, gauss_next = random.getstate()
    return {
        "torch": torch.get_rng_state().tolist(),
        "numpy": [kind, keys.tolist(), int(pos), int(has_gauss), float(gauss)],
        "random": [version, list(internal), gauss_next],
    }


def set_rng_state(state: dict[str, Any]) -> None:
    """Restore :func:`rng_state`."""
    import torch

    torch.set_rng_state(torch.tensor(state["torch"], dtype=torch.uint8))
    kind, keys, pos, has_gauss, gauss = state["numpy"]
    keys = np.array(keys, dtype=np.uint32)
    np.random.set_state((kind, keys, pos, has_gauss, gauss))  # noqa: NPY002
    version, internal, gauss_next = state["random"]
    random.setstate((version, tuple(internal), gauss_next))


def _restore(model: Any, venv: Any, state: dict[str, Any]) -> list[int]:
    """Put a loaded model and a fresh vector env where the checkpoint ``state`` left them;
    returns the envs whose replay did not reach the checkpoint's observation (their replayed
    observation replaces it: an env whose state the replay cannot re-derive, e.g. the ScaTE
    channels' terrain cache, which is not checkpointed).

    Raises:
        RuntimeError: the checkpoint holds no last observation.
    """
    set_rng_state(state["rng"])
    obs = set_env_states(venv, state["envs"])
    last = model._last_obs
    if last is None:
        raise RuntimeError("the checkpoint holds no last observation to continue from")
    differ = [
        i
        for i, o in enumerate(obs)
        if not all(np.array_equal(np.asarray(last[key][i]), value) for key, value in o.items())
    ]
    if differ:
        model._last_obs = {key: np.stack([o[key] for o in obs]) for key in last}
    monitor = state["monitor"]
    venv.episode_returns = np.array(monitor["episode_returns"], dtype=np.float32)
    venv.episode_lengths = np.array(monitor["episode_lengths"], dtype=np.int32)
    venv.episode_count = int(monitor["episode_count"])
    return differ


def _build_model(config: TrainConfig, venv: Any, seed: int) -> Any:
    from stable_baselines3 import PPO, SAC

    policy_kwargs = network_kwargs(config.as_dict())  # the network RLAgent rebuilds on load
    if config.algo == "ppo":
        return PPO(
            "MultiInputPolicy",
            venv,
            n_steps=config.n_steps,
            batch_size=config.batch_size,
            n_epochs=config.n_epochs,
            learning_rate=config.learning_rate,
            gamma=config.gamma,
            gae_lambda=config.gae_lambda,
            clip_range=config.clip_range,
            ent_coef=config.ent_coef,
            policy_kwargs=policy_kwargs,
            seed=seed,
            device="cpu",
            verbose=0,
        )
    return SAC(
        "MultiInputPolicy",
        venv,
        buffer_size=config.buffer_size,
        learning_starts=config.learning_starts,
        batch_size=config.sac_batch_size,
        train_freq=config.train_freq,
        gradient_steps=config.gradient_steps,
        learning_rate=config.learning_rate,
        gamma=config.gamma,
        policy_kwargs=policy_kwargs,
        seed=seed,
        device="cpu",
        verbose=0,
    )


def train(
    config: TrainConfig,
    *,
    seed: int,
    out: str | Path,
    progress: bool = True,
    log: Callable[[str], None] | None = None,
) -> Path:
    """Train (or resume) a policy into ``out``; returns ``out/policy.zip``.

    Args:
        config: the :class:`TrainConfig`.
        seed: seed of SB3 and of the training envs' first resets (see the module docstring).
        out: the run folder (created; an earlier run of the same config and seed is resumed).
        progress: show a progress bar on stderr.
        log: called with one line per evaluation and checkpoint (default: nothing).

    Raises:
        ValueError: a bad config (unknown vehicle, scene or LiDAR preset) or ``out`` holding
            something else (see :func:`~scate_model.rl.artifacts.check_resume`); nothing in
            ``out`` is changed then.
    """
    from stable_baselines3.common.callbacks import BaseCallback

    say = log or (lambda _line: None)
    out = Path(out)
    load_vehicle(config.vehicle)
    for scene in config.scenes:
        load_scene(scene)
    make_lidar_config(config.lidar)
    encoder = make_encoder(config)
    manifest = check_resume(out, config, seed)
    if manifest is not None and manifest.get("status") == "done":
        if manifest["timesteps"] >= config.steps and (out / POLICY_FILE).is_file():
            say(f"{out}: already trained to {manifest['timesteps']} steps")
            return out / POLICY_FILE
    out.mkdir(parents=True, exist_ok=True)
    import torch

    update_threads = config.update_threads or os.cpu_count() or 1
    train_csv, eval_csv = RunCsv(out / "train.csv", TRAIN_CSV), RunCsv(out / "eval.csv", EVAL_CSV)
    resume_from = None
    if manifest is not None and manifest.get("checkpoint"):
        resume_from = manifest["checkpoint"]
    elif manifest is not None:
        manifest = None  # interrupted before the first checkpoint: start over
    if manifest is None:
        manifest = new_manifest(config, seed, encoder)
    manifest["config"] = config.as_dict()
    manifest["status"] = "running"
    atomic_write_json(out / MANIFEST, manifest)

    threads_before = torch.get_num_threads()
    torch.set_num_threads(config.torch_threads)
    wall0 = time.perf_counter() - float(manifest.get("wall_s", 0.0))
    venv = None
    initial = int(resume_from["timesteps"]) if resume_from else 0
    bar = progress_bar(config.steps, "train", "step", enabled=progress, initial=initial)
    try:
        venv = make_vec_env(config)
        if resume_from:
            from stable_baselines3 import PPO, SAC

            cls = {"ppo": PPO, "sac": SAC}[config.algo]
            # force_reset=False: keep the checkpoint's last observation (the replayed envs are
            # there); the fallback below drops it, so that learn() resets the envs.
            model = cls.load(out / LAST_CHECKPOINT, env=venv, device="cpu", force_reset=False)
            replay = out / "checkpoints" / "last_replay.pkl"
            if config.algo == "sac" and replay.is_file():
                model.load_replay_buffer(replay)
            state = None
            if (out / LAST_STATE).is_file():
                state = json.loads((out / LAST_STATE).read_text())
            if state is not None and state.get("timesteps") == model.num_timesteps:
                differ = _restore(model, venv, state)
                how = (
                    f"envs {differ} replayed to another observation: not bit for bit"
                    if differ
                    else "exact"
                )
                say(f"resuming {out} from {model.num_timesteps} steps ({how})")
            else:
                model.set_random_seed(seed + model.num_timesteps)
                model._last_obs = None  # envs start new episodes
                say(f"resuming {out} from {model.num_timesteps} steps (envs reset)")
        else:
            model = _build_model(config, venv, seed)
        # Rows logged after the checkpoint the model comes from would be counted twice.
        train_csv.truncate(model.num_timesteps)
        eval_csv.truncate(model.num_timesteps)
        title = f"{config.algo.upper()} {config.vehicle} on {', '.join(config.scenes)}, seed {seed}"
        scenes_of_env = [config.scenes[i % len(config.scenes)] for i in range(venv.num_envs)]

        def checkpoint(timesteps: int) -> None:
            state = {
                "timesteps": timesteps,
                "rng": rng_state(),
                "envs": get_env_states(venv),
                "monitor": {
                    "episode_returns": [float(v) for v in venv.episode_returns],
                    "episode_lengths": [int(v) for v in venv.episode_lengths],
                    "episode_count": int(venv.episode_count),
                },
            }
            atomic_write_json(out / LAST_STATE, state)
            atomic_write(out / LAST_CHECKPOINT, lambda tmp: model.save(tmp))
            if config.algo == "sac":
                replay = out / "checkpoints" / "last_replay.pkl"
                atomic_write(replay, lambda tmp: model.save_replay_buffer(tmp))
            manifest["checkpoint"] = {"timesteps": timesteps, "path": str(LAST_CHECKPOINT)}
            manifest["timesteps"] = timesteps
            manifest["wall_s"] = time.perf_counter() - wall0
            atomic_write_json(out / MANIFEST, manifest)
            say(f"checkpoint at {timesteps} steps")

        def run_eval(timesteps: int) -> list[EvalResult]:
            agent = RLAgent.from_model(model, encoder)
            results = evaluate(
                agent,
                vehicle=config.vehicle,
                scenes=config.scenes,
                episodes=config.eval_episodes,
                lidar=config.lidar,
                seed=config.eval_seed,
                env_kwargs={
                    "start_jitter_m": config.start_jitter_m,
                    "start_jitter_yaw_deg": config.start_jitter_yaw_deg,
                    "time_limit_s": config.time_limit_s,
                },
            )
            wall = time.perf_counter() - wall0
            eval_csv.append(
                [
                    {
                        "timesteps": timesteps,
                        "scene": r.scene,
                        "episodes": r.episodes,
                        "success_rate": r.success_rate,
                        "rollover_rate": r.rollover_rate,
                        "collision_rate": r.collision_rate,
                        "mean_return": f"{r.mean_return:.4f}",
                        "mean_steps": r.mean_steps,
                        "wall_s": f"{wall:.1f}",
                    }
                    for r in results
                ]
            )
            plot_learning_curve(out, title)
            for r in results:
                say(
                    f"eval at {timesteps} steps, {r.scene}: success {r.success_rate:.2f} "
                    f"rollover {r.rollover_rate:.2f} collision {r.collision_rate:.2f} "
                    f"return {r.mean_return:.1f}"
                )
            return results

        every_eval, every_ckpt = config.eval_every_steps, config.checkpoint_every_steps
        recent: deque[float] = deque(maxlen=20)

        class Monitor(BaseCallback):
            def _init_callback(self) -> None:
                n = self.model.num_timesteps
                self.next_eval = (n // every_eval + 1) * every_eval if every_eval else math.inf
                self.next_ckpt = (n // every_ckpt + 1) * every_ckpt
                self.last = n
                self.last_ckpt = n

            def _on_rollout_start(self) -> None:
                torch.set_num_threads(config.torch_threads)
                n = self.model.num_timesteps
                # at a rollout boundary (empty rollout buffer): the exact-resume point
                if n >= self.next_ckpt and n > self.last_ckpt:
                    self.next_ckpt = (n // every_ckpt + 1) * every_ckpt
                    self.last_ckpt = n
                    checkpoint(n)

            def _on_rollout_end(self) -> None:
                if config.algo == "ppo":
                    torch.set_num_threads(update_threads)

            def _on_step(self) -> bool:
                n = self.num_timesteps
                rows = []
                for i, (done, info) in enumerate(
                    zip(self.locals["dones"], self.locals["infos"], strict=True)
                ):
                    if done and "episode" in info:
                        rows.append(
                            {
                                "timesteps": n,
                                "env": i,
                                "scene": scenes_of_env[i],
                                "episode_return": f"{info['episode']['r']:.4f}",
                                "episode_steps": info["episode"]["l"],
                                "outcome": info.get("outcome", ""),
                                "wall_s": f"{time.perf_counter() - wall0:.1f}",
                            }
                        )
                if rows:
                    train_csv.append(rows)
                    recent.extend(float(r["episode_return"]) for r in rows)
                    bar.set_postfix(ret=f"{np.mean(recent):.1f}", refresh=False)
                bar.update(n - self.last)
                self.last = n
                if n >= self.next_eval:
                    self.next_eval = (n // every_eval + 1) * every_eval
                    run_eval(n)
                return True

        remaining = config.steps - model.num_timesteps
        if remaining > 0:
            model.learn(
                total_timesteps=remaining,
                callback=Monitor(),
                reset_num_timesteps=not resume_from,
                progress_bar=False,
            )
        torch.set_num_threads(config.torch_threads)
        final = model.num_timesteps
        if (manifest.get("checkpoint") or {}).get("timesteps") != final:
            checkpoint(final)
        if not eval_csv.rows() or int(eval_csv.rows()[-1]["timesteps"]) != final:
            run_eval(final)
        plot_learning_curve(out, title)
        manifest["wall_s"] = time.perf_counter() - wall0
        save_policy(model, out, config=config, seed=seed, manifest=manifest)
    finally:
        bar.close()
        if venv is not None:
            venv.close()
        torch.set_num_threads(threads_before)
    return out / POLICY_FILE
