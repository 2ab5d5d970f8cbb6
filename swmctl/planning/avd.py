"""The AVD baseline planner: MPPI whose value of a chunk is the world model's zero-horizon answers
on the frame an action-conditioned video diffusion model predicts after the chunk.

V(a) = sum_q W_q * p(A*_q | predicted frame(S, a), no actions, Q_q), the predicted frame upsampled
to the camera's size so the SWM reads it as it reads a real frame. Every MPPI iteration predicts
all candidates in one batched DDIM pass; the noise of candidate i is the same in every iteration
of one plan (common random numbers), so candidates are compared on their actions, not their
noise. Defaults: 10 iterations x 16 samples, the paper's AVD setting; pass the base policy's
samples as proposals (``swmctl eval --proposals 16``).
"""

from __future__ import annotations

import hashlib
from pathlib import Path
from typing import Any

import numpy as np
import torch

from swmctl.errors import SwmctlError
from swmctl.planning.base import PlanResult, register
from swmctl.planning.mppi import MPPIPlanner
from swmctl.planning.spec import Subgoal
from swmctl.planning.value import Scorer, SubgoalValue, ValueFunction, desired_terms, terms_from_logodds


class AVDValue(SubgoalValue):
    """The value MPPI calls: (N, T, A) raw chunks -> (N,)."""

    def __init__(self, avd: Any, model: Scorer, image: np.ndarray, subgoal: Subgoal, horizon: int, seed: int,
                 objective: str | None = None) -> None:
        if image is None:
            raise SwmctlError("the avd planner needs the current frame (a ValueFunction built with an image)")
        if horizon != avd.config.chunk:
            raise SwmctlError(f"the AVD model predicts after {avd.config.chunk} actions, the planner plans {horizon}")
        super().__init__(model, subgoal, horizon, objective)
        self.avd, self.image, self.seed = avd, image, int(seed)
        self.last_frames: np.ndarray | None = None  # camera-size predictions of the last call

    def predict(self, actions: torch.Tensor) -> np.ndarray:
        """Camera-size uint8 frames predicted after each chunk (the same noise per index every call)."""
        return self.avd.predict(self.image, actions.detach(), torch.Generator().manual_seed(self.seed), camera_size=True)

    def frame_value(self, frame: np.ndarray) -> float:
        """sum_q W_q p(desired_q) (or W_q log p, the log objective) of the SWM's zero-horizon answers
        about ``frame``."""
        no_actions = torch.zeros(1, 0, self.action_dim)
        terms = desired_terms(self.model, frame, no_actions, self.subgoal.questions, [0], self._desired,
                              self.objective)[0, 0]
        return float((terms.cpu() * self._weights).sum())

    def frame_values(self, frames: np.ndarray) -> torch.Tensor:
        """:meth:`frame_value` of each of (N, H, W, 3) frames: (N,). One batched model call where
        the world model has ``frames_logodds`` (SemanticWorldModel does), else one call per frame."""
        batched = getattr(self.model, "frames_logodds", None)
        if batched is None:
            return torch.tensor([self.frame_value(f) for f in frames])
        terms = terms_from_logodds(batched(frames, self.subgoal.questions).cpu(), self._desired, self.objective)
        return (terms * self._weights.cpu()).sum(1)

    def __call__(self, actions: torch.Tensor) -> torch.Tensor:
        self.check_candidates(actions)
        self.calls += 1
        self.last_frames = self.predict(actions)
        with torch.no_grad():
            return self.frame_values(self.last_frames)


@register("avd")
class AVDPlanner(MPPIPlanner):
    """MPPI on AVD-predicted frames; ``avd`` is a checkpoint folder (or a loaded AVDModel)."""

    def __init__(self, avd: Any = None, iterations: int = 10, samples: int = 16, elites: int = 4,
                 temperature: float = 0.1, init_std: float = 1.0, std_min: float = 0.05, std_max: float = 1.0,
                 strips_dir: str | None = None, strips: int = 8) -> None:
        super().__init__(iterations, samples, elites, temperature, init_std, std_min, std_max)
        from swmctl.avd.model import AVDModel, resolve_avd_checkpoint

        if avd is None:
            raise SwmctlError("the avd planner needs an AVD model: --avd AVD_RUN ('swmctl train --kind avd')")
        self.avd = avd if isinstance(avd, AVDModel) else AVDModel.load(resolve_avd_checkpoint(avd))
        self.strips_dir = Path(strips_dir) if strips_dir else None
        self.strips, self.saved_strips = int(strips), 0

    def plan(self, value: ValueFunction, proposals: np.ndarray | None = None,
             generator: torch.Generator | None = None) -> PlanResult:
        gen = generator if generator is not None else torch.Generator().manual_seed(0)
        seed = int(torch.randint(0, 2 ** 31 - 1, (1,), generator=gen))
        av = AVDValue(self.avd, value.model, value.image, value.subgoal, value.horizon, seed,
                      objective=getattr(value, "objective", None))
        result = super().plan(av, proposals, gen)  # type: ignore[arg-type]
        if self.strips_dir is not None and self.saved_strips < self.strips:
            self.save_strip(av, torch.from_numpy(result.actions)[None])
        return result

    def save_strip(self, value: AVDValue, actions: torch.Tensor) -> Path:
        """A PNG of the current frame next to the frame predicted after the planned chunk, named by
        a hash of the current frame (the same in every worker and on every resume)."""
        import imageio.v2 as imageio

        from swmctl.utils.io import atomic_path

        assert self.strips_dir is not None
        pred = value.predict(actions)[0]
        strip = np.concatenate([value.image, np.full((value.image.shape[0], 4, 3), 255, np.uint8), pred], 1)
        name = hashlib.sha1(np.ascontiguousarray(value.image).tobytes()).hexdigest()[:12]
        path = self.strips_dir / f"strip_{name}.png"
        self.strips_dir.mkdir(parents=True, exist_ok=True)
        with atomic_path(path, suffix=".partial.png") as tmp:
            imageio.imwrite(tmp, strip)
        self.saved_strips += 1
        return path


def eval_settings(avd: Path | None, settings: dict[str, Any], out: Path, world: str | None = None) -> dict[str, Any]:
    """``swmctl eval --planner avd`` settings: the resolved AVD checkpoint (``--avd``, else the
    setting, else the one shipped for ``world``) and the strips folder."""
    from swmctl.avd.model import resolve_avd_checkpoint
    from swmctl.pretrained import avd_path

    path = avd if avd is not None else settings.get("avd")
    if path is None and world is not None:
        path = avd_path(world)
    if path is None:
        raise SwmctlError(f"--planner avd needs --avd AVD_RUN ('swmctl train --kind avd'): "
                          f"no AVD baseline is shipped for {world or 'this world'}")
    return {**settings, "avd": str(resolve_avd_checkpoint(path)),
            "strips_dir": str(settings.get("strips_dir", Path(out) / "avd_strips"))}
