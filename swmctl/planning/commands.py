"""Bodies of ``swmctl plan`` and ``swmctl eval``: validation, loading, printing."""

from __future__ import annotations

import json
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Sequence

import numpy as np
import yaml
from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn
from rich.table import Table

from swmctl.errors import SwmctlError
from swmctl.utils import validate
from swmctl.utils.io import atomic_path, yaml_load
from swmctl.utils.lock import FolderLock
from swmctl.utils.outdirs import check_out_file, check_out_folder
from swmctl.utils.threads import apply_threads
from swmctl.pretrained import default_world_model, world_of_task

console = Console()


def parse_settings(items: Sequence[str] | None) -> dict[str, Any]:
    """``key=value`` pairs (values read as YAML scalars: 8, 0.1, 1e-6, true) -> dict."""
    out: dict[str, Any] = {}
    for item in items or []:
        key, sep, raw = item.partition("=")
        if not sep or not key.strip():
            raise SwmctlError(f"--set expects key=value, got {item!r}")
        try:
            out[key.strip()] = yaml_load(raw)
        except yaml.YAMLError:
            raise SwmctlError(f"--set {item!r}: cannot read the value") from None
    return out


def planner_settings(name: str, world: str, overrides: dict[str, Any]) -> dict[str, Any]:
    """The planner's defaults for ``world`` (the paper's gradient settings differ per world) + overrides."""
    from swmctl.planning.gradient import defaults_for

    base = defaults_for(world) if name == "gradient" else {}
    return {**base, **overrides}


@dataclass(frozen=True)
class PlanRequest:
    """What ``swmctl plan`` was asked, as given (None: the default ``run_plan`` resolves)."""

    task: str | None
    image: Path | None
    model: Path | None = None
    planner: str = "mppi"
    proposal: Path | None = None  # (horizon, action_dim) .npy: gradient's start, MPPI's first candidate
    settings: Sequence[str] | None = None  # planner key=value
    out: Path = Path("plan.npy")
    subgoal: int = 1  # 1-based
    horizon: int = 16
    subchunk: int = 8
    seed: int = 0
    objective: str | None = None
    json_out: bool = False


def run_plan(req: PlanRequest) -> dict[str, Any]:
    """Check every input of ``req``, plan one chunk, write it atomically to ``req.out`` and print
    (or, with ``json_out``, print as JSON) the report it returns."""
    import torch

    from swmctl.model.commands import resolve_checkpoint
    from swmctl.model.inputs import check_action_bounds, load_actions, load_image
    from swmctl.model.swm import SemanticWorldModel
    from swmctl.planning.base import get_planner
    from swmctl.planning.spec import load_task_spec
    from swmctl.planning.spec import check_objective
    from swmctl.planning.value import ValueFunction

    model = req.model  # resolved below (the shipped default); the rest is read from req
    if req.task is None or req.image is None:
        raise SwmctlError("usage: swmctl plan --task TASK --image IMG.png [--model RUN_DIR] [--planner mppi|gradient]")
    check_chunk_options(req.horizon, req.subchunk)
    check_objective(req.objective)
    validate.count("--subgoal", req.subgoal)
    validate.seed("--seed", req.seed)
    check_out_file(req.out, ".npy", b"\x93NUMPY")
    img = load_image(req.image)
    prop = load_actions(req.proposal)
    overrides = parse_settings(req.settings)
    if model is None:
        model = shipped_default("world model", default_world_model(world_of_task(req.task)))
    ckpt = resolve_checkpoint(model)
    m = SemanticWorldModel.load(ckpt).freeze()
    spec = load_task_spec(m.world, req.task)
    if not 1 <= req.subgoal <= len(spec.subgoals):
        raise SwmctlError(f"--subgoal must be in 1..{len(spec.subgoals)} for {req.task}")
    if prop is not None and prop.shape != (req.horizon, m.action_stats.dim):
        raise SwmctlError(f"--proposal must have shape ({req.horizon}, {m.action_stats.dim}), got {prop.shape}")
    check_action_bounds(prop, m.action_stats.low, m.action_stats.high, req.proposal)
    apply_threads()
    pl = get_planner(req.planner, **planner_settings(req.planner, m.world, overrides))
    goal = spec.subgoals[req.subgoal - 1]
    value = ValueFunction(m, img, goal, req.horizon, req.subchunk, objective=req.objective)
    result = pl.plan(value, prop, torch.Generator().manual_seed(req.seed))
    with atomic_path(req.out, suffix=".partial.npy") as tmp:
        np.save(tmp, result.actions)
    with torch.no_grad():
        p_after = value.desired_probs(torch.from_numpy(result.actions)[None])[0, -1].numpy()
    report = {"task": req.task, "subgoal": goal.name, "planner": req.planner, "settings": pl.__dict__,
              "objective": value.objective,
              "value_before": result.value_before, "value_after": result.value, "value_max": value.max_value,
              "model_calls": result.model_calls, "seconds": round(result.seconds, 4), "actions_file": str(req.out),
              "actions": result.actions.tolist(),
              "p_desired_after_plan": {q: float(p) for q, p in zip(goal.questions, p_after)}}
    if req.json_out:
        print(json.dumps(report))
        return report
    console.print(spec.describe(), highlight=False)
    np.set_printoptions(precision=4, suppress=True)
    console.print(f"planned actions ({result.actions.shape[0]} x {result.actions.shape[1]}):\n{result.actions}",
                  highlight=False)
    before = "n/a (no proposal)" if result.value_before is None else f"{result.value_before:.4f}"
    console.print(f"{value.objective} value before {before}, after {result.value:.4f} (max {value.max_value:.2f}); "
                  f"{result.model_calls} batched model calls in {result.seconds:.3f} s; wrote {req.out}",
                  highlight=False)
    for q, p in zip(goal.questions, p_after):
        console.print(f"  p(desired) after all {req.horizon} actions = {p:.3f}  {q}", highlight=False)
    return report


AUTO_PLANNER = "auto"
# Best-of-8 base-policy samples refined by gradient ascent: the better of the two planners measured
# over a base policy (docs/base-policy.md: 30% against MPPI's 16% and the base's 28% on
# push_red_moon_to_blue_cube; 10% against 6% over the weaker base before it). With the world model
# fine-tuned on base-policy branches (the shipped one) it lifts the five push bases from 18.4% to
# 42.8% on average (docs/world-model.md), and with the paper's objective (default_objective) to 48.8%;
# the model shipped after it (the graded ranking loss) to 57.2%.
# The paper's setting is the same with 1 proposal.
DEFAULT_POLICY_PROPOSALS = 8
# The planner of ``--planner auto`` with a base policy, and its sample count, per world. OGBench:
# gradient ascent finds stacking chunks the world model overrates (20 iterations at the paper's lr
# 0.2: 0/50 on two rows where the bases alone succeed 7 and 3 times; 0/20 on held-out seeds with
# the fine-tuned model), while picking the best of the base's own samples keeps the plan among
# chunks the base would execute. Held-out seeds 7000-7049 (stack_blue_yellow, docs/base-policy.md):
# the base alone 8/50, the best of 8 12/50, the best of 16 18/50.
AUTO_WITH_POLICY = {"langtable": ("gradient", DEFAULT_POLICY_PROPOSALS), "ogbench": ("select", 16)}


# With one base policy proposing and gradient ascent refining, the paper's objective (sum of W p)
# beat the log one on the five push rows: 122/250 = 48.8% [42.7, 55.0] against 107/250 = 42.8%,
# same bases, seeds and model (55 episodes won by prob only, 40 by logprob only; exact McNemar p = 0.15).
# The log objective stays the default elsewhere: MPPI without a policy needs it (docs/planning.md).
POLICY_GRADIENT_OBJECTIVE = "prob"


def default_objective(planner: str | None, n_policies: int, objective: str | None,
                      spec_sets_objective: bool) -> str | None:
    """What an omitted ``--objective`` means: the paper's sum of W p when gradient ascent refines
    base-policy samples (one policy, or one per subgoal), unless the task spec chooses per subgoal;
    else None (each subgoal's spec, logprob unless it says otherwise). A given ``--objective``
    always wins."""
    if objective is None and planner == "gradient" and n_policies >= 1 and not spec_sets_objective:
        return POLICY_GRADIENT_OBJECTIVE
    return objective


def task_objective(world: str, task: str, planner: str | None, n_policies: int) -> str | None:
    """``default_objective`` for ``task`` when no --objective is given; the spec is read only
    when that default could apply."""
    if planner == "gradient" and n_policies >= 1:
        from swmctl.planning.spec import load_task_spec

        spec_sets = any(g.objective for g in load_task_spec(world, task).subgoals)
        return default_objective(planner, n_policies, None, spec_sets)
    return None


def default_planning(planner: str | None, proposals: int | None, n_policies: int,
                     world: str = "langtable") -> tuple[str | None, int]:
    """What ``--planner auto`` and an omitted ``--proposals`` mean: with a base policy proposing
    (one, or one per subgoal of a multi-step task, switched with the subgoal), the world's
    ``AUTO_WITH_POLICY`` planner over its samples (LangTable: gradient ascent from the best of 8;
    OGBench: the best of 16, unrefined); without one, MPPI and one proposal. A planner named
    without --proposals gets the world's count when it is the world's own, else 8."""
    auto_planner, auto_proposals = AUTO_WITH_POLICY.get(world, AUTO_WITH_POLICY["langtable"])
    if planner == AUTO_PLANNER:
        planner = auto_planner if n_policies >= 1 else "mppi"
    if proposals is None:
        if planner in ("gradient", "select") and n_policies >= 1:
            proposals = auto_proposals if planner == auto_planner else DEFAULT_POLICY_PROPOSALS
        else:
            proposals = 1
    return planner, proposals


@dataclass(frozen=True)
class EvalRequest:
    """What ``swmctl eval`` was asked, as given (None: the default ``run_eval`` resolves)."""

    task: str | None
    model: Path | None = None
    policy: Path | Sequence[Path] | None = None  # one base policy, or one per subgoal
    planner: str | None = AUTO_PLANNER
    seeds: str = "6000-6049"
    ood: bool = False
    out: Path | None = None
    workers: int = 1
    videos: int = 2
    settings: Sequence[str] | None = None  # planner key=value
    execute: int = 4
    horizon: int = 16
    subchunk: int = 8
    proposals: int | None = None
    max_steps: int | None = None
    objective: str | None = None
    done_threshold: float | None = None
    undo_threshold: float | None = None
    avd: Path | None = None
    progress: bool = True
    json_out: bool = False
    report: bool = True


def run_eval(req: EvalRequest) -> dict[str, Any]:
    """Resolve the defaults of ``req``, check every input, evaluate (resumable) and print the result."""
    # the inputs that get resolved below (defaults, shipped checkpoints); the rest are read from req
    model, policy, planner = req.model, req.policy, req.planner
    proposals, objective, out = req.proposals, req.objective, req.out
    from swmctl.evaluation.records import load_episode_records
    from swmctl.evaluation.runner import EPISODES, EvalConfig, evaluate
    from swmctl.model.commands import resolve_checkpoint
    from swmctl.utils.seeds import parse_seed_spec

    if req.task is None:
        raise SwmctlError("swmctl eval needs --task TASK")
    # --policy once: one base policy; once per subgoal of a multi-step task: switched with the subgoal
    policies = [] if policy is None else [policy] if isinstance(policy, (str, Path)) else list(policy)
    if len(policies) > 1 and planner == "idql":
        raise SwmctlError("--planner idql takes one --policy (an IDQL run), not one per subgoal")
    check_chunk_options(req.horizon, req.subchunk, req.execute)
    from swmctl.planning.spec import check_objective

    check_objective(objective)
    validate.optional(validate.count, "--proposals", proposals)
    validate.optional(validate.count, "--max-steps", req.max_steps)
    if planner in (None, "none") and req.settings:
        raise SwmctlError("--set applies to a planner, not to --planner none")
    seed_list = parse_seed_spec(req.seeds)
    # the first policy stands for all of them here: the world model comes from its world
    model, first = eval_defaults(req.task, model, policies[0] if policies else None, planner, ood=req.ood)
    auto = planner == AUTO_PLANNER
    n_policies = len(policies) or int(first is not None)
    planner, proposals = default_planning(planner, proposals, n_policies, world_of_task(req.task))
    chosen_note = None  # said once the inputs have checked out, so that an input error stays a single line
    if auto and n_policies:
        best_of = f" from the best of {proposals} base-policy samples" if proposals > 1 else ""
        chosen_note = f"planner: {planner}{best_of} (the default with a base policy; --planner / --proposals choose)"
    if proposals != 1 and first is None:
        raise SwmctlError("--proposals applies with --policy RUN_DIR (base-policy samples) only")
    if planner == "select" and (first is None or proposals < 2):
        raise SwmctlError("--planner select picks the best of a base policy's samples: give --policy RUN_DIR "
                          "and --proposals N >= 2 (default 16 in OGBench, 8 in LangTable)")
    ckpt = resolve_checkpoint(model) if model is not None else None
    from swmctl.policies.proposer import resolve_policy_checkpoint

    resolved = [resolve_policy_checkpoint(p) for p in (policies or ([first] if first is not None else []))]
    policy = resolved[0] if len(resolved) == 1 else None
    subgoal_policies = tuple(str(p) for p in resolved) if len(resolved) > 1 else ()
    world = _world_of(ckpt, resolved[0] if resolved else None)
    if objective is None:
        objective = task_objective(world, req.task, planner, n_policies)
        if objective is not None:
            note = f"objective: {objective} (the default for gradient over a base policy; --objective logprob chooses)"
            chosen_note = note if chosen_note is None else f"{chosen_note}\n{note}"
    name = None if planner in (None, "none") else planner
    out = Path(out) if out is not None else Path("eval") / f"{req.task}{'_ood' if req.ood else ''}_{name or 'policy'}"
    if req.avd is not None and name != "avd":
        raise SwmctlError("--avd goes with --planner avd")
    if name == "idql":  # the IDQL agent acts alone: its proposer picks the highest-Q chunk
        from swmctl.evaluation.runner import idql_proposer

        if policy is None:
            raise SwmctlError("--planner idql needs --policy IDQL_RUN ('swmctl train --kind idql')")
        chosen = parse_settings(req.settings)
        idql_proposer(str(policy), world, req.execute, chosen)  # validate before any worker starts
    elif name is not None and ckpt is None:
        raise SwmctlError("planning needs --model RUN_DIR (or --planner none with --policy)")
    chosen = chosen if name == "idql" else {}
    if name not in (None, "idql"):
        from swmctl.planning.base import get_planner

        chosen = planner_settings(name, world, parse_settings(req.settings))
        if name == "avd":
            from swmctl.planning.avd import eval_settings

            chosen = eval_settings(req.avd, chosen, out, world)
        get_planner(name, **chosen)  # validate before any worker starts
    cfg = EvalConfig(world=world, task=req.task, seeds=tuple(seed_list), model=str(ckpt) if ckpt else None,
                     policy=str(policy) if policy else None, subgoal_policies=subgoal_policies,
                     planner=name, planner_settings=chosen,
                     ood=req.ood, horizon=req.horizon, subchunk=req.subchunk, execute=req.execute, proposals=proposals,
                     max_steps=req.max_steps, objective=objective, done_threshold=req.done_threshold,
                     undo_threshold=req.undo_threshold)
    check_out_folder(out, "evaluation")
    cfg.check()
    bar = Progress(TextColumn("[bold]eval"), BarColumn(), MofNCompleteColumn(), TextColumn("{task.fields[info]}"),
                   TimeElapsedColumn(), TextColumn("ETA"), TimeRemainingColumn(), console=Console(stderr=True),
                   disable=not req.progress)
    succ = {"n": 0, "k": 0}
    t0 = time.perf_counter()
    with FolderLock(out), bar:  # the lock first: a refusal prints one line, no progress bar
        if chosen_note:
            bar.console.print(chosen_note, highlight=False, soft_wrap=True)  # one line per choice, unwrapped
        tid = bar.add_task("eval", total=len(seed_list), info="")

        def on_episode(rec: dict[str, Any], done: int, total: int) -> None:
            succ["n"] += 1
            succ["k"] += int(rec["success"])
            bar.update(tid, completed=done, info=f"success {succ['k']}/{succ['n']}  "
                       f"{(time.perf_counter() - t0) / succ['n']:.1f} s/episode")

        try:
            info = evaluate(cfg, out, workers=req.workers, videos=req.videos, on_episode=on_episode)
        except KeyboardInterrupt:  # Ctrl-C or `kill`: say what was kept (the CLI then exits 130)
            kept = len(set(load_episode_records(out / EPISODES)) & set(seed_list))
            bar.stop()
            console.print(f"interrupted: {kept} of {len(seed_list)} episodes kept in {out}; re-run the same command to resume",
                          highlight=False, soft_wrap=True)
            raise
    page = None
    if req.report:
        from swmctl.report import write_report

        page = write_report([out], out / "report.html")
    if req.json_out:
        print(json.dumps(info["aggregated"]))
    else:
        print_eval_table([info], title=f"eval -> {out}")
        if page is not None:
            console.print(f"report: {page}", highlight=False)
    return info


def shipped_default(what: str, path: Path) -> Path:
    """Say on stderr which shipped checkpoint stands in for an omitted option; return it."""
    Console(stderr=True).print(f"using the shipped {what} {path}", highlight=False, soft_wrap=True)
    return path


def eval_defaults(task: str, model: Path | None, policy: Path | None,
                  planner: str | None, ood: bool = False) -> tuple[Path | None, Path | None]:
    """The world model and base policy ``swmctl eval`` uses when --model / --policy are omitted.

    With neither given, the task's shipped base policy (if one is shipped) proposes and the
    world's shipped world model plans (see :func:`default_planning`) or, with --planner none,
    the policy acts alone. In the OOD scene (``ood``) the base trained there is preferred where one
    is shipped, else the task's own. A world model the planner needs comes from the policy's world,
    else the task's.
    """
    from swmctl.pretrained import policy_path

    needs_model = planner not in (None, "none", "idql")
    if model is None and policy is None:
        ood_policy = policy_path(task, ood=True) if ood and planner != "idql" else None
        shipped_policy = ood_policy or (policy_path(task) if planner != "idql" else None)
        label = f"{task} (trained in its OOD scene)" if ood_policy else task
        if shipped_policy is not None:
            policy = shipped_default(f"base policy of {label}", shipped_policy)
        elif not needs_model:
            raise SwmctlError(f"no base policy is shipped for {task}: pass --policy RUN_DIR, or plan with the "
                              "shipped world model (--planner mppi)")
    if model is None and needs_model:
        world = _world_of(None, policy) if policy is not None else world_of_task(task)
        model = shipped_default(f"{world} world model", default_world_model(world))
    return model, policy


def check_chunk_options(horizon: int, subchunk: int, execute: int | None = None) -> None:
    """--horizon >= 1, --subchunk in [1, horizon] and --execute in [1, horizon]."""
    validate.count("--horizon", horizon)
    validate.number("--subchunk", subchunk, lo=1, hi=horizon, integer=True)
    if execute is not None:
        validate.number("--execute", execute, lo=1, hi=horizon, integer=True)


def _world_of(ckpt: Path | None, policy: Path | None) -> str:
    from swmctl.envs import WORLD_MODULES

    for folder in (ckpt, policy):
        if folder is None:
            continue
        for name in ("swm.json", "config.json"):  # world model / base policy
            p = Path(folder) / name
            if p.is_file():
                try:
                    desc = json.loads(p.read_text())
                except (OSError, ValueError):
                    raise SwmctlError(f"cannot read {p}: not a JSON file") from None
                world = desc.get("world") if isinstance(desc, dict) else None
                if world:
                    if world not in WORLD_MODULES:
                        raise SwmctlError(f"{p}: field 'world' names an unknown world {world!r}; known: "
                                          f"{', '.join(sorted(WORLD_MODULES))}")
                    return str(world)
    if ckpt is None and policy is None:
        raise SwmctlError("pass --model RUN_DIR (world model) and/or --policy RUN_DIR (base policy)")
    raise SwmctlError("cannot tell the world (langtable / ogbench) of the given checkpoints")


def print_eval_table(infos: Sequence[dict[str, Any]], title: str = "eval") -> None:
    table = Table(title=title)
    # s/chunk: the planner's time; in all: everything the agent does per chunk (proposals included)
    for col in ("task", "ood", "agent", "success", "95% CI (Wilson)", "episodes", "s/chunk", "in all", "s/episode"):
        table.add_column(col)
    for info in infos:
        c, a = info["config"], info["aggregated"]
        with_policy = c["policy"] or c.get("subgoal_policies")
        agent = (c["planner"] or "policy") + (" + policy" if c["planner"] not in (None, "idql") and with_policy else "")
        lo, hi = a["ci95"]
        table.add_row(c["task"], "yes" if c["ood"] else "no", agent, f"{a['pc_success']:.1f}%",
                      f"[{lo:.1f}, {hi:.1f}]", str(a["episodes"]),
                      "-" if a["plan_s_per_chunk"] is None else f"{a['plan_s_per_chunk']:.3f}",
                      "-" if a.get("decide_s_per_chunk") is None else f"{a['decide_s_per_chunk']:.3f}",
                      "-" if a["eval_ep_s"] is None else f"{a['eval_ep_s']:.1f}")
    console.print(table)
    for info in infos:
        c, a = info["config"], info["aggregated"]
        lo, hi = a["ci95"]
        console.print(f"{c['task']}{' (ood)' if c['ood'] else ''}: success {a['successes']}/{a['episodes']} = "
                      f"{a['pc_success']:.1f}% (95% Wilson interval [{lo:.1f}, {hi:.1f}])", highlight=False, soft_wrap=True)
        if "subgoal_switches" in a:
            console.print(subgoal_line(a), highlight=False, soft_wrap=True)
        if f := a.get("failures_to_go"):
            console.print(f"  {f['failures']} failures: median distance to success {100 * f['median_final_m']:.1f} cm "
                          f"at the end, {100 * f['median_best_m']:.1f} cm at the closest; {f['near_misses']} came "
                          f"within 1 cm; {f['ended_farther']} ended farther than they started", highlight=False,
                          soft_wrap=True)


def subgoal_line(a: dict[str, Any]) -> str:
    """A multi-step evaluation's switching, in words (see evaluation.runner.subgoal_summary)."""
    line = (f"  subgoals: the first truly done in {a['first_subgoal_done']} episodes; {a['subgoal_switches']} "
            f"switches, {a['premature_switches']} premature")
    if "missed_switches" in a:
        delay = a["median_switch_delay_steps"]
        seen = f", {a['missed_at_a_decision']} of them done at a decision" if "missed_at_a_decision" in a else ""
        line += (f", {a['missed_switches']} missed (done, never left{seen}); median delay "
                 f"{'-' if delay is None else f'{delay:.0f}'} steps after the env's completion")
    if "subgoal_reverts" in a:
        line += f"; {a['subgoal_reverts']} reverts (a passed subgoal judged undone)"
    return line


def run_bench_speed(model: Path | None, world: str, task: str | None, repeats: int, json_out: bool,
                    avd: Path | None = None) -> dict[str, Any]:
    from swmctl.model.commands import resolve_checkpoint
    from swmctl.model.swm import SemanticWorldModel
    from swmctl.planning.bench import bench_speed, default_model

    if model is not None:
        m = SemanticWorldModel.load(resolve_checkpoint(model))
        world = m.world
    elif world not in ("langtable", "ogbench"):
        raise SwmctlError(f"unknown world {world!r}: choose langtable or ogbench")
    task = task or ("reach_blue_cube" if world == "langtable" else "reach_red")
    if model is None:
        m = default_model(world, task)
    avd_model = None
    if avd is not None:
        from swmctl.avd.model import AVDModel, resolve_avd_checkpoint

        avd_model = AVDModel.load(resolve_avd_checkpoint(avd))
    res = bench_speed(m, world, task, repeats=repeats, avd=avd_model)
    res["model"] = str(model) if model else "untrained default embedded model"
    res["parameters"] = sum(p.numel() for p in m.network.parameters())
    if json_out:
        print(json.dumps(res))
        return res
    table = Table(title=f"planning time per action chunk ({world}, {task}, horizon {res['horizon']}, "
                        f"sub-chunk {res['subchunk']}, {res['threads']} CPU threads, median of {repeats})")
    for col in ("planner", "settings", "model calls", "median s/chunk", "min", "max", "paper (GPU, 3B) s/chunk"):
        table.add_column(col)
    for name, r in res["planners"].items():
        table.add_row(name, ", ".join(f"{k}={v}" for k, v in r["settings"].items()), str(r["model_calls"]),
                      f"{r['median_s']:.3f}", f"{r['min_s']:.3f}", f"{r['max_s']:.3f}", f"{r['paper_gpu_s']:.2f}")
    console.print(table)
    sc = res["scoring"]
    console.print(f"scoring {sc['rows']} (candidate, prefix, question) rows: one batched call {sc['batched_s'] * 1e3:.1f} ms, "
                  f"one call per row {sc['naive_s'] * 1e3:.1f} ms -> {sc['speedup']:.1f}x faster batched "
                  f"(max |difference| {sc['max_abs_diff']:.1e}); model {res['parameters'] / 1e6:.2f} M parameters",
                  highlight=False)
    av = res["avd_iteration"]
    console.print(f"one AVD iteration ({av['candidates']} candidates): predicting the frames {av['predict_s']:.3f} s; "
                  f"the world model on them {av['value_batched_s']:.3f} s in one call, {av['value_per_frame_s']:.3f} s "
                  f"one frame per call -> {av['speedup']:.1f}x faster batched (max |difference| "
                  f"{av['max_abs_diff']:.1e})", highlight=False)
    return res
