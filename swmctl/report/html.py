"""The report page: one static HTML file, inline CSS, plots embedded as base64 PNGs, videos linked
relatively (so the page works from disk, moved together with the folders it shows)."""

from __future__ import annotations

import base64
import datetime as _dt
import html
import math
import os
from pathlib import Path
from typing import Any, Iterable, Sequence
from urllib.parse import quote

from swmctl.evaluation.records import objective_label
from swmctl.report import plots
from swmctl.report.collect import EvalOnly, EvalRun, ReportInputs, TrainRun

CSS = """
body { font-family: system-ui, -apple-system, "Segoe UI", sans-serif; margin: 2em auto; max-width: 1200px;
       color: #222; background: #fff; padding: 0 1em; }
h1 { border-bottom: 2px solid #4c78a8; padding-bottom: .2em; }
h2 { margin-top: 2em; color: #4c78a8; }
h3 { margin-top: 1.5em; }
table { border-collapse: collapse; margin: .6em 0; font-size: 14px; }
th, td { border: 1px solid #ccc; padding: 3px 9px; text-align: right; }
th { background: #eef3f8; }
td:first-child, th:first-child { text-align: left; }
td.ok { color: #2c7a2c; font-weight: 600; } td.fail { color: #b02a2a; font-weight: 600; }
img.plot { max-width: 100%; display: block; margin: .6em 0; }
.videos { display: flex; flex-wrap: wrap; gap: 1em; }
.videos figure { margin: 0; } video { max-width: 380px; border: 1px solid #ccc; }
pre { background: #f6f6f6; padding: .6em; overflow-x: auto; font-size: 13px; }
.muted { color: #777; }
"""


def esc(x: Any) -> str:
    return html.escape(str(x))


def fmt(v: Any, digits: int = 3) -> str:
    """Numbers to a fixed precision; missing and NaN as a dash."""
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return "-"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, float):
        return f"{v:.{digits}f}"
    return str(v)


class Raw(str):
    """Markup that :func:`table` inserts as it is (already escaped)."""


def table(headers: Sequence[str], rows: Iterable[Sequence[Any]], classes: Iterable[Sequence[str]] | None = None) -> str:
    """An HTML table; cells are escaped unless passed as ``Raw``."""
    head = "".join(f"<th>{esc(h)}</th>" for h in headers)
    body = []
    cls_rows = iter(classes) if classes is not None else None
    for row in rows:
        cls = next(cls_rows) if cls_rows is not None else [""] * len(row)
        cells = "".join(f"<td{f' class={c}' if c else ''}>{v if isinstance(v, Raw) else esc(v)}</td>"
                        for v, c in zip(row, cls))
        body.append(f"<tr>{cells}</tr>")
    return f"<table><tr>{head}</tr>{''.join(body)}</table>"


def img(png: bytes | None, alt: str) -> str:
    if png is None:
        return ""
    return f'<img class="plot" alt="{esc(alt)}" src="data:image/png;base64,{base64.b64encode(png).decode()}">'


def rel_url(target: Path, page_dir: Path) -> str:
    """``target`` relative to the page's folder, as a URL path."""
    return quote(Path(os.path.relpath(target.resolve(), page_dir.resolve())).as_posix())


# -- sections -------------------------------------------------------------------------------------
def eval_summary(evals: Sequence[EvalRun]) -> str:
    rows = []
    for ev in evals:
        c, n = ev.config, len(ev.episodes)
        lo, hi = ev.interval()
        plans = sum(r.get("plans", 0) for r in ev.episodes)
        rows.append([Raw(f'<a href="#{anchor(ev.folder)}">{esc(ev.folder.name)}</a>'), c.get("task"), fmt(bool(c.get("ood"))),
                     ev.label.split(" / ")[-1], f"{100 * ev.successes / n:.1f}%" if n else "-",
                     f"[{100 * lo:.1f}, {100 * hi:.1f}]", n,
                     fmt(sum(r.get("plan_s", 0.0) for r in ev.episodes) / plans) if plans else "-",
                     fmt(sum(r.get("wall_s", 0.0) for r in ev.episodes) / n, 1) if n else "-"])
    return table(["eval folder", "task", "ood", "agent", "success", "95% CI (Wilson)", "episodes", "s/chunk",
                  "s/episode"], rows)


def anchor(folder: Path) -> str:
    return "e-" + quote(folder.resolve().as_posix(), safe="").replace("%", "_")


def eval_section(ev: EvalRun, page_dir: Path) -> str:
    c = ev.config
    parts = [f'<h3 id="{anchor(ev.folder)}">{esc(ev.label)} <span class="muted">({esc(ev.folder)})</span></h3>',
             f'<p class="muted">world {esc(c.get("world"))}, model {esc(c.get("model") or "-")}, policy '
             f'{esc(c.get("policy") or "-")}, horizon {esc(c.get("horizon"))}, execute {esc(c.get("execute"))}, '
             f'planner settings {esc(c.get("planner_settings") or {})}'
             + (f', value {esc(objective_label(c))}' if c.get("planner") else "") + '</p>']
    rows, classes = [], []
    for r in ev.episodes:
        s = int(r["seed"])
        video = Raw(f'<a href="{rel_url(ev.videos[s], page_dir)}">mp4</a>') if s in ev.videos else "-"
        rows.append([s, "yes" if r.get("success") else "no", r.get("steps"), r.get("plans"), fmt(r.get("plan_s")),
                     fmt(r["plan_s"] / r["plans"]) if r.get("plans") else "-", fmt(r.get("mean_value_gain"), 4),
                     r.get("subgoal_reached", "-"), fmt(r.get("wall_s"), 1), video])
        classes.append(["", "ok" if r.get("success") else "fail"] + [""] * 8)
    parts.append(table(["seed", "success", "steps", "plans", "plan time (s)", "s/chunk", "value gain",
                        "subgoals reached", "wall (s)", "video"], rows, classes))
    if ev.videos:
        figs = "".join(f'<figure><video controls preload="metadata" src="{rel_url(v, page_dir)}"></video>'
                       f'<figcaption>seed {s}: {"success" if _ep(ev, s).get("success") else "failure"}</figcaption>'
                       f'</figure>' for s, v in sorted(ev.videos.items()))
        parts.append(f'<div class="videos">{figs}</div>')
    return "\n".join(parts)


def _ep(ev: EvalRun, seed: int) -> dict[str, Any]:
    return next(r for r in ev.episodes if int(r["seed"]) == seed)


def run_section(run: TrainRun) -> str:
    what = "world model" if run.kind == "swm" else f"base policy ({run.config.get('task', '?')})"
    parts = [f"<h3>{esc(run.folder.name)}: {esc(what)} <span class=\"muted\">({esc(run.folder)})</span></h3>"]
    last = run.log[-1] if run.log else {}
    facts = [("steps", last.get("step")), ("elapsed (s)", fmt(last.get("elapsed_s"), 0)),
             ("last loss", fmt(last.get("loss"), 4))]
    if run.kind == "swm":
        test = last.get("test", {})
        facts += [("test accuracy", fmt(test.get("accuracy"))), ("test balanced accuracy",
                  fmt(test.get("balanced_accuracy"))), ("test ECE", fmt(test.get("ece")))]
    else:
        facts += [("held-out loss", fmt(last.get("val_loss"), 5)), ("best held-out loss",
                  fmt(last.get("best_val_loss"), 5))]
    parts.append(table(["", "value"], facts))
    parts.append(img(plots.training_curves(run), f"training curves of {run.folder.name}"))
    auc = last.get("test", {}).get("auc") if run.kind == "swm" else None
    if auc:
        fams = [k for k in auc if k not in ("mean", "fine")]
        parts.append("<p>within-start ranking AUC on the test branches at the last evaluation "
                     f"(mean {fmt(auc.get('mean'))}, fine spread {fmt(auc.get('fine'))}):</p>")
        parts.append(table(["family", "AUC"], [[f, fmt(auc[f])] for f in fams]))
    if run.card:
        parts.append(f"<details><summary>model card (best/)</summary><pre>{esc(run.card)}</pre></details>")
    if run.config:
        parts.append("<details><summary>config.yaml</summary>"
                     + table(["option", "value"], [[k, v] for k, v in run.config.items()]) + "</details>")
    return "\n".join(parts)


def eval_only_section(ev: EvalOnly) -> str:
    parts = [f"<h3>{esc(ev.path.name)} <span class=\"muted\">({esc(ev.path)})</span></h3>"]
    for split, r in ev.qa.items():
        parts.append(f"<p><b>{esc(split)}</b>: {r.get('n')} questions, accuracy {fmt(r.get('accuracy'))}, balanced "
                     f"{fmt(r.get('balanced_accuracy'))}, ECE {fmt(r.get('ece'))}, yes-rate {fmt(r.get('yes_rate'), 2)}</p>")
    parts.append(img(plots.accuracy_plot(ev), f"accuracy by family and horizon, {ev.path.name}"))
    splits = list(ev.qa)
    if splits:
        fams = list(dict.fromkeys(f for s in splits for f in ev.qa[s].get("per_family", {})))
        parts.append(table(["family"] + [f"{s} {m}" for s in splits for m in ("accuracy", "balanced")],
                           [[f] + [fmt(ev.qa[s].get(k, {}).get(f)) for s in splits
                                   for k in ("per_family", "per_family_balanced")] for f in fams]))
        buckets = list(dict.fromkeys(b for s in splits for b in ev.qa[s].get("per_bucket", {})))
        parts.append(table(["horizon"] + [f"{s} accuracy" for s in splits],
                           [[b] + [fmt(ev.qa[s].get("per_bucket", {}).get(b)) for s in splits] for b in buckets]))
    for split, r in ev.ranking.items():
        acc, shuf = r.get("accuracy", {}), r.get("shuffled_accuracy", {})
        parts.append(f"<p><b>{esc(split)}</b>: {r.get('groups')} branch question groups, {r.get('rows')} rows; "
                     f"within-start AUC {fmt(r.get('mean_auc'))} (fine spread {fmt(r.get('mean_auc_fine'))}); "
                     f"branch accuracy {fmt(acc.get('all'))}, shuffled actions {fmt(shuf.get('all'))}</p>")
        rows = []
        for f in sorted(k for k in acc if k != "all"):
            drop = acc[f] - shuf[f] if f in shuf else None
            rows.append([f, fmt(r.get("auc", {}).get(f)), r.get("pairs", {}).get(f, 0), fmt(r.get("auc_fine", {}).get(f)),
                         fmt(r.get("auc_policy", {}).get(f)), fmt(acc.get(f)), fmt(shuf.get(f)),
                         "-" if drop is None else f"{drop:+.3f}"])
        parts.append(table(["family", "AUC", "pairs", "AUC fine", "AUC policy", "accuracy", "shuffled", "drop"], rows))
    return "\n".join(parts)


def render(inputs: ReportInputs, page_dir: Path) -> str:
    """The whole page for ``inputs``, with links relative to ``page_dir`` (the page's folder)."""
    body = [f"<h1>swmctl report</h1><p class=\"muted\">generated {_dt.datetime.now():%Y-%m-%d %H:%M} from "
            f"{len(inputs.evals)} eval folder(s), {len(inputs.runs)} training run(s), "
            f"{len(inputs.eval_only)} eval-only file(s)</p>"]
    if inputs.evals:
        body += ["<h2>Closed-loop evaluations</h2>", img(plots.success_bars(inputs.evals), "success rates"),
                 eval_summary(inputs.evals)]
        gain, times = plots.value_gain_plot(inputs.evals), plots.plan_time_plot(inputs.evals)
        body += [img(gain, "value gain per episode"), img(times, "planning time per chunk")]
        if gain is None and times is None:
            body.append('<p class="muted">no plans in these evaluations (the base policy alone): no value gain '
                        'or planning time to plot</p>')
        body += [eval_section(ev, page_dir) for ev in inputs.evals]
    if inputs.eval_only:
        body += ["<h2>World-model accuracy (--eval-only)</h2>"] + [eval_only_section(e) for e in inputs.eval_only]
    if inputs.runs:
        body += ["<h2>Training runs</h2>"] + [run_section(r) for r in inputs.runs]
    return ("<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\"><title>swmctl report</title>"
            f"<style>{CSS}</style></head><body>\n" + "\n".join(body) + "\n</body></html>\n")
