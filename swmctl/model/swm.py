"""``SemanticWorldModel``: image + actions + question -> p(answer), with everything it needs.

One object bundles the network, its tokenizer and the action statistics, and offers what the
trainer and the planners call: the training loss, p(yes) for a few questions, batched scoring of
many action sequences against one image (the image is encoded once), and gradients w.r.t. the
actions. p(yes) is the softmax over the answer vocabulary {no, yes} (the classifier's two
classes), i.e. normalised over the two answers.

Two backbones share this interface (``network.encode_image`` once per image, then
``network(features, image_index, ids, attention_mask, actions, action_mask)["logits"]``): the
embedded model (``swmctl.model.embedded``, trained from scratch) and a local PaliGemma checkpoint
(``swmctl.model.paligemma``, full fine-tuning or LoRA); ``swm.json`` records which.
"""

from __future__ import annotations

import json
import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F

from transformers.utils import logging as hf_logging

from swmctl.errors import SwmctlError
from swmctl.model.actions import ActionStats
from swmctl.model.batching import Batch, resize_frames
from swmctl.model.embedded import EmbeddedSWM, EmbeddedSWMConfig
from swmctl.model.paligemma import PaliGemmaSWM, from_base, load_network
from swmctl.model.checkpoint import check_checkpoint
from swmctl.model.colour_prior import BINS
from swmctl.model.tokenizer import build_tokenizer, hue_token_ids, load_tokenizer
from swmctl.utils.io import atomic_dir

hf_logging.disable_progress_bar()  # no "Loading weights" bars in CLI output

CARD = "README.md"
META = "swm.json"


def pairwise_rank_loss(logits: torch.Tensor, labels: torch.Tensor, pair_group: torch.Tensor | None) -> torch.Tensor:
    """Logistic ranking loss over (yes, no) pairs of rows that ask one question about one start
    frame after different action chunks: softplus(-(z_yes - z_no)), z = logit(yes) - logit(no).

    Cross-entropy alone lets a model answer from the image where the data allows it; this term
    is only low when the chunks are told apart, which is what a planner needs (cf. the Bradley-
    Terry verifiers of RoboMonkey and Implicit BC's counter-examples at one observation).
    """
    if pair_group is None:
        return logits.new_zeros(())
    y = labels.to(logits.device).bool()
    return _logistic_pair_loss(logits, _same_group(pair_group, logits.device) & y[:, None] & ~y[None, :])


def _same_group(pair_group: torch.Tensor, device: torch.device) -> torch.Tensor:
    """(Q, Q) mask of the row pairs that belong to one branch question group (ids >= 0)."""
    g = pair_group.to(device)
    return (g[:, None] == g[None, :]) & (g[:, None] >= 0)


def _logistic_pair_loss(logits: torch.Tensor, pairs: torch.Tensor) -> torch.Tensor:
    """mean softplus(-(z_i - z_j)) over the (i, j) pairs where row i should rank above row j, with
    z = logit(yes) - logit(no); 0 when there is no pair."""
    if not bool(pairs.any()):
        return logits.new_zeros(())
    z = logits[:, 1] - logits[:, 0]
    return F.softplus(-(z[:, None] - z[None, :]))[pairs].mean()


def graded_rank_loss(logits: torch.Tensor, labels: torch.Tensor, pair_group: torch.Tensor | None,
                     graded: torch.Tensor | None, margin: float) -> torch.Tensor:
    """Logistic ranking loss over pairs of branch rows of one group with the SAME answer whose
    graded outcomes differ by more than ``margin`` (``batching.graded_outcome``): the branch
    further towards "yes" should get the higher logit, softplus(-(z_far - z_near)).

    Why: a planner's candidates usually all answer "no" (no sampled chunk brings the blocks 4 cm
    closer), and then V orders them by the model's answers below the threshold, an order that
    cross-entropy and the (yes, no) pair loss never train (docs/world-model.md). Pairs of
    different answers are the other loss's."""
    if pair_group is None or graded is None:
        return logits.new_zeros(())
    s = graded.to(logits.device)
    y = labels.to(logits.device)
    ok = torch.isfinite(s)
    diff = torch.nan_to_num(s[:, None] - s[None, :], nan=0.0)
    pairs = _same_group(pair_group, logits.device) & ok[:, None] & ok[None, :] & (y[:, None] == y[None, :])
    return _logistic_pair_loss(logits, pairs & (diff > margin))


class SemanticWorldModel:
    def __init__(self, network: EmbeddedSWM | PaliGemmaSWM, tokenizer: Any, action_stats: ActionStats, world: str,
                 source_image_size: tuple[int, int], base_model: str | None = None):
        if network.config.action_dim != action_stats.dim:
            raise SwmctlError(f"action statistics have {action_stats.dim} dims, the model {network.config.action_dim}")
        self.network, self.tokenizer, self.action_stats = network, tokenizer, action_stats
        self.world = world
        self.source_image_size = tuple(source_image_size)  # the camera image the model expects
        self.base_model = base_model  # the PaliGemma folder it was fine-tuned from (provenance only)

    @property
    def backbone(self) -> str:
        return "paligemma" if isinstance(self.network, PaliGemmaSWM) else "embedded"

    # -- construction and persistence ---------------------------------------------------------
    @classmethod
    def build(cls, questions: Sequence[str], action_stats: ActionStats, world: str,
              source_image_size: tuple[int, int], base_model: str | os.PathLike | None = None,
              lora: bool = False, **config: Any) -> "SemanticWorldModel":
        """A new model: the embedded network (``config``: EmbeddedSWMConfig overrides, tokenizer
        built from ``questions``), or with ``base_model`` a local PaliGemma checkpoint with its own
        tokenizer and image size (``config``: ``swmctl.model.paligemma.OPTIONS``), LoRA if ``lora``."""
        if base_model is not None:
            network, ptok = from_base(base_model, action_stats.dim, lora=lora, **config)
            return cls(network, ptok, action_stats, world, source_image_size, base_model=str(base_model))
        if lora:
            raise SwmctlError("LoRA needs a PaliGemma base model (--base-model PATH)")
        colour_bins = int(config.get("colour_bins", BINS)) if config.get("colour_prior") else 0
        tok = build_tokenizer(questions, colour_bins=colour_bins)
        if colour_bins:
            config = {**config, "hue_token_ids": hue_token_ids(tok, colour_bins)}
        cfg = EmbeddedSWMConfig(vocab_size=len(tok), action_dim=action_stats.dim, pad_token_id=tok.pad_token_id,
                                **config)
        return cls(EmbeddedSWM(cfg), tok, action_stats, world, source_image_size)

    def save(self, path: str | os.PathLike, card: dict[str, Any] | None = None) -> None:
        """Write config.json, model.safetensors, the tokenizer, action_stats.json and a model card,
        atomically (a temp folder renamed into place)."""
        with atomic_dir(path) as tmp:
            self.network.save_pretrained(tmp, safe_serialization=True)
            self.tokenizer.save_pretrained(tmp)
            self.action_stats.save(tmp)
            meta = {"world": self.world, "source_image_size": list(self.source_image_size),
                    "backbone": self.backbone}
            if self.backbone == "paligemma":
                meta.update(base_model=self.base_model, lora=self.network.lora)
            (tmp / META).write_text(json.dumps(meta, indent=2) + "\n")
            (tmp / CARD).write_text(model_card(self, card or {}))

    @classmethod
    def load(cls, path: str | os.PathLike) -> "SemanticWorldModel":
        """Load a checkpoint folder written by :meth:`save` (weights from safetensors only)."""
        path = Path(path)
        meta = check_checkpoint(path)  # structure and types of every file, one line per fault
        backbone = meta.get("backbone", "embedded")  # checkpoints from before the PaliGemma backbone
        try:
            if backbone == "paligemma":
                network, tok = load_network(path)
            else:
                network = EmbeddedSWM.from_pretrained(str(path), local_files_only=True, use_safetensors=True)
                tok = load_tokenizer(path)
        except SwmctlError:
            raise
        except Exception as e:  # noqa: BLE001 - a checkpoint that passed the checks but still fails to load
            msg = (str(e).strip().splitlines() or [""])[0][:200]
            raise SwmctlError(f"cannot load the checkpoint {path}: {type(e).__name__}: {msg}") from None
        network.eval()
        return cls(network, tok, ActionStats.load(path), meta["world"], tuple(meta["source_image_size"]),
                   base_model=meta.get("base_model"))

    def freeze(self) -> "SemanticWorldModel":
        """This model in eval mode with its weights frozen, for planning: the planners
        differentiate with respect to the actions only. Returns the model itself."""
        self.network.eval()
        self.network.requires_grad_(False)
        return self

    # -- inputs ---------------------------------------------------------------------------------
    @property
    def config(self) -> Any:
        """The network's config: EmbeddedSWMConfig, or PaliGemmaConfig with the world-model keys."""
        return self.network.config

    def preprocess(self, images: np.ndarray) -> torch.Tensor:
        """uint8 (B, H, W, 3) camera frames -> (B, 3, h, w) floats in [0, 1] at the model's size."""
        images = np.asarray(images)
        if images.ndim == 3:
            images = images[None]
        if images.dtype != np.uint8 or images.ndim != 4 or images.shape[-1] != 3:
            raise SwmctlError(f"images must be uint8 (H, W, 3), got {images.dtype} {images.shape[1:]}")
        if tuple(images.shape[1:3]) != self.source_image_size:
            raise SwmctlError(f"image is {images.shape[1]}x{images.shape[2]}, the model expects "
                              f"{self.source_image_size[0]}x{self.source_image_size[1]} ({self.world} camera frames)")
        small = resize_frames(images, tuple(self.config.image_size))
        return torch.from_numpy(np.ascontiguousarray(small)).permute(0, 3, 1, 2).float().to(self.device) / 255.0

    def tokenize(self, questions: Sequence[str]) -> tuple[torch.Tensor, torch.Tensor]:
        if not questions or any(not isinstance(q, str) or not q.strip() for q in questions):
            raise SwmctlError("questions must be non-empty strings")
        enc = self.tokenizer(list(questions), padding=True, truncation=True,
                             max_length=self.config.max_question_len, return_tensors="pt")
        return enc["input_ids"], enc["attention_mask"].bool()

    def check_actions(self, actions: torch.Tensor) -> None:
        if actions.ndim != 3 or actions.shape[-1] != self.action_stats.dim:
            raise SwmctlError(f"actions must have shape (T, {self.action_stats.dim}), got {tuple(actions.shape[1:])}")
        if actions.shape[1] > self.config.max_actions:
            raise SwmctlError(f"at most {self.config.max_actions} actions, got {actions.shape[1]}")
        if not torch.isfinite(actions).all():
            raise SwmctlError("actions contain NaN or infinite values")

    # -- the model ------------------------------------------------------------------------------
    def loss(self, batch: Batch, aux_weight: float = 1.0,
             network: torch.nn.Module | None = None, rank_weight: float = 0.0,
             path_weight: float = 0.0, graded_rank_weight: float = 0.0,
             graded_rank_margin: float = 0.02) -> tuple[torch.Tensor, dict[str, float]]:
        """Cross-entropy on the answer + ``aux_weight`` x the attention position loss
        + ``rank_weight`` x a pairwise ranking loss between branches of one start and question
        + ``graded_rank_weight`` x the same among branches of one answer, ordered by their graded
        outcomes (``graded_rank_loss``)
        + ``path_weight`` x the squared error of the positions predicted after every action (the
        network's ``object_path``, where it has a path head).

        ``network`` is this model's network as wrapped for distributed training, if it is.
        """
        net = self.network if network is None else network
        image_features = (net.module if hasattr(net, "module") else net).encode_image(batch.pixel_values)
        out = net(image_features, batch.image_index, batch.input_ids, batch.attention_mask, batch.actions,
                  batch.action_mask)
        ce = F.cross_entropy(out["logits"], batch.labels)
        if "object_now" in out:
            mask = batch.target_mask[..., None].to(out["object_now"].dtype)
            denom = mask.sum().clamp(min=1.0) * 2
            aux = (((out["object_now"] - batch.target_now) ** 2 + (out["object_future"] - batch.target_future) ** 2)
                   * mask).sum() / denom
        else:  # a backbone without attention positions to supervise (PaliGemma): answers only
            aux = ce.new_zeros(())
        acc = (out["logits"].argmax(-1) == batch.labels).float().mean()
        rank = pairwise_rank_loss(out["logits"], batch.labels, batch.pair_group) if rank_weight else ce.new_zeros(())
        graded = (graded_rank_loss(out["logits"], batch.labels, batch.pair_group, batch.graded, graded_rank_margin)
                  if graded_rank_weight else ce.new_zeros(()))
        path = ce.new_zeros(())
        if path_weight and "object_path" in out and batch.target_path is not None:
            valid = (batch.action_mask[:, :, None] & batch.target_mask[:, None, :])[..., None].to(ce.dtype)
            err = ((out["object_path"] - batch.target_path) ** 2 * valid).sum()
            path = err / (valid.sum() * 2).clamp(min=1.0)
        total = ce + aux_weight * aux + rank_weight * rank + path_weight * path + graded_rank_weight * graded
        return total, {"ce": ce.item(), "aux": aux.item(), "rank": rank.item(), "graded": graded.item(),
                       "path": path.item(), "acc": acc.item()}

    @property
    def device(self) -> torch.device:
        return next(self.network.parameters()).device

    def encode_image(self, image: np.ndarray) -> torch.Tensor:
        """Image features to pass to ``score(image_features=...)`` so a planner encodes each frame once."""
        return self.network.encode_image(self.preprocess(image))

    def score(self, image: np.ndarray | None, candidates: torch.Tensor, questions: Sequence[str],
              prefix_lengths: Sequence[int] | None = None,
              image_features: torch.Tensor | None = None) -> torch.Tensor:
        """p(yes) of every question after every prefix of every candidate: (N, P, Q).

        ``candidates`` (N, T, A) are raw actions (gradients flow to them if they require grad);
        ``prefix_lengths`` defaults to [T]. One image encoding (skipped when ``image_features``
        from ``encode_image`` are given) and one batched forward pass.
        """
        logits, shape = self._answer_logits(image, candidates, questions, prefix_lengths, image_features)
        return logits.softmax(-1)[:, 1].view(shape)

    def score_logodds(self, image: np.ndarray | None, candidates: torch.Tensor, questions: Sequence[str],
                      prefix_lengths: Sequence[int] | None = None,
                      image_features: torch.Tensor | None = None) -> torch.Tensor:
        """log p(yes) - log p(not yes), (N, P, Q), from the same forward pass as :meth:`score`.

        ``sigmoid`` of it is ``score``; ``logsigmoid(+-z)`` is the log-probability of either answer
        without the rounding of ``log(1 - p)`` when p is close to 1 (a planner's log-value needs it).
        """
        logits, shape = self._answer_logits(image, candidates, questions, prefix_lengths, image_features)
        return _yes_logodds(logits).view(shape)

    def _answer_logits(self, image: np.ndarray | None, candidates: torch.Tensor, questions: Sequence[str],
                       prefix_lengths: Sequence[int] | None,
                       image_features: torch.Tensor | None) -> tuple[torch.Tensor, tuple[int, int, int]]:
        """The answer logits of every (candidate, prefix, question) row and the (N, P, Q) shape."""
        out, shape = self.forward_rows(image, candidates, questions, prefix_lengths, image_features)
        return out["logits"], shape

    def forward_rows(self, image: np.ndarray | None, candidates: torch.Tensor, questions: Sequence[str],
                     prefix_lengths: Sequence[int] | None = None, image_features: torch.Tensor | None = None
                     ) -> tuple[dict[str, torch.Tensor], tuple[int, int, int]]:
        """The network's whole output for every (candidate, prefix, question) row, rows ordered
        (candidate, prefix, question), and the (N, P, Q) shape: the answer ``logits`` and, for the
        embedded model, what it predicts on the way (``object_now`` / ``object_future`` positions)."""
        dev = self.device
        cand = torch.as_tensor(candidates, dtype=torch.float32)
        self.check_actions(cand)
        cand = cand.to(dev)  # differentiable: gradients still reach CPU candidates
        n, t, _ = cand.shape
        prefixes = list(prefix_lengths) if prefix_lengths is not None else [t]
        if any(not 0 <= p <= t for p in prefixes):
            raise SwmctlError(f"prefix lengths must be in [0, {t}], got {prefixes}")
        feats = self.encode_image(image) if image_features is None else image_features
        ids, am = self.tokenize(questions)
        ids, am = ids.to(dev), am.to(dev)
        nq, npre = len(questions), len(prefixes)
        # rows ordered (candidate, prefix, question)
        acts = self.action_stats.normalize(cand)
        adim = self.action_stats.dim
        acts = acts[:, None, None].expand(n, npre, nq, t, adim).reshape(n * npre * nq, t, adim)
        steps = torch.arange(t, device=dev)
        plen = torch.as_tensor(prefixes, device=dev)[None, :, None].expand(n, npre, nq).reshape(-1)
        amask = steps[None] < plen[:, None]
        acts = acts * amask[..., None]
        length = ids.shape[1]
        ids = ids[None, None].expand(n, npre, nq, length).reshape(n * npre * nq, length)
        am = am[None, None].expand(n, npre, nq, length).reshape(n * npre * nq, length)
        img_idx = torch.zeros(len(ids), dtype=torch.long, device=dev)
        return self.network(feats, img_idx, ids, am, acts, amask), (n, npre, nq)

    def frames_logodds(self, images: np.ndarray, questions: Sequence[str]) -> torch.Tensor:
        """log p(yes) - log p(not yes) of every question about each of N frames *now* (zero
        horizon): (N, Q), one encoder pass over the (N, H, W, 3) uint8 frames and one forward pass
        (a planner that scores predicted frames, such as AVD, asks this once per iteration)."""
        feats = self.encode_image(images)  # the backbone's own structure (a tensor or a tuple)
        n, nq, dev = 1 if np.ndim(images) == 3 else len(images), len(questions), self.device
        ids, am = self.tokenize(questions)
        length = ids.shape[1]
        ids = ids.to(dev)[None].expand(n, nq, length).reshape(n * nq, length)
        am = am.to(dev)[None].expand(n, nq, length).reshape(n * nq, length)
        img_idx = torch.arange(n, device=dev).repeat_interleave(nq)  # rows ordered (frame, question)
        acts = torch.zeros(n * nq, 0, self.action_stats.dim, device=dev)
        out = self.network(feats, img_idx, ids, am, acts, torch.zeros(n * nq, 0, dtype=torch.bool, device=dev))
        return _yes_logodds(out["logits"]).view(n, nq)

    @torch.no_grad()
    def prob_yes(self, image: np.ndarray, actions: np.ndarray | None, questions: Sequence[str]) -> np.ndarray:
        """p(yes) of each question about the state after ``actions`` (T, A); None or T=0 asks about now."""
        a = np.zeros((0, self.action_stats.dim), np.float32) if actions is None else np.asarray(actions, np.float32)
        if a.ndim != 2:
            raise SwmctlError(f"actions must have shape (T, {self.action_stats.dim}), got {a.shape}")
        self.network.eval()
        return self.score(image, torch.from_numpy(a)[None], questions)[0, 0].float().cpu().numpy()


def _yes_logodds(logits: torch.Tensor) -> torch.Tensor:
    """log p(yes) - log p(not yes) of (R, C) answer logits (class 1 is "yes"), computed in log
    space so that p close to 1 keeps its precision."""
    logp = logits.log_softmax(-1)
    rest = torch.cat([logp[:, :1], logp[:, 2:]], -1).logsumexp(-1)  # every answer but "yes"
    return logp[:, 1] - rest


def model_card(model: SemanticWorldModel, info: dict[str, Any]) -> str:
    n = sum(p.numel() for p in model.network.parameters())
    backbone = "embedded"
    if model.backbone == "paligemma":
        trained = sum(p.numel() for p in model.network.parameters() if p.requires_grad)
        how = (f"LoRA r={model.network.peft_config['default'].r}, {trained / 1e6:.3f} M trainable"
               if model.network.lora else "full fine-tuning")
        backbone = f"PaliGemma from {model.base_model} ({how})"
    lines = [f"# swmctl world model ({model.world})", "",
             f"- backbone: {backbone} ({n / 1e6:.2f} M parameters), input {model.config.image_size[0]}x"
             f"{model.config.image_size[1]} from {model.source_image_size[0]}x{model.source_image_size[1]} frames",
             f"- actions: {model.action_stats.dim}-D, normalised to [-1, 1] from low {list(model.action_stats.low)} "
             f"high {list(model.action_stats.high)}, at most {model.config.max_actions}"]
    for k, v in info.items():
        lines.append(f"- {k}: {v}")
    return "\n".join(lines) + "\n"
