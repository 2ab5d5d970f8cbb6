"""Does the world model rank a planner's candidate chunks the way the simulator does?

Gradient planning and best-of-N selection only help if the planning value V orders candidate
action chunks like their true outcomes. This benchmark measures that on the states a policy
visits, for LangTable push tasks (``--world langtable``) and OGBench stacking (``--world ogbench``):

1. run the episode from each seed (the base policy's own chunks with ``--proposer policy``, the
   task oracle with ``--proposer oracle_noise``): ``--skip`` actions first, then a replan every
   ``--execute`` actions, ``--replans`` of them;
2. at every replan, make ``--candidates`` chunks: base-policy samples (``policy``), or the
   oracle's continuation and noisy copies of it (``oracle_noise``: a policy-like spread where no
   base policy is trained yet; the world's own branch kinds, so the noise is the roller's:
   LangTable std log-uniform in [0.002, 0.02], OGBench xi cycling through 0.03 / 0.1 / 0.3 with
   OGBench's noise shape); roll each one out from the current state in a synced shadow simulator
   (physics only: :mod:`swmctl.envs.langtable.branches`, :mod:`swmctl.envs.ogbench_cube.branches`)
   and score all of them with V of the subgoal being pursued (one batched model call);
   ``--follow pick`` executes V's pick instead (best-of-N closed loop), so that with ``--replans``
   covering the episode (e.g. 30 x 4 actions) the ranking is measured on the states such a
   planner visits, per window of trunk steps with ``--step-windows 0,16,48``;
3. report corr(V, true gain), how often V's pick beats the average candidate, the true gain of
   V's pick and of the average candidate; against the oracle value V* (the spec's value with the
   true answers: what a perfect world model gives), corr(V, V*) (the model against its own spec)
   and corr(V*, true gain) (the spec against the gain); and, per spec question, accuracy, mean
   p(yes) when the true answer is yes / no, and the within-replan ranking AUC among candidates. True answers come from the question's own SAQA family predicate
   (:func:`swmctl.data.saqa.questions.answer_question`) on the rolled-out states.

True gain: LangTable, how much closer the chunk brings the two blocks (:func:`push_gain`);
OGBench, progress on the current stacking subgoal (:func:`stack_gain`). The OGBench subgoal at a
replan is read from the privileged state there (:func:`stack_phase`: "put the a on the b" once
cube a is grasped or rests on b, "grasp the a" otherwise), not from the oracle, whose phase is not
exposed. Stacking episodes are long (200 steps, the expert grasps after 8-20 and stacks after
25-60), so ``--skip`` defaults to 8 there: the 4 default replans at steps 8, 12, 16 and 20 straddle
the grasp and measure both subgoals (``per_subgoal`` in the report counts them).

    python benchmarks/value_ranking.py --model runs/lt --tasks paper --proposer oracle_noise --seeds 6000-6005
    python benchmarks/value_ranking.py --model runs/lt --tasks push_green_cube_to_blue_moon \\
        --proposer policy --policy-root runs/improve/policies --seeds 6000-6005
    python benchmarks/value_ranking.py --world ogbench --model runs/og --tasks paper \\
        --proposer oracle_noise --seeds 6000-6005
"""

from __future__ import annotations

import argparse
import itertools
import json
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable, Mapping

import numpy as np
import torch

from swmctl.data.saqa.questions import answer_question, families_of, question_text
from swmctl.errors import SwmctlError
from swmctl.evaluation.envs import make_eval_env
from swmctl.model.commands import resolve_checkpoint
from swmctl.model.swm import SemanticWorldModel
from swmctl.planning.avd import AVDValue
from swmctl.planning.spec import Subgoal, TaskSpec, load_task_spec, spec_questions, task_families
from swmctl.planning.value import ValueFunction
from swmctl.utils.seeds import parse_seed_spec

HORIZON = 16  # actions per candidate chunk
PAPER_TASKS = {
    "langtable": ("push_green_cube_to_blue_moon", "push_red_moon_to_green_star", "push_red_pentagon_to_blue_moon",
                  "push_yellow_pentagon_to_red_moon", "push_yellow_star_to_blue_cube"),
    "ogbench": ("stack_blue_yellow", "stack_blue_green", "stack_yellow_red"),
}
DEFAULT_SKIP = {"langtable": 0, "ogbench": 8}
# LangTable's per-question report keys predate the family-keyed ones (OGBench: the family name).
LABEL_NAMES = {"blocks_closer": "closer", "block_touching_block": "touch"}
STACK_BONUS_M = 0.05  # what reaching a stacking milestone is worth, in metres of approach

States = Mapping[str, np.ndarray]


# -- true gains ------------------------------------------------------------------------------------
def pair_distance(xy: np.ndarray, names: list[str], a: str, b: str) -> np.ndarray:
    """Centre distance of blocks a and b in states ``xy`` (..., 8, 2)."""
    return np.linalg.norm(xy[..., names.index(a), :] - xy[..., names.index(b), :], axis=-1)


def push_gain(states: list[States], names: list[str], a: str, b: str) -> np.ndarray:
    """(N,) how much closer each chunk brings blocks a and b (m)."""
    d = pair_distance(np.stack([s["block_xy"] for s in states]), names, a, b)  # (N, H + 1)
    return d[:, 0] - d[:, -1]


def _at(states: States, t: int) -> dict[str, np.ndarray]:
    return {k: v[t] for k, v in states.items()}


def stack_phase(state: States, cube: int, base: int) -> int:
    """The stacking subgoal one privileged state is in: 1 ("put the a on the b") once cube a is
    grasped or already rests on b, else 0 ("grasp the a"); the spec's subgoal 1 is done exactly
    when its question, "grasped", is true."""
    from swmctl.envs.ogbench_cube.predicates import on_top

    return int(bool(state["grasped"][cube]) or on_top(state["cube_pos"], state["cube_touching"], cube, base))


def stack_potential(state: States, cube: int, base: int, phase: int) -> float:
    """How near one privileged state is to completing stacking subgoal ``phase`` (m, higher is nearer).

    Grasp: minus the pinch-to-cube-a distance, plus ``STACK_BONUS_M`` while a is grasped. Place:
    minus the horizontal distance of a from b, plus the bonus while a is held or rests on b, plus
    the bonus while it rests on b ("on top": the package's predicate). Horizontal, because the
    expert lifts the cube high above b before carrying it (a 3-D distance to the on-top pose would
    score that lift as regress) and the final descent is what the on-top bonus credits; the hold
    term makes dropping the cube anywhere but on b a loss. 5 cm is a cube side and more than the
    2 cm within which the expert closes the gripper, so grasping beats hovering at the cube, yet
    small beside the distances a 16-action chunk covers (up to 5 cm per action).
    """
    from swmctl.envs.ogbench_cube.predicates import on_top

    pos = np.asarray(state["cube_pos"], np.float64)
    grasped = bool(state["grasped"][cube])
    if phase == 0:
        reach = float(np.linalg.norm(np.asarray(state["gripper_pos"], np.float64) - pos[cube]))
        return -reach + STACK_BONUS_M * grasped
    placed = on_top(pos, state["cube_touching"], cube, base)
    carry = float(np.linalg.norm(pos[cube, :2] - pos[base, :2]))
    return -carry + STACK_BONUS_M * ((grasped or placed) + placed)


def stack_gain(states: list[States], cube: int, base: int, phase: int) -> np.ndarray:
    """(N,) progress of each chunk on stacking subgoal ``phase``: potential at its end minus at its start."""
    return np.array([stack_potential(_at(s, -1), cube, base, phase) - stack_potential(_at(s, 0), cube, base, phase)
                     for s in states])


# -- episodes: the trunk, its driver and the candidates' rollouts -------------------------------------
class Episode:
    """One seeded trunk episode: its env, what drives it (the task oracle, or the base policy's own
    chunks with a proposer) and the branch roller that rolls candidates out from its current state."""

    names: list[str]  # object names in the states' object order

    def __init__(self, env: Any, seed: int, proposer: Any | None, gen: torch.Generator) -> None:
        self.env, self.proposer, self.gen, self.t = env, proposer, gen, 0
        self.rng = np.random.default_rng([seed, 3])  # the branches' own stream
        self.obs, self.info = env.reset(seed=seed)
        if proposer is not None:
            proposer.reset()
            proposer.observe(self.obs, self.info)

    def propose(self, n: int) -> np.ndarray:
        return self.proposer.propose(n, self.gen)

    def oracle_action(self) -> np.ndarray:
        raise NotImplementedError

    def phase(self) -> int:
        """The index of the spec subgoal being pursued now."""
        return 0

    def candidates(self) -> tuple[np.ndarray, list[States]]:
        """The candidates' actions (N, H, A) float32 and rolled-out states (H + 1 entries each)."""
        raise NotImplementedError

    def gains(self, phase: int, states: list[States]) -> np.ndarray:
        raise NotImplementedError

    def close(self) -> None:
        self.env.close()

    def run(self, n: int, chunk: np.ndarray | None = None) -> bool:
        """``n`` trunk actions, those of ``chunk`` (the oracle's own when None); False once the episode ended."""
        for k in range(n):
            act = self.oracle_action() if chunk is None else chunk[k]
            self.obs, _, terminated, truncated, self.info = self.env.step(np.asarray(act, np.float32))
            self.t += 1
            if self.proposer is not None:
                self.proposer.observe(self.obs, self.info)
            if terminated or truncated:
                return False
        return True

    def skip(self, steps: int, execute: int) -> bool:
        """``steps`` trunk actions before the first replan (a base policy re-proposes every ``execute``)."""
        while steps > 0:
            n = min(steps, execute)
            if not self.run(n, None if self.proposer is None else self.propose(1)[0]):
                return False
            steps -= n
        return True


class LangTableEpisode(Episode):
    def __init__(self, task: str, seed: int, args: argparse.Namespace, proposer: Any | None,
                 kinds: list[str], gen: torch.Generator) -> None:
        from swmctl.envs.langtable.branches import BranchRoller
        from swmctl.envs.langtable.oracles import TaskOracle

        super().__init__(make_eval_env("langtable", task, args.ood), seed, proposer, gen)
        self.a, self.b = task[len("push_"):].split("_to_")
        self.names = list(self.info["block_names"])
        self.oracle = TaskOracle()
        self.oracle.reset(self.info, np.random.default_rng(seed))
        self.roller = BranchRoller(self.env, len(kinds), HORIZON, self.propose if proposer is not None else None, kinds)

    def oracle_action(self) -> np.ndarray:
        return self.oracle.act(self.info)

    def candidates(self) -> tuple[np.ndarray, list[States]]:
        acts, states, _, _ = self.roller.roll(self.t, self.oracle, self.info, self.rng)
        return np.stack(acts).astype(np.float32), states

    def gains(self, phase: int, states: list[States]) -> np.ndarray:
        return push_gain(states, self.names, self.a, self.b)

    def close(self) -> None:
        self.roller.close()
        super().close()


class OGBenchEpisode(Episode):
    """A stacking episode in :class:`~swmctl.envs.ogbench_cube.gym_env.CubeWorldEnv`; the oracle
    is the noiseless Markov expert, which reads the wrapped OGBench env's own (ob, info)."""

    def __init__(self, task: str, seed: int, args: argparse.Namespace, proposer: Any | None,
                 kinds: list[str], gen: torch.Generator) -> None:
        from swmctl.envs.ogbench_cube.branches import BranchRoller
        from swmctl.envs.ogbench_cube.oracles import ExpertPolicy
        from swmctl.envs.ogbench_cube.predicates import ContactModel
        from swmctl.envs.ogbench_cube.tasks import CUBE_NAMES, parse_task

        super().__init__(make_eval_env("ogbench", task, args.ood), seed, proposer, gen)
        self.task = parse_task(task)
        self.names = list(CUBE_NAMES)
        np.random.seed(seed)  # OGBench's oracles draw from the global RNG (the expert's final pose)
        self.expert = ExpertPolicy(self.task)
        self.expert.reset(self.env.sim, *self.env.sim_reading)
        self.roller = BranchRoller(self.env.sim, len(kinds), HORIZON, self.task, ContactModel(self.env.sim._model),
                                   kinds, self.propose if proposer is not None else None)

    def oracle_action(self) -> np.ndarray:
        return self.expert.act(self.env.sim, *self.env.sim_reading)

    def phase(self) -> int:
        return stack_phase(self.info["state"], self.task.cube, self.task.base)

    def candidates(self) -> tuple[np.ndarray, list[States]]:
        acts, states = self.roller.roll(self.t, self.expert, *self.env.sim_reading, self.rng)
        return np.stack(acts).astype(np.float32), states

    def gains(self, phase: int, states: list[States]) -> np.ndarray:
        return stack_gain(states, self.task.cube, self.task.base, phase)


EPISODES: dict[str, type[Episode]] = {"langtable": LangTableEpisode, "ogbench": OGBenchEpisode}


# -- what the replans measured ----------------------------------------------------------------------
def question_sources(world: str, task: str, spec: TaskSpec) -> dict[str, tuple[str, dict[str, str]]]:
    """Each spec question's SAQA family and slots, found by matching the canonical wording that the
    spec renders with the task's objects (so its truth is that family's own predicate)."""
    objects = [v for _, slots in task_families(world, task) for v in slots.values() if isinstance(v, str)]
    table: dict[str, tuple[str, dict[str, str]]] = {}
    for fam in families_of(world):
        if fam.vocab_slot() is not None:
            continue
        for combo in itertools.permutations(objects, len(fam.object_slots())):
            slots = dict(zip(fam.object_slots(), combo))
            table.setdefault(question_text(fam.name, slots), (fam.name, slots))
    missing = [q for q in spec_questions(spec) if q not in table]
    if missing:
        raise SwmctlError(f"{task}: no SAQA family of {world} asks {missing[0]!r}")
    return {q: table[q] for q in spec_questions(spec)}


@dataclass
class Tally:
    """One task's measurements: per replan the subgoal and each candidate's V, true gain and oracle
    value V* (below); per answer label (a family), p(yes) and the true answer of every candidate x
    prefix, and per replan the full-chunk (p(yes), answer) pairs for the within-replan AUC."""

    subgoals: list[str] = field(default_factory=list)  # the spec's subgoal names
    phases: list[int] = field(default_factory=list)
    values: list[np.ndarray] = field(default_factory=list)
    gains: list[np.ndarray] = field(default_factory=list)
    oracle_values: list[np.ndarray] = field(default_factory=list)
    steps: list[int] = field(default_factory=list)  # the trunk step of each replan
    successes: list[bool] = field(default_factory=list)  # per episode that ended within the replans
    answers: dict[str, tuple[list[float], list[bool]]] = field(default_factory=dict)
    replan_answers: dict[str, list[tuple[np.ndarray, np.ndarray]]] = field(default_factory=dict)
    seconds: float = 0.0

    def add_answers(self, subgoal: Subgoal, p_yes: np.ndarray, prefixes: list[int], states: list[States],
                    sources: Mapping[str, tuple[str, dict[str, str]]], names: list[str]) -> np.ndarray:
        """Record p(yes) (N, prefixes, questions) against each question's true answer after each
        prefix; return the true answers, (N, prefixes, questions) booleans."""
        truth = np.zeros(p_yes.shape, bool)
        for q, question in enumerate(subgoal.questions):
            family, slots = sources[question]
            label = LABEL_NAMES.get(family, family)
            ps, ys = self.answers.setdefault(label, ([], []))
            for n, st in enumerate(states):
                for j, length in enumerate(prefixes):
                    truth[n, j, q] = answer_question(family, slots, _at(st, 0), _at(st, length), names)
                    ps.append(float(p_yes[n, j, q]))
                    ys.append(bool(truth[n, j, q]))
            self.replan_answers.setdefault(label, []).append((p_yes[:, -1, q].copy(), truth[:, -1, q].copy()))
        return truth

    def ranking(self, keep: Iterable[int]) -> dict[str, Any]:
        """``ranking_summary`` of the replans ``keep`` (indices into the per-replan lists)."""
        keep = list(keep)
        return ranking_summary([self.values[k] for k in keep], [self.gains[k] for k in keep],
                               [self.oracle_values[k] for k in keep])


def oracle_value(subgoal: Subgoal, truth: np.ndarray) -> np.ndarray:
    """V* of each candidate: the paper's value (sum over prefixes and questions of W_q * p(desired))
    with the true answers for p, i.e. what a perfect world model gives. (N,) from (N, P, Q) truths."""
    return ((truth == subgoal.desired) * subgoal.weights).sum(axis=(1, 2)).astype(float)


def within_replan_auc(pairs: list[tuple[np.ndarray, np.ndarray]]) -> dict[str, float | None]:
    """The ranking AUC among one replan's candidates (the counterfactual-data issue's within-start
    AUC, on the planner's own candidates): over every (yes, no) pair of candidates of the same
    replan, how often the yes one gets the higher p(yes) (ties count half); pooled over replans."""
    wins = total = 0.0
    mixed = 0
    for p, y in pairs:
        pos, neg = p[y], p[~y]
        if not len(pos) or not len(neg):
            continue
        mixed += 1
        diff = pos[:, None] - neg[None, :]
        wins += float((diff > 0).sum() + 0.5 * (diff == 0).sum())
        total += diff.size
    return {"auc": wins / total if total else None, "mixed_replans": mixed, "pairs": int(total)}


def ranking_summary(values: list[np.ndarray], gains: list[np.ndarray],
                    oracle: list[np.ndarray] | None = None) -> dict[str, Any]:
    """corr(V, true gain) averaged over the replans where both vary, how often V's pick beats the
    average candidate, and the mean true gain of V's pick, of the average candidate and of the
    truly best one (the headroom of choosing among these candidates: a perfect ranker's gain),
    with the mean within-replan spread (std) of the true gain (how different the candidates are).

    With the oracle values V* (``oracle_value``), also: corr(V, V*), the world model's fidelity to
    its own spec on these candidates; corr(V*, true gain), whether the spec itself orders them like
    the gain does; how many replans have candidates with different V*; and the true gain of V*'s
    pick (ties share it): what best-of-N gains with a perfect world model."""
    n = len(values)
    v_var = [v.std() > 0 for v in values]
    g_var = [g.std() > 1e-6 for g in gains]
    picked = [float(g[v.argmax()]) for v, g in zip(values, gains)]
    average = [float(g.mean()) for g in gains]
    beats = [p > a + 1e-9 for p, a in zip(picked, average)]

    def mean(xs: list[float]) -> float | None:
        return float(np.mean(xs)) if xs else None

    def corr_over(a: list[np.ndarray], b: list[np.ndarray], keep: list[int]) -> float | None:
        return mean([float(np.corrcoef(a[k], b[k])[0, 1]) for k in keep])

    both = [k for k in range(n) if v_var[k] and g_var[k]]
    out = {"corr_value_true_gain": corr_over(values, gains, both), "value_pick_beats_average": mean(beats),
           "true_gain_of_value_pick_m": mean(picked), "true_gain_of_average_m": mean(average),
           "true_gain_of_best_m": mean([float(g.max()) for g in gains]),
           "true_gain_spread_m": mean([float(g.std()) for g in gains])}
    if oracle is not None:
        o_var = [o.std() > 1e-9 for o in oracle]
        out["oracle_value_varies"] = mean([float(x) for x in o_var])
        out["corr_value_oracle_value"] = corr_over(values, oracle, [k for k in range(n) if o_var[k] and v_var[k]])
        out["corr_oracle_value_true_gain"] = corr_over(oracle, gains, [k for k in range(n) if o_var[k] and g_var[k]])
        out["true_gain_of_oracle_pick_m"] = mean([float(g[o >= o.max() - 1e-9].mean()) for o, g in zip(oracle, gains)])
        # the ceiling of value_pick_beats_average: how often a perfect world model's pick beats the
        # average candidate, ties broken uniformly (a flat V* picks a random candidate)
        out["oracle_pick_beats_average"] = mean([float((g[o >= o.max() - 1e-9] > g.mean() + 1e-9).mean())
                                                 for o, g in zip(oracle, gains)])
        # where the spec cannot tell the candidates apart (no candidate makes an answer come true),
        # V's order is the model's graded guess below the thresholds: is that guess the gain's order?
        for name, want in (("varies", True), ("flat", False)):
            out[f"corr_value_true_gain_where_oracle_{name}"] = corr_over(values, gains,
                                                                         [k for k in both if o_var[k] == want])
    return out


def answer_summary(label: str, p: list[float], y: list[bool]) -> dict[str, float | None]:
    pp, yy = np.asarray(p), np.asarray(y, bool)
    return {f"{label}_yes_fraction": float(yy.mean()), f"{label}_accuracy": float(np.mean((pp > 0.5) == yy)),
            f"{label}_mean_p_when_yes": float(pp[yy].mean()) if yy.any() else None,
            f"{label}_mean_p_when_no": float(pp[~yy].mean()) if (~yy).any() else None}


def summarize(tally: Tally, task: str, args: argparse.Namespace) -> dict[str, Any]:
    """The task's report; ``skip`` where not 0 and, for tasks of several subgoals, the ranking per
    subgoal (``per_subgoal``), so LangTable push reports keep their keys."""
    out: dict[str, Any] = {"task": task, "proposer": args.proposer, "replans": len(tally.gains),
                           "candidates": args.candidates,
                           **tally.ranking(range(len(tally.values))),
                           "seconds": round(tally.seconds, 1)}
    if args.skip:
        out["skip"] = args.skip
    if args.follow != "proposal":
        out["follow"] = args.follow
    if tally.successes:  # episodes that ended (success, or the time limit) within the replans
        out["episodes_ended"] = len(tally.successes)
        out["episode_success"] = float(np.mean(tally.successes))
    edges = [*args.step_windows, None]
    if len(edges) > 2:  # the ranking per window of trunk steps: early approach vs pushing
        out["by_step"] = []
        for lo, hi in zip(edges[:-1], edges[1:]):
            keep = [k for k, t in enumerate(tally.steps) if t >= lo and (hi is None or t < hi)]
            ranking = tally.ranking(keep)
            out["by_step"].append({"steps": f"{lo}-{'' if hi is None else hi - 1}", "replans": len(keep), **ranking})
    if len(tally.subgoals) > 1:
        out["per_subgoal"] = []
        for i, name in enumerate(tally.subgoals):
            keep = [k for k, ph in enumerate(tally.phases) if ph == i]
            ranking = tally.ranking(keep)
            out["per_subgoal"].append({"subgoal": name, "replans": len(keep), **ranking})
    order = list(LABEL_NAMES.values())  # LangTable's historical order; the rest in spec order
    for label in sorted(tally.answers, key=lambda k: order.index(k) if k in order else len(order)):
        out.update(answer_summary(label, *tally.answers[label]))
        auc = within_replan_auc(tally.replan_answers[label])
        out[f"{label}_within_replan_auc"] = auc["auc"]
        out[f"{label}_mixed_replans"] = auc["mixed_replans"]
    return out


def candidate_kinds(args: argparse.Namespace) -> list[str]:
    """The branch kinds of one replan: base-policy samples, or the oracle and noisy copies of it."""
    if args.proposer == "policy":
        return ["policy"] * args.candidates
    return ["oracle"] + ["oracle_noise"] * (args.candidates - 1)


def load_base_policy(world: str, task: str, args: argparse.Namespace) -> Any | None:
    if args.proposer != "policy":
        return None
    from swmctl.policies.proposer import load_proposer

    root = Path(args.policy) if args.policy else Path(args.policy_root) / task
    return load_proposer(root, world, HORIZON)


def trunk_chunk(args: argparse.Namespace, ep: Episode, cands: np.ndarray, v: np.ndarray) -> np.ndarray | None:
    """What the trunk executes after a replan: V's pick with ``--follow pick`` (best-of-N closed
    loop), else the proposer's own chunk, or None for the closed-loop oracle."""
    if args.follow == "pick":
        return cands[int(np.argmax(v))]
    return cands[0] if ep.proposer is not None else None


def collect(model: SemanticWorldModel, world: str, task: str, seeds: list[int], args: argparse.Namespace) -> Tally:
    """Run the seeds' episodes of ``task`` and measure every replan (module docstring)."""
    spec = load_task_spec(world, task)
    sources = question_sources(world, task, spec)
    proposer = load_base_policy(world, task, args)
    kinds = candidate_kinds(args)
    avd = load_avd(args, world)
    gen = torch.Generator().manual_seed(0)
    tally = Tally(subgoals=[g.name for g in spec.subgoals])
    t0 = time.perf_counter()
    for seed in seeds:
        ep = EPISODES[world](task, seed, args, proposer, kinds, gen)
        try:
            if not ep.skip(args.skip, args.execute):
                continue
            for _ in range(args.replans):
                phase = ep.phase()
                subgoal = spec.subgoals[phase]
                cands, states = ep.candidates()
                value = ValueFunction(model, ep.obs, subgoal, HORIZON, objective=args.objective)
                with torch.no_grad():
                    p = value.desired_probs(torch.from_numpy(cands)).numpy()  # (N, prefixes, questions)
                    # V as the planner ranks (the objective's); with --avd, the AVD planner's V: the SWM
                    # on the predicted frames
                    rank = value if avd is None else AVDValue(avd, model, value.image, subgoal, HORIZON, seed,
                                                              objective=args.objective)
                    v = rank(torch.from_numpy(cands)).numpy()
                tally.phases.append(phase)
                tally.values.append(v)
                tally.gains.append(ep.gains(phase, states))
                tally.steps.append(ep.t)
                truth = tally.add_answers(subgoal, np.where(subgoal.desired, p, 1.0 - p), value.prefixes, states,
                                          sources, ep.names)
                tally.oracle_values.append(oracle_value(subgoal, truth))
                if not ep.run(args.execute, trunk_chunk(args, ep, cands, v)):
                    tally.successes.append(bool(ep.info.get("success", False)))  # the episode ran to its end
                    break
        finally:
            ep.close()
    tally.seconds = time.perf_counter() - t0
    return tally


def load_avd(args: argparse.Namespace, world: str) -> Any | None:
    """The ``--avd`` model (None without it), checked against the world and the horizon."""
    if not args.avd:
        return None
    from swmctl.avd.model import AVDModel, resolve_avd_checkpoint

    avd = AVDModel.load(resolve_avd_checkpoint(args.avd))
    if avd.config.world != world or avd.config.chunk != HORIZON:
        raise SwmctlError(f"--avd {args.avd} predicts {avd.config.world} frames after {avd.config.chunk} actions; "
                          f"this ranking needs {world} after {HORIZON}")
    return avd


def rank_task(model: SemanticWorldModel, world: str, task: str, seeds: list[int], args: argparse.Namespace) -> dict:
    return summarize(collect(model, world, task, seeds, args), task, args)


# -- command line -----------------------------------------------------------------------------------
def _windows(text: str) -> list[int]:
    try:
        edges = [int(x) for x in text.split(",") if x.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"--step-windows takes increasing integers from 0, got {text!r}") from None
    if not edges or edges[0] != 0 or any(b <= a for a, b in zip(edges, edges[1:])):
        raise argparse.ArgumentTypeError(f"--step-windows takes increasing integers from 0, got {text!r}")
    return edges


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--model", required=True)
    ap.add_argument("--world", choices=tuple(PAPER_TASKS), default="langtable")
    ap.add_argument("--tasks", default="paper", help="'paper' (langtable: the five push tasks; ogbench: the three "
                    "stacking tasks) or a comma list of push_A_to_B / stack_A_B")
    ap.add_argument("--proposer", choices=("policy", "oracle_noise"), default="policy")
    ap.add_argument("--policy", help="one base-policy run (with a single task)")
    ap.add_argument("--policy-root", help="folder of base-policy runs named after their tasks")
    ap.add_argument("--seeds", default="6000-6005")
    ap.add_argument("--ood", action="store_true")
    ap.add_argument("--candidates", type=int, default=8)
    ap.add_argument("--replans", type=int, default=4, help="replans per episode")
    ap.add_argument("--execute", type=int, default=4)
    ap.add_argument("--skip", type=int, help="trunk actions before the first replan (default: langtable 0, "
                    "ogbench 8, so that both stacking subgoals are measured)")
    ap.add_argument("--follow", choices=("proposal", "pick"), default="proposal",
                    help="what the trunk executes after each replan: the proposer's own chunk (the base "
                         "policy's first sample, or the closed-loop oracle), or V's pick among the candidates "
                         "(best-of-N closed loop: the ranking on the states such a planner visits)")
    ap.add_argument("--step-windows", type=_windows, default=[0],
                    help="comma list of trunk steps starting report windows, e.g. 0,16,48 (ranking per "
                         "window in by_step; with --replans large enough to reach them)")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--objective", choices=("logprob", "prob"), default=None,
                    help="the value ranked for every subgoal: sum of W log p(desired) or W p (the paper's); "
                         "default: each subgoal's spec, as the planners do")
    ap.add_argument("--avd", help="an AVD run: rank by the AVD planner's value (the world model's zero-horizon "
                    "answers on the frames it predicts) instead of the world model's own; the answer "
                    "statistics stay the world model's")
    ap.add_argument("--out", help="also write the JSON report here")
    return ap


def check_tasks(world: str, spec: str) -> tuple[str, ...]:
    """The task names of ``--tasks`` (canonical for OGBench); a one-line exit for any other kind of task."""
    if spec == "paper":
        return PAPER_TASKS[world]
    tasks = tuple(t.strip() for t in spec.split(","))
    if world == "langtable":
        for t in tasks:
            if not t.startswith("push_") or "_to_" not in t or "_then_" in t:
                raise SystemExit(f"--tasks: {t!r} is not a single LangTable push task, push_A_to_B")
        return tasks
    from swmctl.envs.ogbench_cube.tasks import parse_task

    out = []
    for t in tasks:
        try:
            parsed = parse_task(t)
        except SwmctlError as e:
            raise SystemExit(f"--tasks: {e}") from None
        if parsed.kind != "stack":
            raise SystemExit(f"--tasks: {t!r} is not an OGBench stacking task, stack_A_B")
        out.append(parsed.name)
    return tuple(out)


def check_args(args: argparse.Namespace) -> tuple[str, ...]:
    """Validate the options (one-line exits), fill ``--skip``'s default and return the tasks."""
    tasks = check_tasks(args.world, args.tasks)
    if args.proposer == "policy" and not (args.policy or args.policy_root):
        raise SystemExit("--proposer policy needs --policy RUN (one task) or --policy-root DIR")
    if args.skip is None:
        args.skip = DEFAULT_SKIP[args.world]
    if args.candidates < 2 or args.replans < 1 or args.execute < 1 or args.skip < 0:
        raise SystemExit("--candidates must be >= 2, --replans and --execute >= 1, --skip >= 0")
    return tasks


def main() -> None:
    args = build_parser().parse_args()
    tasks = check_args(args)
    torch.set_num_threads(args.threads)
    try:
        model = SemanticWorldModel.load(resolve_checkpoint(args.model))
        seeds = parse_seed_spec(args.seeds)
        per_task = [rank_task(model, args.world, t, seeds, args) for t in tasks]
    except SwmctlError as e:
        raise SystemExit(f"error: {e}") from None

    def task_mean(key: str) -> float | None:
        xs = [r[key] for r in per_task if r.get(key) is not None]
        return float(np.mean(xs)) if xs else None

    n = sum(r["replans"] for r in per_task)

    def replan_mean(key: str) -> float | None:  # pooled over all replans, not per task
        return sum(r[key] * r["replans"] for r in per_task if r["replans"]) / n if n else None

    report = {"model": str(args.model), "seeds": args.seeds, "objective": args.objective or "per subgoal spec", "tasks": per_task,
              "mean_corr_value_true_gain": task_mean("corr_value_true_gain"),
              "mean_corr_value_oracle_value": task_mean("corr_value_oracle_value"),
              "mean_corr_oracle_value_true_gain": task_mean("corr_oracle_value_true_gain"),
              "value_pick_beats_average": replan_mean("value_pick_beats_average"),
              "oracle_pick_beats_average": replan_mean("oracle_pick_beats_average")}
    text = json.dumps(report, indent=2)
    print(text)
    if args.out:
        from swmctl.utils.io import atomic_path

        with atomic_path(Path(args.out)) as tmp:  # a crash never leaves a torn report
            tmp.write_text(text + "\n")


if __name__ == "__main__":
    main()
