"""How well does the world model's completion test tell when a subgoal is done (LangTable, OGBench)?

A multi-step agent moves to the next subgoal when the world model's zero-horizon answers about
the current frame pass the subgoal's completion test: every ``done: true`` question's p(desired
answer) above ``done_threshold`` (the paper's 0.9; ``swmctl eval --done-threshold`` overrides
it). Too high and the agent never moves on; too low and it moves on before the push is done.
This benchmark measures both on the scripted oracle's episodes, where the truth is known:

1. run the task oracle from each seed; every ``--every`` steps (from the reset frame on, and at
   the episode's last frame), ask the
   model each non-final subgoal's questions with no actions and take its done score (the least
   p(desired) over the done-test terms, :meth:`swmctl.planning.spec.Subgoal.done_score`);
2. the truth is the env's success test of that subgoal on the privileged state at that frame
   (LangTable: :func:`swmctl.envs.langtable.tasks.subgoal_done`, e.g. push: centres closer than
   7.5 cm; OGBench stacking: the env's ``subgoal_index``, i.e. the cube is grasped now, or stacked);
3. report, over all traced subgoals and per task: the frame-level ranking AUC of the score against the truth, the median
   score on done and not-done frames, and for each threshold the share of done / not-done frames
   that pass (true / false positives) and, per episode, whether the first passing frame comes
   before the subgoal is done (a premature switch), never while it is done (a missed switch), or
   at or after it (on time, with the delay in steps). ``best_threshold`` is the threshold of the
   grid with the most on-time episodes (the higher one on a tie).

Choose the threshold on seeds you do not evaluate on (the defaults: LangTable 100-111, OGBench
9100-9111), as docs/base-policy.md did for the multi-step rows. The OGBench oracle (OGBench's
Markov expert) grasps and places in every scene, so ``--ood`` (the new background) asks how the
test reads the same states in a scene the model has not seen:

    python benchmarks/completion_test.py --model swmctl/pretrained/swm_langtable --seeds 100-111
    python benchmarks/completion_test.py --model runs/lt --tasks push_red_pentagon_to_blue_moon_then_yellow_pentagon_to_red_moon \\
        --thresholds 0.3,0.5,0.7,0.9 --json
    MUJOCO_GL=egl python benchmarks/completion_test.py --world ogbench --model swmctl/pretrained/swm_ogbench [--ood]
"""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import dataclass, field
from typing import Any, Sequence

import numpy as np
import torch

from swmctl.envs.langtable.oracles import TaskOracle
from swmctl.envs.langtable.tasks import parse_task, subgoal_gap
from swmctl.errors import SwmctlError
from swmctl.evaluation.envs import check_task, make_eval_env
from swmctl.planning.agent import zero_horizon_p_yes
from swmctl.planning.spec import check_done_threshold, load_task_spec

STACK_TASKS = ("stack_blue_yellow", "stack_blue_green", "stack_yellow_red")  # the table's OGBench rows
STACK_OOD_TASKS = ("stack_red_green", "stack_blue_yellow")  # its OOD-background rows
DEFAULT_SEEDS = {"langtable": "100-111", "ogbench": "9100-9111"}  # never collected nor evaluated on
MULTISTEP_TASKS = (  # the policy-improvement table's multi-step rows MS1..MS4
    "push_red_pentagon_to_blue_moon_then_yellow_pentagon_to_red_moon",
    "push_yellow_star_to_blue_cube_then_yellow_pentagon_to_red_moon",
    "push_yellow_star_to_blue_cube_then_red_pentagon_to_blue_moon",
    "push_green_cube_to_blue_moon_then_yellow_pentagon_to_red_moon",
)
DEFAULT_THRESHOLDS = (0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9)


@dataclass
class SubgoalTrace:
    """One episode's frames for one subgoal: step, done score, whether the env judged the subgoal
    done, and (LangTable only) the success test's signed gap in metres, negative when it passes
    (:func:`swmctl.envs.langtable.tasks.subgoal_gap`)."""

    task: str
    seed: int
    subgoal: int
    steps: list[int] = field(default_factory=list)
    scores: list[float] = field(default_factory=list)
    truth: list[bool] = field(default_factory=list)
    gaps: list[float] = field(default_factory=list)


def ranking_auc(scores: np.ndarray, truth: np.ndarray) -> float | None:
    """P(score of a done frame > score of a not-done frame), ties counting half; None without both."""
    pos, neg = scores[truth], scores[~truth]
    if not len(pos) or not len(neg):
        return None
    greater = (pos[:, None] > neg[None, :]).mean()
    ties = (pos[:, None] == neg[None, :]).mean()
    return float(greater + 0.5 * ties)


def episode_outcome(trace: SubgoalTrace, threshold: float) -> tuple[str, int | None]:
    """("premature" | "missed" | "on_time" | "never_done", delay in steps when on time).

    The agent switches at the first frame whose score passes ``threshold``: before the first
    truly-done frame, or at a frame where the subgoal is not done, it is premature."""
    first_true = next((s for s, t in zip(trace.steps, trace.truth) if t), None)
    first_pass = next(((s, t) for s, sc, t in zip(trace.steps, trace.scores, trace.truth) if sc > threshold), None)
    if first_pass is not None and not first_pass[1]:
        return "premature", None
    if first_true is None:
        return "never_done", None
    if first_pass is None:
        return "missed", None
    return "on_time", first_pass[0] - first_true


# bins of the success test's gap (metres): a push passes at centres 7.5 cm apart, its questions ask
# "touching" (centres within 5 cm), so the done frames split into touching and not yet touching
GAP_BINS = ((-np.inf, -0.025, "done, gap < -2.5 cm"), (-0.025, 0.0, "done, gap -2.5..0 cm"),
            (0.0, 0.05, "not done, gap 0..5 cm"), (0.05, np.inf, "not done, gap > 5 cm"))


def summarise(traces: Sequence[SubgoalTrace], thresholds: Sequence[float]) -> dict[str, Any]:
    """Frame-level AUC and medians (overall and per gap bin), and per threshold the frame rates
    and episode outcomes."""
    scores = np.array([s for t in traces for s in t.scores], np.float64)
    truth = np.array([d for t in traces for d in t.truth], bool)
    out: dict[str, Any] = {
        "episodes": len(traces), "frames": int(len(scores)), "done_frames": int(truth.sum()),
        "auc": ranking_auc(scores, truth),
        "median_score_done": float(np.median(scores[truth])) if truth.any() else None,
        "median_score_not_done": float(np.median(scores[~truth])) if (~truth).any() else None,
        "thresholds": {},
    }
    if traces and all(len(t.gaps) == len(t.steps) for t in traces):  # LangTable: where the done frames lie
        gaps = np.array([g for t in traces for g in t.gaps], np.float64)
        out["by_gap"] = {name: {"frames": int(m.sum()), "median_score": float(np.median(scores[m])) if m.any() else None}
                         for lo, hi, name in GAP_BINS for m in [(gaps >= lo) & (gaps < hi)]}
    for thr in thresholds:
        passed = scores > thr
        outcomes = [episode_outcome(t, thr) for t in traces]
        delays = [d for o, d in outcomes if o == "on_time"]
        counts = {k: sum(o == k for o, _ in outcomes) for k in ("on_time", "premature", "missed", "never_done")}
        out["thresholds"][f"{thr:g}"] = {
            "true_positive_rate": float(passed[truth].mean()) if truth.any() else None,
            "false_positive_rate": float(passed[~truth].mean()) if (~truth).any() else None,
            **counts, "median_delay_steps": float(np.median(delays)) if delays else None,
        }
    rows = out["thresholds"]
    out["best_threshold"] = float(max(rows, key=lambda k: (rows[k]["on_time"], float(k))))
    return out


def trace_episode(model: Any, task: str, seed: int, every: int, max_steps: int | None,
                  world: str = "langtable", ood: bool = False) -> list[SubgoalTrace]:
    """Run the oracle of ``task`` from ``seed`` and trace every non-final subgoal's completion test."""
    if world == "ogbench":
        return trace_cube_episode(model, task, seed, every, max_steps, ood)
    env = make_eval_env("langtable", task, ood=ood, max_steps=max_steps)
    try:
        frame, info = env.reset(seed=seed)
        spec = load_task_spec("langtable", task, info)
        goals = parse_task(task).subgoals
        names = tuple(info["block_names"])
        traces = [SubgoalTrace(task, seed, i) for i in range(len(spec.subgoals) - 1)]
        oracle = TaskOracle()
        oracle.reset(info, np.random.default_rng(seed))
        step, done = 0, False
        while True:
            if step % every == 0 or done:
                with torch.no_grad():
                    features = model.encode_image(frame)
                for tr in traces:  # the agent's own completion test (PlanningAgent._update_subgoal)
                    g = spec.subgoals[tr.subgoal]
                    tr.steps.append(step)
                    tr.scores.append(g.done_score(zero_horizon_p_yes(model, g.questions, features)))
                    tr.gaps.append(subgoal_gap(goals[tr.subgoal], names, np.asarray(info["peg_xy"]),
                                               np.asarray(info["block_xy"])))
                    tr.truth.append(tr.gaps[-1] < 0)
            if done:
                return traces
            frame, _, terminated, truncated, info = env.step(oracle.act(info))
            step += 1
            done = bool(terminated or truncated)
    finally:
        env.close()


def trace_cube_episode(model: Any, task: str, seed: int, every: int, max_steps: int | None,
                       ood: bool) -> list[SubgoalTrace]:
    """OGBench: run OGBench's Markov expert on ``task`` from ``seed``; the truth of subgoal i at a
    frame is the env's privileged progress (``info["subgoal_index"] > i``: grasped now, or stacked)."""
    from swmctl.envs.ogbench_cube.oracles import ExpertPolicy
    from swmctl.envs.ogbench_cube.tasks import parse_task as parse_cube_task

    env = make_eval_env("ogbench", task, ood=ood, max_steps=max_steps)
    try:
        np.random.seed(seed)  # OGBench's oracles draw from the global RNG, as the collector seeds it
        frame, info = env.reset(seed=seed)
        spec = load_task_spec("ogbench", task, info)
        traces = [SubgoalTrace(task, seed, i) for i in range(len(spec.subgoals) - 1)]
        expert = ExpertPolicy(parse_cube_task(task))
        expert.reset(env.sim, *env.sim_reading)
        step, done = 0, False
        while True:
            if step % every == 0 or done:
                with torch.no_grad():
                    features = model.encode_image(frame)
                for tr in traces:
                    g = spec.subgoals[tr.subgoal]
                    tr.steps.append(step)
                    tr.scores.append(g.done_score(zero_horizon_p_yes(model, g.questions, features)))
                    tr.truth.append(int(info.get("subgoal_index", 0)) > tr.subgoal)
            if done:
                return traces
            frame, _, terminated, truncated, info = env.step(expert.act(env.sim, *env.sim_reading))
            step += 1
            done = bool(terminated or truncated)
    finally:
        env.close()


def parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--model", required=True, help="world-model run folder (of --world)")
    ap.add_argument("--world", choices=("langtable", "ogbench"), default="langtable")
    ap.add_argument("--ood", action="store_true",
                    help="the world's OOD scene (OGBench: the new background; LangTable: the OOD block set)")
    ap.add_argument("--tasks", default=None,
                    help="comma-separated tasks with two or more subgoals (default: the table's rows: "
                         "LangTable MS1..MS4; OGBench the three stacking rows, with --ood its two OOD rows)")
    ap.add_argument("--seeds", default=None,
                    help="oracle episodes per task, not evaluation seeds (default: LangTable 100-111, OGBench 9100-9111)")
    ap.add_argument("--every", type=int, default=4, help="steps between traced frames (the agent replans every 4)")
    ap.add_argument("--thresholds", default=",".join(f"{t:g}" for t in DEFAULT_THRESHOLDS))
    ap.add_argument("--max-steps", type=int, default=None, help="episode length (default: the world's)")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--json", action="store_true", help="print the report as JSON")
    return ap


def default_tasks(world: str, ood: bool) -> tuple[str, ...]:
    """The policy-improvement table's rows with a completion test in ``world`` (and scene)."""
    if world == "ogbench":
        return STACK_OOD_TASKS if ood else STACK_TASKS
    if ood:
        raise SwmctlError("the table has no multi-step LangTable rows in the OOD block set: give --tasks")
    return MULTISTEP_TASKS


def parse_thresholds(text: str) -> list[float]:
    try:
        values = [float(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise SwmctlError(f"--thresholds {text!r}: give comma-separated numbers in (0, 1)") from None
    if not values:
        raise SwmctlError(f"--thresholds {text!r}: give comma-separated numbers in (0, 1)")
    return sorted({check_done_threshold(v, "--thresholds") for v in values})


def run(args: argparse.Namespace) -> dict[str, Any]:
    from swmctl.model.commands import resolve_checkpoint
    from swmctl.model.swm import SemanticWorldModel
    from swmctl.utils.seeds import parse_seed_spec

    torch.set_num_threads(args.threads)
    thresholds = parse_thresholds(args.thresholds)
    if args.every < 1:
        raise SwmctlError("--every must be at least 1")
    seeds_text = args.seeds or DEFAULT_SEEDS[args.world]
    seeds = parse_seed_spec(seeds_text)
    tasks = [t.strip() for t in args.tasks.split(",") if t.strip()] if args.tasks else list(default_tasks(args.world, args.ood))
    for t in tasks:
        check_task(args.world, t, args.ood)
        if len(load_task_spec(args.world, t).subgoals) < 2:
            raise SwmctlError(f"{t}: one subgoal, no completion test to switch on (give a multi-step task)")
    model = SemanticWorldModel.load(resolve_checkpoint(args.model))
    if model.world != args.world:
        raise SwmctlError(f"{args.model} is a {model.world} model; --world is {args.world}")
    traces = [tr for t in tasks for s in seeds
              for tr in trace_episode(model, t, s, args.every, args.max_steps, args.world, args.ood)]
    report = {"model": str(args.model), "world": args.world, "ood": bool(args.ood), "seeds": seeds_text, "every": args.every,
              "all": summarise(traces, thresholds),
              "per_task": {t: summarise([tr for tr in traces if tr.task == t], thresholds) for t in tasks}}
    return report


def print_report(report: dict[str, Any]) -> None:
    a = report["all"]
    auc = "n/a" if a["auc"] is None else f"{a['auc']:.3f}"
    med = {k: "n/a" if a[k] is None else f"{a[k]:.3f}" for k in ("median_score_done", "median_score_not_done")}
    scene = f"{report.get('world', 'langtable')}{', OOD scene' if report.get('ood') else ''}"
    print(f"completion test of {report['model']} ({scene}) on the oracle's episodes (seeds {report['seeds']}, "
          f"every {report['every']} steps): {a['episodes']} episodes, {a['frames']} frames, "
          f"{a['done_frames']} done; AUC {auc}; median score done {med['median_score_done']}, "
          f"not done {med['median_score_not_done']}")
    for name, b in a.get("by_gap", {}).items():
        med = "n/a" if b["median_score"] is None else f"{b['median_score']:.3f}"
        print(f"  {name}: {b['frames']} frames, median score {med}")
    print(f"{'threshold':>9} {'TPR':>6} {'FPR':>6} {'on time':>8} {'premature':>9} {'missed':>7} {'delay':>6}")
    for thr, r in a["thresholds"].items():
        def pct(v: float | None) -> str:
            return "  n/a" if v is None else f"{v:6.3f}"
        delay = "  n/a" if r["median_delay_steps"] is None else f"{r['median_delay_steps']:6.1f}"
        print(f"{thr:>9} {pct(r['true_positive_rate'])} {pct(r['false_positive_rate'])} {r['on_time']:>8} "
              f"{r['premature']:>9} {r['missed']:>7} {delay}")
    print(f"best threshold (most on-time switches): {a['best_threshold']:g}")
    for task, t in report.get("per_task", {}).items():
        auc = "n/a" if t["auc"] is None else f"{t['auc']:.3f}"
        line = ", ".join(f"{thr}: {r['on_time']}/{r['premature']}/{r['missed']}" for thr, r in t["thresholds"].items())
        print(f"  {task}: AUC {auc}, best {t['best_threshold']:g}; on time/premature/missed by threshold {line}")


def main(argv: Sequence[str] | None = None) -> int:
    args = parser().parse_args(argv)
    try:
        report = run(args)
    except SwmctlError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    if args.json:
        print(json.dumps(report))
    else:
        print_report(report)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
