"""The learning stage: from a ``scate-collect`` dataset to a
:class:`~scate_model.learn.predictor.Predictor`.

``data`` (training crops) -> ``neighbours`` (KD-tree indices) -> ``randlanet`` (backbone) ->
``model`` (ScaTE heads) -> ``losses`` -> ``train`` (``scate-train``) -> ``checkpoint`` ->
``calibrate`` / ``evaluate`` (``scate-eval``, Table I) -> ``predictor`` (inference, and the
:class:`~scate_model.learn.predictor.TraversabilityPredictor` protocol navigation reads).
``config`` holds the strict TOML configs, ``shipped`` the paths of the shipped checkpoints.
"""
