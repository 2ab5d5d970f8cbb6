"""Future-QA accuracy of a world model on held-out SAQA rows: overall, per family, per horizon
bucket, balanced (mean per-family recall of yes and no), and expected calibration error."""

from __future__ import annotations

import re
from dataclasses import dataclass, field

import numpy as np
import torch

from swmctl.data.saqa import SaqaDataset
from swmctl.data.saqa.stats import BUCKET_LABELS, bucket_of
from swmctl.envs.langtable.blocks import BLOCK_SETS, COLORS, SHAPES, color_of
from swmctl.model.batching import GroupedBatcher
from swmctl.model.swm import SemanticWorldModel
from swmctl.errors import SwmctlError


def expected_calibration_error(p_yes: np.ndarray, labels: np.ndarray, bins: int = 10) -> float:
    """ECE of the predicted answer's confidence, equal-width bins on [0.5, 1]."""
    p_yes, labels = np.asarray(p_yes, np.float64), np.asarray(labels, bool)
    conf = np.maximum(p_yes, 1 - p_yes)
    correct = (p_yes >= 0.5) == labels
    edges = np.linspace(0.5, 1.0, bins + 1)
    which = np.clip(np.searchsorted(edges, conf, side="right") - 1, 0, bins - 1)
    ece = 0.0
    for b in range(bins):
        sel = which == b
        if sel.any():
            ece += sel.mean() * abs(correct[sel].mean() - conf[sel].mean())
    return float(ece)


@dataclass
class QAReport:
    n: int
    accuracy: float
    balanced_accuracy: float
    ece: float
    per_family: dict[str, float] = field(default_factory=dict)
    per_family_balanced: dict[str, float] = field(default_factory=dict)
    per_bucket: dict[str, float] = field(default_factory=dict)
    yes_rate: float = 0.0
    # LangTable: accuracy (and row count) by what the question names that training never showed
    per_novelty: dict[str, float] = field(default_factory=dict)
    novelty_rows: dict[str, int] = field(default_factory=dict)

    def to_dict(self) -> dict:
        return dict(self.__dict__)


def report(p_yes: np.ndarray, labels: np.ndarray, families: np.ndarray, horizons: np.ndarray) -> QAReport:
    pred = np.asarray(p_yes) >= 0.5
    labels = np.asarray(labels, bool)
    families = np.asarray(families, dtype=object)
    correct = pred == labels
    per_fam, per_fam_bal = {}, {}
    for f in sorted(set(families)):
        sel = families == f
        per_fam[f] = float(correct[sel].mean())
        recalls = [correct[sel & (labels == a)].mean() for a in (False, True) if (sel & (labels == a)).any()]
        per_fam_bal[f] = float(np.mean(recalls))
    buckets = bucket_of(np.asarray(horizons))
    per_bucket = {BUCKET_LABELS[k]: float(correct[buckets == k].mean()) for k in sorted(set(buckets.tolist()))}
    return QAReport(n=int(len(labels)), accuracy=float(correct.mean()),
                    balanced_accuracy=float(np.mean(list(per_fam_bal.values()))),
                    ece=expected_calibration_error(p_yes, labels), per_family=per_fam,
                    per_family_balanced=per_fam_bal, per_bucket=per_bucket, yes_rate=float(labels.mean()))


_BLOCK_NAME = re.compile(rf"\b({'|'.join(COLORS)}) ({'|'.join(SHAPES)})\b")
_TRAINED_BLOCKS = frozenset(BLOCK_SETS["train"])
_TRAINED_COLOURS = frozenset(color_of(b) for b in BLOCK_SETS["train"])


def question_novelty(question: str) -> str:
    """What a LangTable question names that the training block set never showed:
    ``unseen colour`` (a block of a colour no training block has: purple), ``new pairing`` (a
    trained colour on a trained shape, in a pair that is not a training block), ``training
    blocks``, or ``no block`` (questions about the peg alone)."""
    pairs = _BLOCK_NAME.findall(question.lower())
    if not pairs:
        return "no block"
    if any(c not in _TRAINED_COLOURS for c, _ in pairs):
        return "unseen colour"
    if any(f"{c}_{s}" not in _TRAINED_BLOCKS for c, s in pairs):
        return "new pairing"
    return "training blocks"


def novelty_report(correct: np.ndarray, questions: list[str]) -> tuple[dict[str, float], dict[str, int]]:
    kinds = np.array([question_novelty(q) for q in questions], dtype=object)
    acc = {k: float(correct[kinds == k].mean()) for k in sorted(set(kinds.tolist()))}
    return acc, {k: int((kinds == k).sum()) for k in acc}


@torch.no_grad()
def evaluate(model: SemanticWorldModel, ds: SaqaDataset, max_rows: int = 4096, seed: int = 0,
             questions_per_image: int = 8) -> QAReport:
    """Accuracy on up to ``max_rows`` trunk rows of ``ds`` (the recorded episodes' own actions;
    branch rows are measured by :func:`evaluate_ranking`), drawn uniformly (the natural answer mix)."""
    batcher = GroupedBatcher(ds, model.tokenizer, model.action_stats, tuple(model.config.image_size),
                             model.config.max_actions, n_roles=model.config.n_roles, balance=False, seed=seed,
                             max_question_len=model.config.max_question_len)
    rng = np.random.default_rng(seed)
    trunk = np.flatnonzero(ds.branch_ids < 0)
    if len(trunk) == 0:
        raise SwmctlError(f"the {ds.split} split of {ds.root} has no trunk rows to measure accuracy on")
    rows = np.sort(rng.choice(trunk, size=min(max_rows, len(trunk)), replace=False))
    # group rows that share a start frame so each frame is encoded once
    key = batcher.key[rows]
    order = np.argsort(key, kind="stable")
    rows, key = rows[order], key[order]
    cuts = np.flatnonzero(np.diff(key)) + 1
    groups = np.split(rows, cuts)
    model.network.eval()
    p_all, y_all, f_all, h_all, q_all = [], [], [], [], []
    for i in range(0, len(groups), 64):
        b = batcher.make_batch(groups[i:i + 64]).to(model.device)
        out = model.network(model.network.encode_image(b.pixel_values), b.image_index, b.input_ids,
                            b.attention_mask, b.actions, b.action_mask)
        p_all.append(out["logits"].softmax(-1)[:, 1].float().cpu().numpy())
        y_all.append(b.labels.cpu().numpy().astype(bool))
        f_all.extend(b.families)
        q_all.extend(b.questions)
        h_all.append(b.horizons.cpu().numpy())
    p, y = np.concatenate(p_all), np.concatenate(y_all)
    rep = report(p, y, np.array(f_all, dtype=object), np.concatenate(h_all))
    if model.world == "langtable":
        rep.per_novelty, rep.novelty_rows = novelty_report((p >= 0.5) == y, q_all)
    return rep


# --- ranking of action chunks from one start (counterfactual branch groups) -----------------------

# Branch kinds that make a policy-like spread of chunks (the oracle's continuation, with noise),
# and base-policy samples: the fine scale at which a planner's candidates differ.
FINE_KINDS = ("oracle", "oracle_noise")
POLICY_KINDS = ("policy",)


@dataclass
class RankReport:
    """Within-start ranking of action chunks, per family, on held-out branch groups.

    ``auc``: P(p_yes of a yes-branch > p_yes of a no-branch of the same start and question)
    (ties count half): 0.5 for a model that ignores the actions, 1.0 for a perfect ranking.
    ``auc_fine`` / ``auc_policy``: the same over pairs of fine-spread / base-policy branches only.
    ``accuracy`` on the branch rows and ``shuffled_accuracy`` with each row's actions swapped for
    another row's of the same horizon (the drop is what the model reads from the actions).
    """

    groups: int
    rows: int
    auc: dict[str, float] = field(default_factory=dict)
    pairs: dict[str, int] = field(default_factory=dict)
    auc_fine: dict[str, float] = field(default_factory=dict)
    pairs_fine: dict[str, int] = field(default_factory=dict)
    auc_policy: dict[str, float] = field(default_factory=dict)
    pairs_policy: dict[str, int] = field(default_factory=dict)
    accuracy: dict[str, float] = field(default_factory=dict)
    shuffled_accuracy: dict[str, float] = field(default_factory=dict)

    @property
    def mean_auc(self) -> float:
        return float(np.mean(list(self.auc.values()))) if self.auc else float("nan")

    @property
    def mean_auc_fine(self) -> float:
        return float(np.mean(list(self.auc_fine.values()))) if self.auc_fine else float("nan")

    @property
    def mean_auc_policy(self) -> float:
        return float(np.mean(list(self.auc_policy.values()))) if self.auc_policy else float("nan")

    def to_dict(self) -> dict:
        d = dict(self.__dict__)
        d["mean_auc"], d["mean_auc_fine"], d["mean_auc_policy"] = self.mean_auc, self.mean_auc_fine, self.mean_auc_policy
        return d


TIE_TOL = 1e-6  # probabilities closer than this are a tie (batched float arithmetic differs by ~1e-8)


def group_auc(p_yes: np.ndarray, labels: np.ndarray, group: np.ndarray,
              mask: np.ndarray | None = None) -> tuple[float, int]:
    """Pooled within-group AUC over (yes, no) pairs of the same group (rows with ``mask``)."""
    wins, n = 0.0, 0
    keep = np.ones(len(p_yes), bool) if mask is None else np.asarray(mask, bool)
    p_yes, labels, group = np.asarray(p_yes)[keep], np.asarray(labels, bool)[keep], np.asarray(group)[keep]
    order = np.argsort(group, kind="stable")
    p_yes, labels, group = p_yes[order], labels[order], group[order]
    cuts = np.flatnonzero(np.diff(group)) + 1
    for sl in np.split(np.arange(len(group)), cuts):
        y, no = p_yes[sl][labels[sl]], p_yes[sl][~labels[sl]]
        if len(y) and len(no):
            d = y[:, None] - no[None, :]
            wins += float((d > TIE_TOL).sum() + 0.5 * (np.abs(d) <= TIE_TOL).sum())
            n += d.size
    return (wins / n if n else float("nan")), n


def _shuffle_same_horizon(actions: torch.Tensor, mask: torch.Tensor, rng: np.random.Generator) -> torch.Tensor:
    """Each row's actions replaced by another row's of the same length (a random permutation)."""
    lengths = mask.sum(1).cpu().numpy()
    perm = np.arange(len(lengths))
    for h in np.unique(lengths):
        idx = np.flatnonzero(lengths == h)
        perm[idx] = rng.permutation(idx)
    return actions[torch.from_numpy(perm).to(actions.device)]


@torch.no_grad()
def evaluate_ranking(model: SemanticWorldModel, ds: SaqaDataset, max_groups: int = 4000, seed: int = 0,
                     shuffle: bool = True) -> RankReport | None:
    """:class:`RankReport` on up to ``max_groups`` question groups of branch rows of ``ds``
    (None when ``ds`` has no branch rows)."""
    batcher = GroupedBatcher(ds, model.tokenizer, model.action_stats, tuple(model.config.image_size),
                             model.config.max_actions, n_roles=model.config.n_roles, balance=False, seed=seed,
                             max_question_len=model.config.max_question_len)
    n_groups = len(batcher.qg_start)
    if n_groups == 0:
        return None
    rng = np.random.default_rng(seed)
    picks = np.sort(rng.choice(n_groups, size=min(max_groups, n_groups), replace=False))
    groups = [batcher.qg_rows[batcher.qg_start[g]:batcher.qg_end[g]] for g in picks]
    model.network.eval()
    p_all, p_shuf, y_all, gid = [], [], [], []
    fams: list[str] = []
    kinds_all: list[np.ndarray] = []
    kind_of = ds.branch_kinds()
    for i in range(0, len(groups), 64):
        chunk = groups[i:i + 64]
        b = batcher.make_batch(chunk).to(model.device)
        feats = model.network.encode_image(b.pixel_values)
        out = model.network(feats, b.image_index, b.input_ids, b.attention_mask, b.actions, b.action_mask)
        p_all.append(out["logits"].softmax(-1)[:, 1].float().cpu().numpy())
        if shuffle:
            acts = _shuffle_same_horizon(b.actions, b.action_mask, rng)
            out_s = model.network(feats, b.image_index, b.input_ids, b.attention_mask, acts, b.action_mask)
            p_shuf.append(out_s["logits"].softmax(-1)[:, 1].float().cpu().numpy())
        y_all.append(b.labels.cpu().numpy().astype(bool))
        fams.extend(b.families)
        for j, rows in enumerate(chunk):
            gid.append(np.full(len(rows), i + j))
            kinds_all.append(kind_of[rows])
    p, y, g = np.concatenate(p_all), np.concatenate(y_all), np.concatenate(gid)
    ps = np.concatenate(p_shuf) if shuffle else None
    fam, kinds = np.asarray(fams, dtype=object), np.concatenate(kinds_all)
    rep = RankReport(groups=len(groups), rows=int(len(p)))
    fine, pol = np.isin(kinds, FINE_KINDS), np.isin(kinds, POLICY_KINDS)
    for f in sorted(set(fam)):
        sel = fam == f
        for (auc_d, n_d, m) in ((rep.auc, rep.pairs, sel), (rep.auc_fine, rep.pairs_fine, sel & fine),
                                (rep.auc_policy, rep.pairs_policy, sel & pol)):
            a, n = group_auc(p, y, g, m)
            if n:
                auc_d[f], n_d[f] = a, n
        rep.accuracy[f] = float(((p[sel] >= 0.5) == y[sel]).mean())
        if shuffle:
            rep.shuffled_accuracy[f] = float(((ps[sel] >= 0.5) == y[sel]).mean())
    rep.accuracy["all"] = float(((p >= 0.5) == y).mean())
    if shuffle:
        rep.shuffled_accuracy["all"] = float(((ps >= 0.5) == y).mean())
    return rep
