"""Copy a finished ``scate-rl train`` run into the shipped policies, ``scate_model/policies``.

    python benchmarks/ship_policy.py RUN_DIR METHOD

writes ``scate_model/policies/<METHOD>/<vehicle>/``: ``manifest.json``, ``policy.zip`` (without
optimizer moments, :func:`scate_model.rl.train.slim_policy`), ``train.csv``, ``eval.csv`` and
``learning_curve.png``; the resumable ``checkpoints/`` stay in the run folder.
"""

from __future__ import annotations

import shutil
import sys
from pathlib import Path

from scate_gym.vehicle import load_vehicle
from scate_model.rl.agent import DEFAULT_POLICY_ROOT, RLAgent, read_manifest
from scate_model.rl.train import slim_policy

FILES = ("manifest.json", "policy.zip", "train.csv", "eval.csv", "learning_curve.png")


def main(argv: list[str]) -> int:
    if len(argv) != 2:
        print(__doc__, file=sys.stderr)
        return 2
    run, method = Path(argv[0]), argv[1]
    manifest = read_manifest(run)
    if manifest.get("status") != "done" or not (run / "policy.zip").is_file():
        print(f"{run}: not a finished run (no policy.zip); train it to the end", file=sys.stderr)
        return 2
    dest = DEFAULT_POLICY_ROOT / method / manifest["vehicle"]["name"]
    dest.mkdir(parents=True, exist_ok=True)
    for name in FILES:
        if (run / name).is_file():
            shutil.copy2(run / name, dest / name)
    slim_policy(dest)
    # it loads: the manifest, the observation layout and the model agree
    RLAgent(dest, vehicle=load_vehicle(manifest["vehicle"]["name"]))
    size = sum(f.stat().st_size for f in dest.iterdir())
    print(f"shipped {dest} ({size / 1e6:.2f} MB)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
