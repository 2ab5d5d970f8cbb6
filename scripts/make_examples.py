"""Write the example inputs of the README's `swmctl ask` commands (docs/examples/).

For each world: the first camera frame of an expert episode of seed 6000 (an evaluation seed, so
no shipped model trained on it) and the expert's first 16 actions from that frame, as .npy.
Deterministic: re-running writes the same files.

    python scripts/make_examples.py
"""

from __future__ import annotations

import tempfile
from pathlib import Path

import numpy as np
from PIL import Image

from swmctl.data.collect import collect
from swmctl.data.store import TrajectoryStore
from swmctl.envs import CollectConfig

OUT = Path(__file__).resolve().parents[1] / "docs" / "examples"
EXAMPLES = {"langtable": "push_red_moon_to_blue_cube", "ogbench": "stack_blue_yellow"}


def main() -> None:
    OUT.mkdir(parents=True, exist_ok=True)
    for world, task in EXAMPLES.items():
        with tempfile.TemporaryDirectory() as tmp:
            cfg = CollectConfig(env=world, policy="expert", task=task, max_steps=16)
            collect(cfg, [6000], Path(tmp) / "c")
            store = TrajectoryStore(Path(tmp) / "c")
            ep = store.load(6000)
        Image.fromarray(ep.rgb[0]).save(OUT / f"{world}_frame.png")
        np.save(OUT / f"{world}_actions.npy", np.asarray(ep.actions[:16], np.float32))
        print(f"{world}: {task} seed 6000 -> {OUT}/{world}_frame.png, {world}_actions.npy {ep.actions[:16].shape}")


if __name__ == "__main__":
    main()
