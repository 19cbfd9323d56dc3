"""ScaTE's learning and navigation stages, and the RL baselines (all need torch).

Along the data path (ARCHITECTURE.md):

- :mod:`scate_model.learn`: the traversability model. Training crops from a ``scate-collect``
  dataset (``data``), KD-tree neighbour indices (``neighbours``), the RandLA-Net backbone
  (``randlanet``) and ScaTE heads (``model``), losses, training (``scate-train``),
  checkpoints, calibration, evaluation (``scate-eval``, Table I) and the :class:`Predictor`
  with its protocol (``predictor``).
- :mod:`scate_model.nav`: navigation on a learned map. The 2.5D cost map (``costmap``),
  cost-to-go, cost terms and profiles (``costs``), vehicle dynamics, Smooth MPPI (``smppi``),
  the agents the benchmark drives (``agents``) and drive plots (``plots``).
- :mod:`scate_model.rl`: reinforcement-learning baselines on stable-baselines3 (extra ``rl``).
"""
