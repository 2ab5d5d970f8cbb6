"""Closed-loop evaluation of a planner (and/or base policy) over seeds, in parallel, resumable.

Each finished episode is written at once as ``episodes/seed_<s>.json`` (atomically), so an
interrupted evaluation re-run with the same settings skips what is done. ``eval_info.json`` holds
per-episode seeds and outcomes and the aggregate success rate with a 95% Wilson interval; the
first ``videos`` seeds are rendered to ``videos/seed_<s>.mp4``. An episode succeeds if the task
succeeds at any step (the env stops there).
"""

from __future__ import annotations

import json
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Callable

import numpy as np

from swmctl.errors import SwmctlError
from swmctl.evaluation.envs import check_task, make_eval_env, success_of
from swmctl.data.manifest import read_json
from swmctl.evaluation.fingerprints import check_and_record, checkpoint_digests, recorded_digests
from swmctl.evaluation.intervals import wilson_interval
from swmctl.evaluation.records import load_episode_records
from swmctl.planning.spec import check_done_threshold, check_objective
from swmctl.utils.io import atomic_path, write_json_atomic
from swmctl.utils.threads import choose_threads
from swmctl.utils.worker_pool import worker_pool

EPISODES = "episodes"
VIDEOS = "videos"
INFO = "eval_info.json"
CONFIG = "eval_config.json"
IDQL = "idql"  # the IDQL baseline is a planner name on the command line but a proposer in the agent


@dataclass(frozen=True)
class EvalConfig:
    """What is evaluated. ``planner=None`` runs the base policy alone.

    ``subgoal_policies`` (instead of ``policy``) gives one base policy per subgoal of the task (a
    multi-step task: each push's own policy); the world model's zero-horizon answers switch the
    subgoal and with it the policy that proposes, with or without a planner.
    """

    world: str
    task: str
    seeds: tuple[int, ...]
    model: str | None = None  # world-model checkpoint folder
    policy: str | None = None  # base-policy checkpoint folder (the proposer)
    planner: str | None = "mppi"
    planner_settings: dict[str, Any] = field(default_factory=dict)
    ood: bool = False
    horizon: int = 16
    subchunk: int = 8
    execute: int = 4
    proposals: int = 1
    max_steps: int | None = None
    subgoal_policies: tuple[str, ...] = ()
    # the planning value: "logprob" (sum of W log p(desired)) or "prob" (the paper's) for every
    # subgoal; None: each subgoal's spec (logprob unless it says objective: prob)
    objective: str | None = None
    # the completion test's threshold for every subgoal (None: each subgoal's spec, the paper's 0.9)
    done_threshold: float | None = None
    # once past a subgoal, go back to it when its done score falls below this (None: each spec's,
    # which is none for most: the agent never goes back)
    undo_threshold: float | None = None

    def identity(self) -> dict[str, Any]:
        """Everything but the seeds: a resumed run must match it."""
        d = asdict(self)
        d.pop("seeds")
        if not d["subgoal_policies"]:
            d.pop("subgoal_policies")  # evaluations written before the field existed still resume
        else:
            d["subgoal_policies"] = list(d["subgoal_policies"])
        if d["objective"] == "prob":
            d.pop("objective")  # evaluations written before the field existed planned with "prob"
        for key in ("done_threshold", "undo_threshold"):
            if d[key] is None:
                d.pop(key)  # as evaluations written before the field existed
        return d

    def check(self) -> None:
        if not self.seeds:
            raise SwmctlError("no seeds to evaluate")
        if self.planner not in (None, IDQL) and self.model is None:
            raise SwmctlError("planning needs a world model: pass --model RUN_DIR")
        if self.planner is None and self.policy is None and not self.subgoal_policies:
            raise SwmctlError("nothing to evaluate: pass --model with --planner, or --policy")
        if not 1 <= self.execute <= self.horizon:
            raise SwmctlError(f"--execute must be in [1, {self.horizon}], got {self.execute}")
        check_task(self.world, self.task, self.ood)
        check_objective(self.objective)
        if self.done_threshold is not None:
            check_done_threshold(self.done_threshold, "--done-threshold")
        if self.undo_threshold is not None:
            check_done_threshold(self.undo_threshold, "--undo-threshold")
            if not self._draws_at_reset():
                self.task_spec()  # it must lie below every completion threshold it applies to
        if self.subgoal_policies:
            self._check_subgoal_policies()

    def task_spec(self, info: dict[str, Any] | None = None) -> Any:
        """The task spec an episode plans with: the task's, with this config's thresholds."""
        from swmctl.planning.spec import load_task_spec

        spec = load_task_spec(self.world, self.task, info).with_done_threshold(self.done_threshold)
        return spec.with_undo_threshold(self.undo_threshold)

    def _draws_at_reset(self) -> bool:
        """A LangTable separate task without named avoid blocks: its spec needs the reset's info
        (one subgoal, which the undo threshold never touches)."""
        if self.world != "langtable":
            return False
        from swmctl.envs.langtable.tasks import parse_task

        return parse_task(self.task).random_avoid

    def _check_subgoal_policies(self) -> None:
        from swmctl.planning.spec import load_task_spec

        if self.policy is not None or self.planner == IDQL:
            raise SwmctlError("subgoal policies replace the one base policy (and do not go with idql)")
        if self.model is None:
            raise SwmctlError("switching base policies with the subgoals needs a world model (its zero-horizon "
                              "answers judge the subgoals): pass --model RUN_DIR")
        n = len(load_task_spec(self.world, self.task).subgoals)
        if len(self.subgoal_policies) != n:
            raise SwmctlError(f"{self.task} has {n} subgoal(s), got {len(self.subgoal_policies)} subgoal policies")


# -- worker side ----------------------------------------------------------------------------------
_STATE: dict[str, Any] = {}


def idql_proposer(policy: str, world: str, execute: int, settings: dict[str, Any]) -> Any:
    """The IDQL agent at ``policy`` as a proposer; its one setting is ``samples`` (N chunks per choice)."""
    from swmctl.policies.proposer import load_idql_proposer

    unknown = sorted(set(settings) - {"samples"})
    if unknown:
        raise SwmctlError(f"idql settings: unknown {', '.join(unknown)} (known: samples)")
    return load_idql_proposer(policy, world, execute, settings.get("samples"))


def build_agent(cfg: EvalConfig) -> Any:
    """The agent of ``cfg``: world model + planner, optionally with a base-policy proposer."""
    import torch

    from swmctl.planning.agent import PlanningAgent
    from swmctl.planning.base import get_planner

    model = proposer = planner = None
    if cfg.model is not None:
        from swmctl.model.swm import SemanticWorldModel

        model = SemanticWorldModel.load(cfg.model).freeze()
    if cfg.planner == IDQL:  # acts alone, no world model
        assert cfg.policy is not None
        proposer = idql_proposer(cfg.policy, cfg.world, cfg.execute, cfg.planner_settings)
    elif cfg.subgoal_policies:
        from swmctl.planning.agent import SubgoalProposers
        from swmctl.policies.proposer import load_proposer

        proposer = SubgoalProposers([load_proposer(p, cfg.world, cfg.horizon) for p in cfg.subgoal_policies])
    elif cfg.policy is not None:
        from swmctl.policies.proposer import load_proposer

        proposer = load_proposer(cfg.policy, cfg.world, cfg.horizon)
    if cfg.planner not in (None, IDQL):
        planner = get_planner(cfg.planner, **cfg.planner_settings)
    torch.manual_seed(0)
    # no spec yet: run_episode gives one per episode (separate tasks draw their avoid blocks at reset)
    return PlanningAgent(model, None, planner, cfg.horizon, cfg.subchunk, cfg.execute, proposer, cfg.proposals,
                         objective=cfg.objective)


def run_episode(cfg: EvalConfig, seed: int, env: Any, agent: Any, video: Path | None = None,
                frames_on_demand: bool = True) -> dict[str, Any]:
    """One closed-loop episode; returns its record (and writes its video if asked).

    ``frames_on_demand``: render only the frames the agent will read (the last
    ``agent.frames_needed`` of each chunk), where the env can skip its camera
    (``render_frames``) and no video is recorded. The episode is the same either way."""
    t0 = time.perf_counter()
    camera = env.unwrapped if hasattr(env.unwrapped, "render_frames") else None
    need = getattr(agent, "frames_needed", None)
    on_demand = frames_on_demand and camera is not None and need is not None and video is None
    if camera is not None:
        camera.render_frames = True
    frame, info = env.reset(seed=int(seed))
    agent.reset(cfg.task_spec(info), seed=int(seed))
    agent.observe(frame, info)
    frames = [frame] if video is not None else None
    success, steps, done = success_of(info), 0, success_of(info)
    # the env's own (privileged) subgoal progress at each of the agent's switches: a switch made
    # before the subgoal was truly done is a switching error of the world model's zero-horizon answers
    true_at_switch: list[int] = []
    true_done_steps: list[int] = []  # the step at which the env judged each subgoal done
    # the env's progress at each decision, the only frames the completion test reads: a subgoal done
    # only between two decisions (OGBench's "grasped" flickers for a step) was never before the test
    true_at_decision: list[int] = []
    to_go = ToGo.start(info)
    while not done:
        switches = len(agent.stats.subgoal_switches)
        true_at_decision.append(int(info.get("subgoal_index", 0)))
        chunk = agent.act(frame)
        true_at_switch += [int(info.get("subgoal_index", 0))] * (len(agent.stats.subgoal_switches) - switches)
        for j, action in enumerate(chunk):
            if on_demand:  # the frames of the next decision: the last `need` of the chunk
                camera.render_frames = j >= len(chunk) - need
            frame, _, terminated, truncated, info = env.step(action)
            steps += 1
            agent.observe(frame, info)
            if frames is not None:
                frames.append(frame)
            success = success or success_of(info)
            true_done_steps += [steps] * max(0, int(info.get("subgoal_index", 0)) - len(true_done_steps))
            to_go.update(info)
            if terminated or truncated:
                done = True
                break
    if camera is not None:
        camera.render_frames = True
    st = agent.stats
    rec = {"seed": int(seed), "success": bool(success), "steps": steps, "plans": st.plans,
           "plan_s": round(st.plan_seconds, 4), "decisions": st.decisions, "act_s": round(st.act_seconds, 4),
           "model_calls": st.model_calls,
           "mean_value_gain": float(np.mean(st.value_gain)) if st.value_gain else None,
           "subgoal_reached": agent.subgoal_index, "subgoal_switch_steps": st.subgoal_switches,
           "subgoal_switched_from": st.switched_from, "subgoal_revert_steps": st.subgoal_reverts,
           "wall_s": round(time.perf_counter() - t0, 3)}
    task_info = info.get("task")
    if "subgoal_index" in info and isinstance(task_info, dict) and len(task_info.get("subgoals", [])) > 1:
        # a multi-step task whose subgoals the env tracks (LangTable; OGBench stacking)
        # the subgoals the env saw done during the episode (len(subgoals) on success): LangTable's
        # progress only grows, OGBench's "grasped" can be undone by a drop
        rec["true_subgoals_done"] = max(int(info["subgoal_index"]), len(true_done_steps))
        rec["true_subgoal_at_switch"] = true_at_switch
        rec["true_subgoal_done_steps"] = true_done_steps
        rec["true_subgoal_at_decision"] = true_at_decision
    if to_go.tracked:
        rec["to_go_m"] = to_go.record()
    if frames is not None:
        write_video(video, frames)
        rec["video"] = str(video.name)
    return rec


@dataclass
class ToGo:
    """An episode's distance from the success test of the subgoal the env is on (``info``'s
    ``subgoal_to_go``, LangTable): at the start of that subgoal, its best and its final value.
    It tells a near miss (best within a centimetre) from a push that never came close."""

    tracked: bool
    subgoal: int = 0
    first: float = 0.0
    best: float = 0.0
    final: float = 0.0

    @classmethod
    def start(cls, info: dict[str, Any]) -> "ToGo":
        if "subgoal_to_go" not in info:
            return cls(False)
        d = float(info["subgoal_to_go"])
        return cls(True, int(info.get("subgoal_index", 0)), d, d, d)

    def update(self, info: dict[str, Any]) -> None:
        if not self.tracked:
            return
        d, i = float(info["subgoal_to_go"]), int(info.get("subgoal_index", 0))
        if i != self.subgoal:  # a new subgoal starts from where the last one left the scene
            self.subgoal, self.first, self.best = i, d, d
        self.best, self.final = min(self.best, d), d

    def record(self) -> dict[str, Any]:
        return {"subgoal": self.subgoal, "start": round(self.first, 4), "best": round(self.best, 4),
                "final": round(self.final, 4)}


def to_go_summary(records: list[dict[str, Any]], near: float = 0.01) -> dict[str, Any]:
    """Where the failed episodes ended: the median distance to go of their last subgoal at its
    best and at the end, how many came within ``near`` metres of success, and how many ended
    farther than they started (pushed the wrong way or knocked apart)."""
    failed = [r["to_go_m"] for r in records if not r["success"] and "to_go_m" in r]
    if not failed:
        return {}
    return {"failures": len(failed), "median_best_m": round(float(np.median([f["best"] for f in failed])), 4),
            "median_final_m": round(float(np.median([f["final"] for f in failed])), 4),
            "near_misses": sum(f["best"] <= near for f in failed),
            "ended_farther": sum(f["final"] > f["start"] for f in failed)}


def write_video(path: Path, frames: list[np.ndarray], fps: int = 10) -> None:
    """An mp4 of ``frames``, written atomically."""
    import imageio.v2 as imageio

    with atomic_path(path, suffix=".partial.mp4") as tmp:
        imageio.mimwrite(tmp, [np.asarray(f) for f in frames], fps=fps, macro_block_size=1)


def _worker_init(cfg_dict: dict[str, Any], threads: int) -> None:
    import torch

    torch.set_num_threads(threads)
    cfg = _from_dict(cfg_dict)
    _STATE["cfg"] = cfg
    _STATE["env"] = make_eval_env(cfg.world, cfg.task, cfg.ood, cfg.max_steps)
    _STATE["agent"] = build_agent(cfg)


def _worker_run(job: tuple[int, str | None]) -> dict[str, Any]:
    seed, video = job
    return run_episode(_STATE["cfg"], seed, _STATE["env"], _STATE["agent"], Path(video) if video else None)


def _from_dict(d: dict[str, Any]) -> EvalConfig:
    return EvalConfig(**{**d, "seeds": tuple(d["seeds"]), "subgoal_policies": tuple(d.get("subgoal_policies", ()))})


# -- parent side ----------------------------------------------------------------------------------
def subgoal_summary(records: list[dict[str, Any]]) -> dict[str, Any]:
    """For tasks of several subgoals: episodes that truly did the first one, the agent's subgoal
    switches, how many of them came before the env's own progress said the subgoal they left was
    done (premature), how many subgoals the env saw done but the agent never left (missed; of
    them, how many the env still judged done at one of the agent's decisions, the frames its
    completion test reads: the rest were done only between two decisions), the median steps from
    the env's completion to the agent's first switch on time, and (where the agent may go back,
    ``--undo-threshold``) its reverts."""
    rec = [r for r in records if "true_subgoal_at_switch" in r]
    if not rec:
        return {}

    def left(r: dict[str, Any]) -> list[int]:
        # the subgoal each switch left; records written before reverts existed switched in order
        return r.get("subgoal_switched_from") or list(range(len(r["true_subgoal_at_switch"])))

    switches = [(i, t) for r in rec for i, t in zip(left(r), r["true_subgoal_at_switch"])]
    out: dict[str, Any] = {"first_subgoal_done": sum(r["true_subgoals_done"] >= 1 for r in rec),
                           "subgoal_switches": len(switches), "premature_switches": sum(t <= i for i, t in switches)}
    if any(r.get("subgoal_revert_steps") for r in rec):
        out["subgoal_reverts"] = sum(len(r["subgoal_revert_steps"]) for r in rec)
    timed = [r for r in rec if "true_subgoal_done_steps" in r]  # records written before the field lack it
    if timed:
        delays, missed, missed_seen = [], 0, 0
        seen_all = all("true_subgoal_at_decision" in r for r in timed)  # a newer field still
        for r in timed:
            done_at, switched_at, true_at = r["true_subgoal_done_steps"], r["subgoal_switch_steps"], r["true_subgoal_at_switch"]
            gone = left(r)
            # a non-final subgoal the env saw done that the agent never left (on success the last
            # done subgoal is the final one: nothing to switch to)
            switchable = len(done_at) - int(bool(r["success"]))
            never_left = [i for i in range(switchable) if i not in gone]
            missed += len(never_left)
            if "true_subgoal_at_decision" in r:
                missed_seen += sum(1 for i in never_left if any(t > i for t in r["true_subgoal_at_decision"]))
            on_time: dict[int, int] = {}  # subgoal -> the first switch that left it once it was done
            for k, i in enumerate(gone):
                if true_at[k] > i and i < len(done_at):
                    on_time.setdefault(i, k)
            delays += [switched_at[k] - done_at[i] for i, k in on_time.items()]
        out["missed_switches"] = missed
        if seen_all:
            out["missed_at_a_decision"] = missed_seen
        out["median_switch_delay_steps"] = float(np.median(delays)) if delays else None
    return out


def summarize(cfg: EvalConfig, records: list[dict[str, Any]], eval_s: float) -> dict[str, Any]:
    n = len(records)
    k = sum(r["success"] for r in records)
    lo, hi = wilson_interval(k, n)
    plans = sum(r["plans"] for r in records)
    timed = [r for r in records if r.get("decisions")]  # records written before act_s existed lack it
    decisions = sum(r["decisions"] for r in timed)
    return {
        "config": {**cfg.identity(), "seeds": list(cfg.seeds)},
        "per_episode": sorted(records, key=lambda r: r["seed"]),
        "aggregated": {
            **subgoal_summary(records),
            **({"failures_to_go": t} if (t := to_go_summary(records)) else {}),
            "episodes": n, "successes": k, "pc_success": 100.0 * k / n if n else 0.0,
            "ci95": [round(100.0 * lo, 2), round(100.0 * hi, 2)], "interval": "wilson",
            # eval_s is this run's wall time (a resumed run did part of the work earlier);
            # eval_ep_s is the mean episode time over all episodes, so it survives resuming
            "eval_s": round(eval_s, 2), "eval_ep_s": round(sum(r["wall_s"] for r in records) / n, 3) if n else None,
            "plan_s_per_chunk": round(sum(r["plan_s"] for r in records) / plans, 4) if plans else None,
            # everything the agent does per chunk (proposals, completion test, plan): IDQL's whole cost
            "decide_s_per_chunk": round(sum(r["act_s"] for r in timed) / decisions, 4) if decisions else None,
        },
    }


def without_checkpoint_paths(identity: dict[str, Any]) -> dict[str, Any]:
    """An evaluation's settings with each checkpoint path replaced by whether one is given (or
    how many subgoal policies), for comparing two runs whose weights' fingerprints match."""
    d = dict(identity)
    for key in ("model", "policy"):
        d[key] = d.get(key) is not None
    if "subgoal_policies" in d:
        d["subgoal_policies"] = len(d["subgoal_policies"])
    settings = dict(d.get("planner_settings") or {})
    if "avd" in settings:
        settings["avd"] = settings["avd"] is not None
        d["planner_settings"] = settings
    return d


def _policy_roles(cfg: EvalConfig) -> dict[str, str]:
    """The base policies an evaluation names, by the role its fingerprints record them under."""
    return {"policy": cfg.policy} if cfg.policy else {f"policy_{i}": p for i, p in enumerate(cfg.subgoal_policies)}


def _adoptable(identity: dict[str, Any]) -> dict[str, Any]:
    """The settings two evaluations must share for one's episodes to stand for the other's: all
    but the checkpoint paths (their weights are compared instead) and where AVD strips are saved."""
    d = without_checkpoint_paths(identity)
    settings = dict(d.get("planner_settings") or {})
    settings.pop("strips_dir", None)  # an output folder, not a setting of the agent
    return {**d, "planner_settings": settings}


def adopt_episodes(cfg: EvalConfig, out: Path, sources: list[Path] | tuple[Path, ...]) -> tuple[int, float]:
    """Copy into ``out`` the finished episodes of ``cfg``'s seeds that evaluations ``sources`` ran
    with the same settings and the same weights (checked by their fingerprints, so another path to
    the same checkpoint is fine), so that ``evaluate(cfg, out)`` replays none of them. Seeds that
    ``out`` already holds are kept; returns how many episodes were copied and the seconds they
    took where they ran (their records' ``wall_s``). A source with other
    settings, other weights or no fingerprints stops with one line."""
    out = Path(out)
    policies = _policy_roles(cfg)
    digests = checkpoint_digests(cfg.model, policies, cfg.planner_settings.get("avd"))
    named = {**policies, "model": cfg.model, "avd": cfg.planner_settings.get("avd")}
    unread = sorted(role for role, path in named.items() if path and role not in digests)
    if unread:  # the paths are not compared: without the weights' fingerprints nothing is checked
        raise SwmctlError(f"--adopt: cannot read the {', '.join(unread)} checkpoint's weights to compare them")
    want = _adoptable(json.loads(json.dumps(cfg.identity())))
    have = set(load_episode_records(out / EPISODES))
    seeds = set(cfg.seeds)
    picked: dict[int, dict[str, Any]] = {}
    for src in map(Path, sources):
        if not (src / CONFIG).is_file():
            raise SwmctlError(f"--adopt {src}: no evaluation there ({CONFIG} missing)")
        if _adoptable(read_json(src / CONFIG, "evaluation settings")) != want:
            raise SwmctlError(f"--adopt {src}: that evaluation ran with other settings than this cell's")
        recorded = recorded_digests(src)
        if recorded != digests:
            raise SwmctlError(f"--adopt {src}: its checkpoints' fingerprints do not match this cell's "
                              f"(recorded: {', '.join(sorted(recorded)) or 'none'})")
        for seed, rec in load_episode_records(src / EPISODES).items():
            if seed in seeds and seed not in have:
                picked.setdefault(seed, rec)  # the first folder that has a seed gives it
    for seed, rec in sorted(picked.items()):
        write_json_atomic(out / EPISODES / f"seed_{seed}.json", rec)
    return len(picked), round(sum(r["wall_s"] for r in picked.values()), 2)


def evaluate(cfg: EvalConfig, out: Path, workers: int = 1, videos: int = 0,
             on_episode: Callable[[dict[str, Any], int, int], None] | None = None) -> dict[str, Any]:
    """Run (or resume) the evaluation of ``cfg`` into ``out``; returns the eval_info dict."""
    cfg.check()
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise SwmctlError(f"--out {out} is a file, not a folder")
    out.mkdir(parents=True, exist_ok=True)
    cfg_path = out / CONFIG
    digests = checkpoint_digests(cfg.model, _policy_roles(cfg), cfg.planner_settings.get("avd"))
    if cfg_path.exists():
        old = read_json(cfg_path, "evaluation settings")
        new = json.loads(json.dumps(cfg.identity()))
        if digests and set(recorded_digests(out)) == set(digests):
            # every checkpoint is known by its weights: the path that names it may differ
            # (relative or absolute, a copy), the weights may not (check_and_record below)
            old, new = without_checkpoint_paths(old), without_checkpoint_paths(new)
        if old != new:
            raise SwmctlError(f"{out} holds an evaluation with other settings; use another --out")
    check_and_record(out, digests)
    write_json_atomic(cfg_path, cfg.identity())
    done = {s: r for s, r in load_episode_records(out / EPISODES).items() if s in set(cfg.seeds)}
    video_seeds = set(list(cfg.seeds)[:max(0, videos)])
    jobs = [(s, str(out / VIDEOS / f"seed_{s}.mp4") if s in video_seeds else None)
            for s in cfg.seeds if s not in done]
    t0 = time.perf_counter()

    def finished(rec: dict[str, Any]) -> None:
        write_json_atomic(out / EPISODES / f"seed_{rec['seed']}.json", rec)
        done[rec["seed"]] = rec
        if on_episode is not None:
            on_episode(rec, len(done), len(cfg.seeds))

    workers = max(1, min(int(workers), len(jobs) or 1))
    # never more threads than asked for (OMP_NUM_THREADS): two torch thread pools fighting over
    # the same cores run many times slower than one thread each
    threads = choose_threads(workers=workers)
    if workers == 1:
        _worker_init(asdict(cfg), threads)
        for job in jobs:
            finished(_worker_run(job))
    else:
        # load everything once here first: a pool whose initializer fails respawns workers forever
        build_agent(cfg)
        with worker_pool(workers, initializer=_worker_init, initargs=(asdict(cfg), threads)) as pool:
            for rec in pool.imap_unordered(_worker_run, jobs):
                finished(rec)
    info = summarize(cfg, list(done.values()), time.perf_counter() - t0)
    write_json_atomic(out / INFO, info)
    return info
