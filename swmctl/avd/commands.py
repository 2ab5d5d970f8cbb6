"""Body of ``swmctl train --kind avd``: validation, the training run, a one-line summary."""

from __future__ import annotations

import os
from typing import Any, Sequence

from rich.console import Console


def run_train_avd(data: Sequence[str | os.PathLike] | None, out: str | os.PathLike | None,
                  config: str | os.PathLike | None = None, max_minutes: float | None = None,
                  max_steps: int | None = None, seed: int | None = None, progress: bool = True) -> dict[str, Any]:
    """Train (or resume) the AVD baseline on every (frame, chunk, frame after) of ``data``; one summary line."""
    from swmctl.avd.config import AVDTrainConfig
    from swmctl.avd.train import train_avd
    from swmctl.policies.commands import locked_train_run

    with locked_train_run("avd", "AVD run", AVDTrainConfig, data, None, out, config, max_minutes, max_steps, seed,
                          needs_task=False) as (dirs, cfg):
        s = train_avd(dirs, out, cfg, progress=progress)
    r = s["last_record"]
    state = "stopped (resume by re-running)" if s["interrupted"] else "trained"
    Console().print(f"{state} AVD to step {s['step']} in {s['elapsed_s']:.0f} s on {s['pairs']} pairs; held-out loss "
                    f"{r.get('val_loss', float('nan')):.4f}, PSNR {r.get('val_psnr', float('nan')):.2f} dB (repeating "
                    f"the current frame: {r.get('val_psnr_copy', float('nan')):.2f} dB); model in {s['last']}",
                    highlight=False)
    return s
