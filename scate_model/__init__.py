"""ScaTE learning half: RandLA-Net backbone, traversability heads, training, cost maps, SMPPI.

Empty for now: the model, training and navigation land with their own issues. The package is
declared already so that the wheel layout (``scate_gym`` never imports torch, ``scate_model``
does) is fixed from the start.
"""
