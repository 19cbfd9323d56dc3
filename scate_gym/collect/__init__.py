"""Self-supervised positive-unlabeled (PU) data collection (paper Sec. III-A).

Data flow, one module per stage::

    explorer.py   drive the vehicle over all traversable terrain (ground-truth obstacles only)
    runner.py     one collection run: World + Lidar + Explorer -> RunRecord (scans, wheel tracks)
    mapping.py    fuse scans into a world-frame voxel map (optional SLAM-like pose drift)
    labelling.py  wheel contact regions -> per-point, per-wheel labels (NaN where untouched)
    dataset.py    on-disk format: manifest, run files, spatial tiles; atomic and resumable
    pipeline.py   collect(config, out_dir) tying them together

No human label and no traversability definition enters: positives are points the wheels
touched, labelled with what the wheels felt. Semantic classes ride along, stored apart, for
evaluation only.
"""
