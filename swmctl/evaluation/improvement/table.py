"""The table itself, rebuilt from the markers: data (``table.json``) and Markdown (``table.md``)."""

from __future__ import annotations

from typing import Any

from swmctl.evaluation.improvement.config import planner_settings_for
from swmctl.evaluation.improvement.plan import Entry, Plan, task_slug
from swmctl.evaluation.improvement.rows import AVD_TASKS, COLUMN_TITLES, GROUP_TITLES, GROUPS, STAGES, Row
from swmctl.evaluation.improvement.state import Markers, blocked_note, cell_state
from swmctl.evaluation.intervals import wilson_interval
from swmctl.evaluation.paired import compare_outcomes, load_outcomes, mcnemar_exact
from swmctl.utils.io import atomic_path, write_json_atomic
from swmctl.utils.seeds import format_seed_spec


def entry_json(plan: Plan, markers: Markers, e: Entry) -> dict[str, Any]:
    """A table cell as data: the evaluation's numbers when done, else its state and what it lacks."""
    if e.cell is None:
        return {"status": e.note}
    state, why = cell_state(plan, markers, e.cell)
    if state == "done":
        return {"status": "done", **(markers.result(plan.cells[e.cell]) or {})}
    if state == "blocked":
        missing, note = blocked_note(plan, markers, e.cell)
        return {"status": state, "missing": missing, "note": note}
    return {"status": state, **({"note": why} if why else {})}


def entry_text(cell: dict[str, Any]) -> str:
    """A table cell in Markdown: '12% [6, 24] 6/50, 0.15 s', or its state ('to do', 'base policy missing')."""
    status = cell["status"]
    if status != "done":
        return {"n/a": "–", "blocked": cell.get("missing", status)}.get(status, status)
    lo, hi = cell["ci95"]
    plan, decide = cell.get("plan_s_per_chunk"), cell.get("decide_s_per_chunk")
    plan_s = "" if plan is None else f", {plan:.2f} s"
    if decide is not None:  # the agent's whole time per chunk, proposals included
        plan_s = f", {decide:.2f} s" if plan is None else f"{plan_s} ({decide:.2f} s in all)"
    paired = cell.get("vs_base")
    vs = "" if paired is None else f"; {paired['only']} / {paired['only_base']} (p {paired['p_value']:.2g})"
    return f"{cell['pc_success']:.0f}% [{lo:.0f}, {hi:.0f}] {cell['successes']}/{cell['episodes']}{plan_s}{vs}"


def add_paired_with_base(plan: Plan, row: Row, cells: dict[str, dict[str, Any]]) -> None:
    """Give each finished non-base cell of a row ``vs_base``: the seeds it alone won, those the
    row's base alone won, and the exact McNemar p-value (both ran the same seeds: paired)."""
    folder = {e.column: plan.cells[e.cell].out for e in plan.entries if e.row == row and e.cell}
    if cells.get("base", {}).get("status") != "done":
        return
    seeds = set(plan.cfg.seeds)

    def outcomes(column: str) -> dict[int, bool]:
        return {s: ok for s, ok in load_outcomes(folder[column]).items() if s in seeds}

    base = outcomes("base")
    for column, cell in cells.items():
        if column != "base" and cell.get("status") == "done":
            c = compare_outcomes(outcomes(column), base)
            cell["vs_base"] = {"only": len(c.only_a), "only_base": len(c.only_b), "p_value": c.p_value}


def table_json(plan: Plan, markers: Markers) -> dict[str, Any]:
    """The table as data: settings, per row its cells and base policies' training, averages, work time."""
    cfg = plan.cfg
    from swmctl.planning.base import get_planner

    worlds = sorted({r.world for r in plan.rows})
    rows = []
    for row in plan.rows:
        policies = []
        for t in row.policy_tasks:
            cid = f"train/base/{task_slug(t, row.ood)}"
            res = markers.result(plan.cells[cid]) if cid in plan.cells else None
            given = plan.policy_runs.get(task_slug(t, row.ood))
            policies.append({"task": t, "ood": row.ood, **({"status": "given", "run": given} if given else
                                                           {"status": "done", **res} if res else
                                                           {"status": "missing"})})
        cells = {e.column: entry_json(plan, markers, e) for e in plan.entries if e.row == row}
        add_paired_with_base(plan, row, cells)
        rows.append({"id": row.id, "group": row.group, "label": row.label, "task": row.task, "world": row.world,
                     "ood": row.ood, "base_policies": policies, "cells": cells})
    averages: dict[str, dict[str, dict[str, Any]]] = {}
    for group in GROUPS:
        for column in cfg.columns:
            vals = [r["cells"][column] for r in rows if r["group"] == group and column in r["cells"]]
            if vals and all(v["status"] == "done" for v in vals):
                k, n = sum(v["successes"] for v in vals), sum(v["episodes"] for v in vals)
                lo, hi = wilson_interval(k, n)
                averages.setdefault(group, {})[column] = {"pc_success": round(100.0 * k / n, 2),
                                                          "ci95": [round(100 * lo, 2), round(100 * hi, 2)],
                                                          "successes": k, "episodes": n}
                if all("vs_base" in v for v in vals):  # pooled over the group's rows: the seeds stay paired
                    only, only_base = (sum(v["vs_base"][k] for v in vals) for k in ("only", "only_base"))
                    averages[group][column]["vs_base"] = {"only": only, "only_base": only_base,
                                                          "p_value": mcnemar_exact(only, only_base)}
    states = [cell_state(plan, markers, c)[0] for c in plan.cells]
    # per cell, for the sums below; adopted episodes count with the seconds they took where they ran
    spent = {cid: markers.wall_s(c) + ((markers.result(c) or {}).get("adopted_wall_s") or 0.0)
             for cid, c in plan.cells.items()}
    return {
        "seeds": format_seed_spec(list(cfg.seeds)), "episodes_per_cell": len(cfg.seeds), "interval": "wilson 95%",
        "columns": list(cfg.columns), "models": {w: plan.models.get(w) for w in worlds},
        "swm_planner": {"name": cfg.planner, "proposals": cfg.proposals, "objective": cfg.objective or "per subgoal spec",
                        "overrides": cfg.planner_overrides,
                        # None: each spec's (the paper's completion test at 0.9, no going back)
                        "done_threshold": cfg.done_threshold, "undo_threshold": cfg.undo_threshold,
                        "settings": {w: vars(get_planner(cfg.planner, **planner_settings_for(cfg, w)))
                                     for w in worlds}},
        "idql": {"settings": cfg.idql_settings, "train": cfg.idql_train, "runs": plan.idql_runs},
        "avd": {"settings": cfg.avd_settings, "proposals": cfg.avd_proposals, "runs": plan.avd_runs,
                "train": cfg.avd_train, "data_tasks": {w: list(AVD_TASKS[w]) for w in worlds}},
        "base_policy_train": cfg.policy_train, "base_policy_runs": plan.policy_runs, "demos": format_seed_spec(list(cfg.demos)),
        "suboptimal": format_seed_spec(list(cfg.suboptimal)), "eval_max_steps": cfg.eval_max_steps,
        "rows": rows, "averages": averages,
        "cells": {s: states.count(s) for s in ("done", "running", "to do", "failed", "blocked") if s in states},
        # the sum over cells of the seconds spent on them (across resumes): the table's wall time
        "work_s": round(sum(spent.values()), 1),
        # what dominates it: the same sum per stage, and per evaluation column
        "work_s_by_stage": {stage: round(sum(spent[c.id] for c in plan.cells.values() if c.stage == stage), 1)
                            for stage in STAGES},
        "work_s_by_column": {column: round(sum(spent[e.cell] for e in plan.entries if e.column == column and e.cell), 1)
                             for column in dict.fromkeys(e.column for e in plan.entries)},
    }


def table_markdown(t: dict[str, Any]) -> str:
    cols = t["columns"]
    length = "" if t.get("eval_max_steps") is None else f", episodes of {t['eval_max_steps']} steps"
    lines = [f"# Policy improvement: success over {t['episodes_per_cell']} seeds ({t['seeds']}){length}", "",
             "Each cell: success % [95% Wilson interval] successes/episodes, plan seconds per chunk (in brackets: "
             "the agent's whole time per chunk, proposals and completion test included; the base and IDQL, "
             "which do not plan, show that alone); after a column other than the base: the seeds it alone won "
             "/ the row's base alone won on the same seeds (exact McNemar p), pooled over the rows in the "
             "averages.", ""]
    for group, title in GROUP_TITLES.items():
        rows = [r for r in t["rows"] if r["group"] == group]
        if not rows:
            continue
        lines += [f"## {title}", "", "| task | base policy: steps (min) | " + " | ".join(COLUMN_TITLES[c] for c in cols)
                  + " |", "|---" * (len(cols) + 2) + "|"]
        for r in rows:
            train = ", ".join(f"{p['steps']} ({p['train_s'] / 60:.1f})" if p["status"] == "done" else
                              "given" if p["status"] == "given" else "missing" for p in r["base_policies"])
            name = r["label"] if r["label"] == r["task"] else f"{r['label']}: {r['task']}"
            lines.append(f"| {name} | {train} | " + " | ".join(entry_text(r["cells"][c]) for c in cols) + " |")
        avg = t["averages"].get(group, {})
        if avg:
            lines += ["", "Average: " + ", ".join(
                f"{COLUMN_TITLES[c]} {a['pc_success']:.1f}% [{a['ci95'][0]:.0f}, {a['ci95'][1]:.0f}]"
                + (f" ({a['vs_base']['only']} / {a['vs_base']['only_base']}, p {a['vs_base']['p_value']:.2g})"
                   if "vs_base" in a else "") for c, a in avg.items())]
        lines.append("")
    p = t["swm_planner"]
    objective = f", objective {p['objective']}" if p["objective"] != "per subgoal spec" else ""
    settings = "".join(f"; {w}: " + ", ".join(f"{k}={v}" for k, v in s.items())
                       for w, s in p["settings"].items() if s)  # a planner without settings (select) shows none
    tests = "".join(f", {what} {p[key]}" for key, what in (("done_threshold", "subgoal done above"),
                                                           ("undo_threshold", "undone below"))
                    if p.get(key) is not None)
    lines += [f"SWM planner: {p['name']}, {p['proposals']} proposal(s){objective}{tests}{settings}",
        f"Cells: {', '.join(f'{n} {s}' for s, n in t['cells'].items())}; work time {t['work_s'] / 3600:.2f} h "
        f"({', '.join(f'{k} {v / 3600:.2f} h' for k, v in t['work_s_by_stage'].items())}; evaluation by column: "
        f"{', '.join(f'{k} {v / 3600:.2f} h' for k, v in t['work_s_by_column'].items())}).", ""]
    return "\n".join(lines)


def write_table(plan: Plan, markers: Markers) -> dict[str, Any]:
    t = table_json(plan, markers)
    write_json_atomic(plan.root / "table.json", t)
    with atomic_path(plan.root / "table.md") as tmp:
        tmp.write_text(table_markdown(t))
    return t
