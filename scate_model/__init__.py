"""ScaTE learning half: the traversability model, its baselines, cost maps, SMPPI and agents.

Along the data path (ARCHITECTURE.md):

- :mod:`scate_model.data`: training crops from a ``scate-collect`` dataset;
  :mod:`scate_model.neighbours`: the KD-tree indices RandLA-Net needs;
- :mod:`scate_model.randlanet`, :mod:`scate_model.model`: backbone and heads;
  :mod:`scate_model.losses`: ScaTE's and the baselines' losses;
- :mod:`scate_model.train` (``scate-train``), :mod:`scate_model.checkpoint`,
  :mod:`scate_model.evaluate` (``scate-eval``), :mod:`scate_model.predictor` (inference);
- :mod:`scate_model.costmap`, :mod:`scate_model.dynamics`, :mod:`scate_model.smppi`,
  :mod:`scate_model.navcost`, :mod:`scate_model.agents`: navigation;
- :mod:`scate_model.rl`: reinforcement-learning baselines (extra ``rl``).
"""
