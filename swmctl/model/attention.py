"""Attention maps of the embedded world model: where each object the questions name (and the
robot) is looked for in the image now, and where the model puts it after the actions.

"Now" is the model's own attention: the softmax weights of each role query and of the robot
query over the feature map (``EmbeddedSWM.forward(..., return_attention=True)``), whose
expectation is the object's position ``object_now``. "After" cannot be another attention map of
the model: the dynamics transformer never looks at the image again, it moves each object's pooled
token and predicts the new position ``object_future = object_now + delta``. The after map is
therefore the now map translated by that predicted displacement, which keeps the model's own
belief and nothing more: its expectation is ``object_future`` (up to the mass pushed off the
frame), while its shape (the spread of the now map) is an assumption, so the figure also marks
both positions.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np
import torch
import torch.nn.functional as F

from swmctl.errors import SwmctlError
from swmctl.model.mentions import ROBOT, object_mentions
from swmctl.model.swm import SemanticWorldModel


@dataclass
class ObjectAttention:
    """One object's maps over the (h, w) feature map and its positions, normalised (row, col) in [-1, 1]."""

    name: str
    now: np.ndarray  # (h, w), sums to 1
    after: np.ndarray  # (h, w), ``now`` moved by the predicted displacement, renormalised
    pos_now: np.ndarray  # (2,)
    pos_after: np.ndarray  # (2,)


@dataclass
class AttentionMaps:
    objects: list[ObjectAttention]
    horizon: int  # actions the "after" maps are for
    questions: list[str]


def world_object_names(world: str) -> list[str]:
    """Every object name a question of ``world`` can use ("red moon", "blue cube")."""
    if world == "langtable":
        from swmctl.envs.langtable.blocks import ALL_BLOCKS, display_name

        return [display_name(b) for b in ALL_BLOCKS]
    if world == "ogbench":
        from swmctl.envs.ogbench_cube.tasks import CUBE_NAMES

        return [f"{c} cube" for c in CUBE_NAMES]
    raise SwmctlError(f"unknown world {world!r}")


def translate(weights: torch.Tensor, delta: torch.Tensor) -> torch.Tensor:
    """Maps (N, h, w) moved by ``delta`` (N, 2) normalised (row, col); what leaves the frame is lost."""
    n, h, w = weights.shape
    ys = torch.linspace(-1, 1, h, dtype=weights.dtype).view(h, 1).expand(h, w)
    xs = torch.linspace(-1, 1, w, dtype=weights.dtype).view(1, w).expand(h, w)
    # grid_sample reads the input at (x, y): the map at p is the old map at p - delta
    grid = torch.stack([xs[None] - delta[:, 1, None, None], ys[None] - delta[:, 0, None, None]], -1)
    return F.grid_sample(weights[:, None], grid, mode="bilinear", padding_mode="zeros", align_corners=True)[:, 0]


@torch.no_grad()
def attention_maps(model: SemanticWorldModel, image: np.ndarray, actions: np.ndarray | None,
                   questions: Sequence[str]) -> AttentionMaps:
    """The maps of every object the ``questions`` name (first mention first, each once) and of the
    robot, for ``image`` and the state after ``actions`` (T, A)."""
    if model.backbone != "embedded":
        raise SwmctlError("attention maps are only available for the embedded model")
    a = np.zeros((0, model.action_stats.dim), np.float32) if actions is None else np.asarray(actions, np.float32)
    if a.ndim != 2:
        raise SwmctlError(f"actions must have shape (T, {model.action_stats.dim}), got {a.shape}")
    acts = torch.from_numpy(a)[None]
    model.check_actions(acts)
    model.network.eval()
    feats = model.encode_image(image)
    ids, am = model.tokenize(questions)
    nq, t = len(questions), a.shape[0]
    dev = model.device
    norm = model.action_stats.normalize(acts.to(dev)).expand(nq, t, a.shape[1])
    out = model.network(feats, torch.zeros(nq, dtype=torch.long, device=dev), ids.to(dev), am.to(dev), norm,
                        torch.ones(nq, t, dtype=torch.bool, device=dev), return_attention=True)
    att = out["attention"].float().cpu()  # (Q, n_roles + 1, h, w)
    now, future = out["object_now"].float().cpu(), out["object_future"].float().cpu()
    n_roles = att.shape[1] - 1
    names = world_object_names(model.world)
    picks: list[tuple[str, int, int]] = []  # (name, question, role)
    for qi, q in enumerate(questions):
        for role, obj in enumerate(object_mentions(q, names)[:n_roles]):
            name = "robot (as named)" if obj == ROBOT else names[obj]
            if name not in {p[0] for p in picks}:
                picks.append((name, qi, role))
    picks.append(("robot", 0, n_roles))  # the robot query does not depend on the question
    qi, ri = torch.tensor([p[1] for p in picks]), torch.tensor([p[2] for p in picks])
    maps, p_now, p_after = att[qi, ri], now[qi, ri], future[qi, ri]
    moved = translate(maps, p_after - p_now)
    moved = moved / moved.sum((1, 2), keepdim=True).clamp(min=1e-12)
    objects = [ObjectAttention(name, maps[k].numpy(), moved[k].numpy(), p_now[k].numpy(), p_after[k].numpy())
               for k, (name, _, _) in enumerate(picks)]
    return AttentionMaps(objects, t, list(questions))
