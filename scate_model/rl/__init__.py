"""Reinforcement-learning baselines (stable-baselines3 PPO / SAC) on the BEV observation.

- :mod:`scate_model.rl.features`: a small CNN feature extractor for the Dict observation of
  :class:`scate_gym.observations.BevEncoder`;
- :mod:`scate_model.rl.train`: :func:`~scate_model.rl.train.train` (resumable, vectorised,
  periodic held-out evaluation, CSV logs, learning curve, manifest), built from
  :mod:`~scate_model.rl.config` (:class:`~scate_model.rl.config.TrainConfig`),
  :mod:`~scate_model.rl.envs` (env factories), :mod:`~scate_model.rl.evaluation`
  (:func:`~scate_model.rl.evaluation.evaluate`) and :mod:`~scate_model.rl.artifacts` (run
  folder files);
- :mod:`scate_model.rl.agent`: :class:`~scate_model.rl.agent.RLAgent`, a saved policy as a
  benchmark agent (``"scate_model.rl.agent:RLAgent"``);
- :mod:`scate_model.rl.cli`: ``scate-rl train`` / ``scate-rl eval``.

Needs the ``rl`` extra (``pip install "scate-gym[rl]"``).
"""
