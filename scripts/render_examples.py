"""Save one first frame of each LangTable block set (the pictures in README.md)."""

from __future__ import annotations

import sys
from pathlib import Path

from PIL import Image

from swmctl.envs.langtable import LangTableEnv


def main(out_dir: str = "docs/img", seed: int = 0) -> None:
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    for ood, name in ((False, "train"), (True, "ood")):
        env = LangTableEnv(ood=ood)
        obs, info = env.reset(seed=seed)
        path = out / f"langtable_{name}.png"
        Image.fromarray(obs).save(path)
        print(path, ", ".join(info["block_names"]))
        env.close()


if __name__ == "__main__":
    main(*sys.argv[1:])
