"""Per-task base diffusion policies (Chi et al.), the planners' proposal distribution.

    from swmctl.policies import DiffusionPolicy, ClosedLoopPolicy, train_policy
    train_policy(["data/lt_expert"], "push_red_moon_to_blue_cube", "runs/lt_policy", max_minutes=15)
    policy = DiffusionPolicy.load("runs/lt_policy/best")
    chunks = policy.sample(last_two_frames, last_two_states, n=16, generator=torch.Generator().manual_seed(0))

Heavy imports (torch, diffusers) happen on first use of a name.
"""

from __future__ import annotations

from typing import Any

_EXPORTS = {
    "DiffusionPolicy": "swmctl.policies.diffusion",
    "ClosedLoopPolicy": "swmctl.policies.diffusion",
    "PolicyConfig": "swmctl.policies.config",
    "PolicyTrainConfig": "swmctl.policies.config",
    "train_policy": "swmctl.policies.train",
    "run_train_policy": "swmctl.policies.commands",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str) -> Any:
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module 'swmctl.policies' has no attribute {name!r}")
    import importlib

    return getattr(importlib.import_module(module), name)
