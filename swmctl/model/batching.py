"""Training batches for the world model: a few start frames, many questions about each.

The image encoder does not depend on the question, so a batch holds ``images`` start frames and
``questions_per_image`` SAQA rows about each: the frame is encoded once for all of them. Rows are
drawn with the dataset's balancing weights (every family x answer cell equally likely).
"""

from __future__ import annotations

from collections import OrderedDict
from dataclasses import dataclass, fields, replace

import numpy as np
import torch
import torch.nn.functional as F

from swmctl.data.saqa import SaqaDataset
from swmctl.envs import get_world
from swmctl.utils.images import downsample
from swmctl.model.actions import ActionStats
from swmctl.model.mentions import ROBOT, object_mentions
from swmctl.errors import SwmctlError
from swmctl.utils.memory import fix_mmap_threshold


def resize_frames(frames: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    """uint8 frames (..., H, W, 3) -> (..., h, w, 3) at the model's input ``size``.

    Integer factors (the embedded model's sizes) use the exact area average of :func:`downsample`;
    any other size (e.g. 180x320 LangTable frames into PaliGemma's square 224x224, which its own
    processor also reaches by resizing without keeping the aspect ratio) is an antialiased
    bilinear resize.
    """
    h, w = frames.shape[-3:-1]
    size = (int(size[0]), int(size[1]))
    if h % size[0] == 0 and w % size[1] == 0:
        return downsample(frames, size)
    x = torch.tensor(frames).reshape(-1, h, w, 3).permute(0, 3, 1, 2).float()  # a copy: frames may be read-only
    y = F.interpolate(x, size=size, mode="bilinear", antialias=True, align_corners=False)
    y = y.round().clamp(0, 255).to(torch.uint8).permute(0, 2, 3, 1)
    return y.reshape(*frames.shape[:-3], *size, 3).numpy()


@dataclass
class Batch:
    pixel_values: torch.Tensor  # (B, 3, h, w) float in [0, 1]
    image_index: torch.Tensor  # (Q,) which image each question is about
    input_ids: torch.Tensor  # (Q, L)
    attention_mask: torch.Tensor  # (Q, L) bool
    actions: torch.Tensor  # (Q, T, A) normalised, zero-padded
    action_mask: torch.Tensor  # (Q, T) bool
    labels: torch.Tensor  # (Q,) 1 = yes
    families: list[str]
    questions: list[str]  # the question text of each row
    horizons: torch.Tensor  # (Q,)
    # Training-time targets: image positions of the objects each question names (role order),
    # then of the robot, before and after the actions; ``target_mask`` marks the known ones.
    target_now: torch.Tensor  # (Q, R + 1, 2)
    target_future: torch.Tensor  # (Q, R + 1, 2)
    target_mask: torch.Tensor  # (Q, R + 1) bool
    # The same objects' positions after each action (Q, T, R + 1, 2), T the batch's action length:
    # the per-step supervision of the dynamics (valid where action_mask and target_mask are).
    target_path: torch.Tensor | None = None
    # Rows with the same non-negative id ask one question about one start frame after different
    # counterfactual branches (the pairs of the ranking loss and metrics); -1 elsewhere.
    pair_group: torch.Tensor | None = None  # (Q,)
    # How far towards "yes" each branch row's true outcome lies, for the graded ranking loss
    # (``graded_outcome``): comparable within one pair group; NaN where the family has none.
    graded: torch.Tensor | None = None  # (Q,)

    def to(self, device: torch.device | str) -> "Batch":
        """The batch with its tensors on ``device`` (the network's, e.g. a GPU under accelerate)."""
        moved = {f.name: getattr(self, f.name).to(device) for f in fields(self)
                 if isinstance(getattr(self, f.name), torch.Tensor)}
        return replace(self, **moved)


def start_frame_keys(ds: SaqaDataset) -> np.ndarray:
    """One int64 per row naming its start frame (collection, seed, start): rows with equal keys
    ask about the same image."""
    return (ds.collections.astype(np.int64) << 40) | (ds.seeds.astype(np.int64) << 16) | ds.starts.astype(np.int64)


# The continuous quantity behind a thresholded family's answer (higher = further towards "yes"),
# measured between the world's graded points (``World.graded_points``: LangTable's image plane,
# OGBench's metres): "closer" = the pair's distance shrank by this much, "near" = minus the pair's
# distance after the actions, "moved" = the first object's displacement, "on_top" = minus how far
# the first cube is from resting on the second (horizontal offset + error of the height step).
# Not "cube_grasped": ordering its "no" branches by the pinch site's distance to the cube taught
# the model that a near miss is nearly a grasp (p(grasped) of not-grasped candidates doubled and
# the stacking rows lost 11 points, docs/world-model.md); a grasp is not a matter of distance.
GRADED_FAMILIES = {"blocks_closer": "closer", "peg_closer_to_block": "closer", "block_touching_block": "near",
                   "peg_touching_block": "near", "block_moved": "moved",
                   "cube_closer_to_cube": "closer", "gripper_closer_to_cube": "closer", "cube_touching_cube": "near",
                   "gripper_touching_cube": "near", "cube_on_cube": "on_top"}
# Families about the robot and one object: their pair is (that object, the robot) whether or not,
# and in whichever order, the question names the robot ("Is the gripper touching the blue cube?").
ROBOT_PAIR_FAMILIES = frozenset({"peg_closer_to_block", "peg_touching_block", "gripper_closer_to_cube",
                                 "gripper_touching_cube"})
OGBENCH_STACK_STEP = 0.04  # m: centre height of a cube resting on another (two 0.02 m half-sizes)


def graded_outcome(kind: str, now: np.ndarray, future: np.ndarray) -> float:
    """The graded quantity of ``kind`` for a pair's graded points (rows of ``now`` / ``future``,
    the pair's first object first), distances in the points' own unit."""

    def d(a: np.ndarray, b: np.ndarray) -> float:
        return float(np.linalg.norm(a - b))

    if kind == "closer":
        return d(now[0], now[1]) - d(future[0], future[1])
    if kind == "near":
        return -d(future[0], future[1])
    if kind == "moved":
        return d(future[0], now[0])
    if kind == "on_top":
        top, bottom = future[0], future[1]
        return -(d(top[:2], bottom[:2]) + abs(float(top[2] - bottom[2]) - OGBENCH_STACK_STEP))
    raise ValueError(f"unknown graded kind {kind!r}")


class EpisodeCache:
    """Downsampled frames, actions and object image positions of recently used episodes."""

    def __init__(self, ds: SaqaDataset, image_size: tuple[int, int], capacity: int = 4096):
        self.ds, self.image_size, self.capacity = ds, tuple(image_size), capacity
        fix_mmap_threshold()  # each episode's full-size frames are freed after downsampling: keep them off the heap
        self._cache: OrderedDict[tuple[int, int], dict] = OrderedDict()

    def get(self, collection: int, seed: int) -> dict:
        key = (collection, seed)
        ep = self._cache.get(key)
        if ep is not None:
            self._cache.move_to_end(key)
            return ep
        store = self.ds.store(collection)
        episode = store.load(seed)
        world = get_world(episode.attrs["env"])
        ep = {"rgb": resize_frames(episode.rgb, self.image_size), "actions": episode.actions,
              "positions": world.image_positions(episode.states, episode.attrs),
              "graded_points": world.graded_points(episode.states, episode.attrs),
              "names": world.object_names(episode.attrs)}
        br = episode.branches
        if br is not None and len(br):
            # every branch's object positions, from its states laid end to end on one time axis
            b, h1 = len(br), br.horizon + 1
            flat = {k: v.reshape(b * h1, *v.shape[2:]) for k, v in br.states.items()}
            pos = world.image_positions(flat, episode.attrs)
            points = world.graded_points(flat, episode.attrs)
            ep["branch_actions"] = br.actions
            ep["branch_positions"] = pos.reshape(b, h1, *pos.shape[1:])
            ep["branch_graded_points"] = points.reshape(b, h1, *points.shape[1:])
        self._cache[key] = ep
        if len(self._cache) > self.capacity:
            self._cache.popitem(last=False)
        return ep


class GroupedBatcher:
    """Draws :class:`Batch` es of ``images`` start frames x ``questions_per_image`` rows."""

    def __init__(self, ds: SaqaDataset, tokenizer, action_stats: ActionStats, image_size: tuple[int, int],
                 max_actions: int, n_roles: int = 2, images: int = 16, questions_per_image: int = 16,
                 balance: bool = True, seed: int = 0, max_question_len: int = 32, branch_group_prob: float = 0.0):
        if len(ds) == 0:
            raise SwmctlError(f"the {ds.split} split of {ds.root} has no rows")
        self.ds, self.tok, self.stats = ds, tokenizer, action_stats
        self.max_actions, self.n_roles = max_actions, n_roles
        self.images, self.k, self.max_len = images, questions_per_image, max_question_len
        self.rng = np.random.default_rng(seed)
        self.cache = EpisodeCache(ds, image_size)
        key = start_frame_keys(ds)
        self.key = key  # one value per start frame (collection, seed, start)
        order = np.argsort(key, kind="stable")
        _, starts = np.unique(key[order], return_index=True)
        self.order, self.group_start = order, starts
        self.group_end = np.append(starts[1:], len(order))
        w = ds.sampling_weights() if balance else np.ones(len(ds))
        self.row_weight = w[order]
        gw = np.add.reduceat(self.row_weight, starts)
        self.group_p = gw / gw.sum()
        self._mentions: dict[tuple[str, tuple[str, ...]], list[int]] = {}
        self._questions = ds.table["question"]
        self._negated = ds.negated
        self.branch_group_prob = float(branch_group_prob)
        self._index_question_groups(key, w)

    def _index_question_groups(self, key: np.ndarray, w: np.ndarray) -> None:
        """Question groups of branch rows (one start, horizon and question; several branches),
        sorted by start frame so that each frame's groups are a contiguous range."""
        rows = np.flatnonzero(self.ds.groups >= 0)
        qkey = key[rows]
        order = np.lexsort((self.ds.groups[rows], qkey))
        rows, qkey = rows[order], qkey[order]
        grp = self.ds.groups[rows]
        cut = np.flatnonzero((np.diff(qkey) != 0) | (np.diff(grp) != 0)) + 1 if len(rows) else np.zeros(0, int)
        starts = np.concatenate([[0], cut]).astype(np.int64) if len(rows) else np.zeros(0, np.int64)
        self.qg_rows, self.qg_start = rows, starts
        self.qg_end = np.append(starts[1:], len(rows)).astype(np.int64)
        self.qg_key = qkey[starts] if len(rows) else np.zeros(0, np.int64)
        self.qg_weight = np.add.reduceat(w[rows], starts) if len(rows) else np.zeros(0)
        image_keys = key[self.order[self.group_start]]
        self.group_qg = np.stack([np.searchsorted(self.qg_key, image_keys, "left"),
                                  np.searchsorted(self.qg_key, image_keys, "right")], 1)

    def _question_group_rows(self, g: int) -> np.ndarray | None:
        """``k`` rows made of whole question groups of image group ``g`` (None if it has none)."""
        lo, hi = self.group_qg[g]
        if hi <= lo:
            return None
        w = self.qg_weight[lo:hi]
        picks = self.rng.choice(hi - lo, size=hi - lo, replace=False, p=w / w.sum())
        out: list[np.ndarray] = []
        n = 0
        for q in picks:
            a, b = self.qg_start[lo + q], self.qg_end[lo + q]
            out.append(self.qg_rows[a:b])
            n += b - a
            if n >= self.k:
                break
        return np.concatenate(out)[: self.k]

    def _rows(self) -> list[np.ndarray]:
        groups = self.rng.choice(len(self.group_start), size=self.images, p=self.group_p)
        out = []
        for g in groups:
            if self.branch_group_prob and self.rng.random() < self.branch_group_prob:
                rows = self._question_group_rows(int(g))
                if rows is not None:
                    out.append(rows)
                    continue
            a, b = self.group_start[g], self.group_end[g]
            w = self.row_weight[a:b]
            out.append(self.order[a + self.rng.choice(b - a, size=self.k, p=w / w.sum())])
        return out

    def _mention(self, question: str, names: list[str]) -> list[int]:
        key = (question, tuple(names))
        m = self._mentions.get(key)
        if m is None:
            m = self._mentions[key] = object_mentions(question, names)[: self.n_roles]
        return m

    def next(self) -> Batch:
        """A batch drawn with the balancing weights."""
        return self.make_batch(self._rows())

    def make_batch(self, groups: list[np.ndarray]) -> Batch:
        """The batch of the given row indices, one array per start frame (all rows of an array
        must share their collection, seed and start)."""
        ds = self.ds
        imgs, idx, questions, acts, labels, fams, hs, tn, tf, tm, pg = [], [], [], [], [], [], [], [], [], [], []
        graded: list[float] = []
        paths: list[np.ndarray] = []  # (h, R + 1, 2) per row
        for b, rows in enumerate(groups):
            r0 = rows[0]
            ep = self.cache.get(int(ds.collections[r0]), int(ds.seeds[r0]))
            start = int(ds.starts[r0])
            imgs.append(ep["rgb"][start])
            pos = ep["positions"]
            for r in rows:
                h = int(ds.horizons[r])
                q = str(self._questions[int(r)].as_py())
                br = int(ds.branch_ids[r])
                idx.append(b)
                questions.append(q)
                grp = int(ds.groups[r])
                pg.append(b * (1 << 24) + grp if grp >= 0 else -1)
                if br >= 0:  # a counterfactual branch of this start frame
                    if "branch_actions" not in ep:
                        raise SwmctlError(f"row {int(r)} refers to branch {br} of seed {int(ds.seeds[r])}, "
                                          "whose episode has no branches")
                    acts.append(ep["branch_actions"][br, :h])
                    steps = ep["branch_positions"][br, 1:h + 1]
                    points_after = ep["branch_graded_points"][br, h]
                else:
                    acts.append(ep["actions"][start:start + h])
                    steps = pos[start + 1:start + h + 1]
                    points_after = ep["graded_points"][start + h]
                fpos = steps[-1] if h else pos[start]
                labels.append(bool(ds.answers[r]))
                fams.append(ds.family_names[ds.family_codes[r]])
                hs.append(h)
                objs = self._mention(q, ep["names"])
                now = np.zeros((self.n_roles + 1, 2), np.float32)
                fut = np.zeros_like(now)
                mask = np.zeros(self.n_roles + 1, bool)
                cols = np.full(self.n_roles + 1, pos.shape[1] - 1)  # unnamed roles: the robot, masked
                for k, o in enumerate(objs):
                    j = pos.shape[1] - 1 if o == ROBOT else o
                    now[k], fut[k], mask[k] = pos[start, j], fpos[j], True
                    cols[k] = j
                now[-1], fut[-1], mask[-1] = pos[start, -1], fpos[-1], True
                graded.append(self._graded(fams[-1], grp, objs, ep["graded_points"][start], points_after, int(r)))
                paths.append(steps[:, cols])
                tn.append(now)
                tf.append(fut)
                tm.append(mask)
        enc = self.tok(questions, padding=True, truncation=True, max_length=self.max_len, return_tensors="pt")
        t = min(max(len(a) for a in acts), self.max_actions)
        adim = self.stats.dim
        act = np.zeros((len(acts), t, adim), np.float32)
        amask = np.zeros((len(acts), t), bool)
        path = np.zeros((len(acts), t, self.n_roles + 1, 2), np.float32)
        for i, a in enumerate(acts):
            n = min(len(a), t)
            act[i, :n], amask[i, :n] = a[:n], True
            path[i, :n] = paths[i][:n]
        actions = self.stats.normalize(torch.from_numpy(act)) * torch.from_numpy(amask)[..., None]
        return Batch(
            pixel_values=torch.from_numpy(np.stack(imgs)).permute(0, 3, 1, 2).float() / 255.0,
            image_index=torch.tensor(idx), input_ids=enc["input_ids"], attention_mask=enc["attention_mask"].bool(),
            actions=actions, action_mask=torch.from_numpy(amask), labels=torch.tensor(labels, dtype=torch.long),
            families=fams, questions=questions, horizons=torch.tensor(hs), target_now=torch.from_numpy(np.stack(tn)),
            target_future=torch.from_numpy(np.stack(tf)), target_mask=torch.from_numpy(np.stack(tm)),
            pair_group=torch.tensor(pg, dtype=torch.long), target_path=torch.from_numpy(path),
            graded=torch.tensor(graded, dtype=torch.float32))

    def _graded(self, family: str, group: int, objs: list[int], now: np.ndarray, after: np.ndarray,
                row: int) -> float:
        """``graded_outcome`` of a branch row (its sign flipped for a negated question) from every
        object's graded points before (``now``) and after (``after``) its actions; NaN for trunk
        rows and families without one. The robot is the points' last row (:data:`ROBOT` = -1)."""
        kind = GRADED_FAMILIES.get(family)
        if kind is None or group < 0:
            return float("nan")
        if family in ROBOT_PAIR_FAMILIES:
            thing = next((o for o in objs if o != ROBOT), None)
            if thing is None:
                return float("nan")
            pair = [thing, ROBOT]
        else:
            pair = objs[:1] if kind == "moved" else objs[:2]
            if len(pair) < (1 if kind == "moved" else 2):
                return float("nan")
        value = graded_outcome(kind, now[pair], after[pair])
        return -value if self._negated[row] else value
