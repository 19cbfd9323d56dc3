"""The navigation stage: a predictor's output as a cost map, driven by Smooth MPPI.

``costmap`` (2.5D grid from any
:class:`~scate_model.learn.predictor.TraversabilityPredictor`) -> ``costtogo`` (distance to
the goal over the map) -> ``costs`` (the paper's cost terms and the profiles) -> ``dynamics``
(vehicle model for rollouts) -> ``smppi`` (the controller) -> ``agents`` (what the benchmark
drives, with ``recovery`` when they stand still); ``plots`` draws a drive.
"""
