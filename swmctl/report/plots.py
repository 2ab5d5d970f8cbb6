"""The report's plots, each returned as PNG bytes (or None when there is nothing to draw)."""

from __future__ import annotations

from typing import Any, Callable, Sequence

import numpy as np

from swmctl.report.collect import EvalOnly, EvalRun, TrainRun
from swmctl.report.mpl import new_figure, png_bytes


def success_bars(evals: Sequence[EvalRun]) -> bytes | None:
    """One bar per eval folder: success rate with its 95% Wilson interval as the error bar."""
    if not evals:
        return None
    fig = new_figure(max(4.0, 1.2 * len(evals) + 2), 3.4)
    ax = fig.add_subplot()
    rates, lows, highs = [], [], []
    for ev in evals:
        n = len(ev.episodes)
        rate = 100.0 * ev.successes / n if n else 0.0
        lo, hi = ev.interval()
        rates.append(rate)
        # clipped: at 0 or n successes the interval's end equals the rate up to rounding
        lows.append(max(0.0, rate - 100 * lo))
        highs.append(max(0.0, 100 * hi - rate))
    x = np.arange(len(evals))
    ax.bar(x, rates, color="#4c78a8", yerr=[lows, highs], capsize=6, ecolor="#222")
    for xi, ev, r in zip(x, evals, rates):
        # inside a tall bar, above a short one, so 0/n stays readable
        tall = r > 12
        ax.text(xi if tall else xi + 0.06, 2 if tall else r + 2, f"{ev.successes}/{len(ev.episodes)}",
                ha="center" if tall else "left", va="bottom", color="white" if tall else "#222", fontsize=9)
    _folder_ticks(ax, evals)
    ax.set_ylim(0, 100)
    ax.set_ylabel("success (%)")
    ax.set_title("success rate, 95% Wilson interval")
    return png_bytes(fig)


def _folder_ticks(ax: Any, evals: Sequence[EvalRun]) -> None:
    """Eval folders by name (the summary table next to the plot gives task and agent)."""
    tilt = len(evals) > 3
    ax.set_xticks(range(len(evals)), [ev.folder.name for ev in evals], rotation=20 if tilt else 0,
                  ha="right" if tilt else "center", fontsize=8)


def _strip(evals: Sequence[EvalRun], value: Callable[[dict[str, Any]], float | None], ylabel: str,
           title: str) -> bytes | None:
    """Per-episode values of every eval folder side by side, green for successes, red for failures."""
    points = [[(value(r), bool(r.get("success"))) for r in ev.episodes] for ev in evals]
    points = [[(v, s) for v, s in pts if v is not None] for pts in points]
    if not any(points):
        return None
    fig = new_figure(max(4.0, 1.2 * len(evals) + 2), 3.0)
    ax = fig.add_subplot()
    rng = np.random.default_rng(0)  # a fixed jitter: the same inputs draw the same page
    for i, pts in enumerate(points):
        if not pts:
            continue
        v = np.array([p[0] for p in pts], float)
        ok = np.array([p[1] for p in pts])
        x = i + rng.uniform(-0.15, 0.15, len(v))
        ax.scatter(x[ok], v[ok], color="#2ca02c", label="success" if i == 0 else None, s=22)
        ax.scatter(x[~ok], v[~ok], color="#d62728", label="failure" if i == 0 else None, s=22)
        ax.hlines(v.mean(), i - 0.3, i + 0.3, color="#222", lw=1.5)
    _folder_ticks(ax, evals)
    ax.set_xlim(-0.6, len(evals) - 0.4)
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.legend(fontsize=8, loc="best")
    return png_bytes(fig)


def value_gain_plot(evals: Sequence[EvalRun]) -> bytes | None:
    return _strip(evals, lambda r: r.get("mean_value_gain"), "mean value gain per plan",
                  "planner value gain per episode (bar: mean)")


def plan_time_plot(evals: Sequence[EvalRun]) -> bytes | None:
    return _strip(evals, lambda r: r["plan_s"] / r["plans"] if r.get("plans") else None, "seconds per chunk",
                  "planning time per chunk (bar: mean)")


def _series(log: Sequence[dict[str, Any]], get: Callable[[dict[str, Any]], Any]) -> tuple[list[int], list[float]]:
    xs, ys = [], []
    for r in log:
        try:
            v = get(r)
        except (KeyError, TypeError):
            continue
        if v is not None and np.isfinite(v):
            xs.append(int(r["step"]))
            ys.append(float(v))
    return xs, ys


def training_curves(run: TrainRun) -> bytes | None:
    """Loss, and for world models test accuracy and within-start AUC, against the step."""
    if not run.log:
        return None
    panels: list[tuple[str, list[tuple[str, Callable[[dict[str, Any]], Any]]]]] = [
        ("loss", [("train loss", lambda r: r["loss"]), ("held-out loss", lambda r: r["val_loss"])])]
    if run.kind == "swm":
        panels.append(("test accuracy", [("accuracy", lambda r: r["test"]["accuracy"]),
                                         ("balanced", lambda r: r["test"]["balanced_accuracy"])]))
        panels.append(("test within-start AUC", [("mean", lambda r: r["test"]["auc"]["mean"]),
                                                 ("fine spread", lambda r: r["test"]["auc"]["fine"])]))
    drawn = [(title, [(name, *_series(run.log, get)) for name, get in lines]) for title, lines in panels]
    drawn = [(title, [s for s in lines if s[1]]) for title, lines in drawn]
    drawn = [d for d in drawn if d[1]]
    if not drawn:
        return None
    fig = new_figure(3.6 * len(drawn), 2.8)
    for k, (title, lines) in enumerate(drawn):
        ax = fig.add_subplot(1, len(drawn), k + 1)
        for name, xs, ys in lines:
            ax.plot(xs, ys, marker="o" if len(xs) < 30 else None, ms=3, label=name)
        ax.set_xlabel("step")
        ax.set_title(title, fontsize=10)
        ax.legend(fontsize=8)
    return png_bytes(fig)


def accuracy_plot(ev: EvalOnly) -> bytes | None:
    """Future-QA accuracy per family and per horizon bucket, one bar per split (test, ood)."""
    if not ev.qa:
        return None
    splits = list(ev.qa)
    fig = new_figure(10, 3.4)
    for k, (key, title) in enumerate((("per_family", "accuracy by family"), ("per_bucket", "accuracy by horizon"))):
        ax = fig.add_subplot(1, 2, k + 1, sharey=fig.axes[0] if fig.axes else None)
        cats = list(dict.fromkeys(c for s in splits for c in ev.qa[s].get(key, {})))
        width = 0.8 / len(splits)
        for j, s in enumerate(splits):
            vals = [ev.qa[s].get(key, {}).get(c, np.nan) for c in cats]
            ax.bar(np.arange(len(cats)) + (j - (len(splits) - 1) / 2) * width, vals, width, label=s)
        ax.set_xticks(range(len(cats)), cats, rotation=30 if key == "per_family" else 0, ha="right" if
                      key == "per_family" else "center", fontsize=8)
        ax.axhline(0.5, color="#888", lw=0.8, ls="--")
        ax.set_ylim(0, 1)
        ax.set_title(title, fontsize=10)
        ax.legend(fontsize=8)
    return png_bytes(fig)
