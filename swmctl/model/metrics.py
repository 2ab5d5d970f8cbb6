"""Future-QA accuracy of a world model on held-out SAQA rows: overall, per family, per horizon
bucket, balanced (mean per-family recall of yes and no), and expected calibration error."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import torch

from swmctl.data.saqa import SaqaDataset
from swmctl.data.saqa.stats import BUCKET_LABELS, bucket_of
from swmctl.model.batching import GroupedBatcher
from swmctl.model.swm import SemanticWorldModel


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


@torch.no_grad()
def evaluate(model: SemanticWorldModel, ds: SaqaDataset, max_rows: int = 4096, seed: int = 0,
             questions_per_image: int = 8) -> QAReport:
    """Accuracy on up to ``max_rows`` rows of ``ds``, drawn uniformly (the natural answer mix)."""
    batcher = GroupedBatcher(ds, model.tokenizer, model.action_stats, tuple(model.config.image_size),
                             model.config.max_actions, n_roles=model.config.n_roles, balance=False, seed=seed,
                             max_question_len=model.config.max_question_len)
    rng = np.random.default_rng(seed)
    rows = np.sort(rng.choice(len(ds), size=min(max_rows, len(ds)), replace=False))
    # group rows that share a start frame so each frame is encoded once
    key = batcher.key[rows]
    order = np.argsort(key, kind="stable")
    rows, key = rows[order], key[order]
    cuts = np.flatnonzero(np.diff(key)) + 1
    groups = np.split(rows, cuts)
    model.network.eval()
    p_all, y_all, f_all, h_all = [], [], [], []
    for i in range(0, len(groups), 64):
        b = batcher.make_batch(groups[i:i + 64]).to(model.device)
        out = model.network(model.network.encode_image(b.pixel_values), b.image_index, b.input_ids,
                            b.attention_mask, b.actions, b.action_mask)
        p_all.append(out["logits"].softmax(-1)[:, 1].float().cpu().numpy())
        y_all.append(b.labels.cpu().numpy().astype(bool))
        f_all.extend(b.families)
        h_all.append(b.horizons.cpu().numpy())
    return report(np.concatenate(p_all), np.concatenate(y_all), np.array(f_all, dtype=object), np.concatenate(h_all))
