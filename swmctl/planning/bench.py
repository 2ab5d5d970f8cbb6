"""``swmctl bench-speed``: planning time per action chunk, and batched vs naive scoring.

Settings of the paper's timing table: horizon 16, sub-chunk 8; MPPI 8 iterations x 16 samples;
gradient 10 iterations on one candidate; AVD: MPPI 10 iterations x 16 samples, each candidate's
frame predicted by the AVD model and scored by the world model at zero horizon. Each timing is the median of ``repeats`` plans on a real
LangTable (or OGBench) frame, after one warm-up plan. The scoring comparison times the value of one
MPPI iteration (16 candidates x 2 prefixes x Q questions) as ONE batched model call against one
call per (candidate, prefix, question), side by side in the same process.
"""

from __future__ import annotations

import statistics
import time
from typing import Any

import numpy as np
import torch

from swmctl.errors import SwmctlError

PAPER_GPU_S = {"mppi": 4.48, "gradient": 1.56, "avd": 676.0}  # their GPU, PaliGemma 3B, seconds per chunk


def default_avd(world: str, horizon: int, **overrides: Any) -> Any:
    """An untrained AVD model of the default size for ``world`` (same compute as a trained one);
    ``overrides`` are :class:`AVDConfig` fields (``channels``, ``num_inference_steps``, ...)."""
    from swmctl.avd.config import IMAGE_SIZES, AVDConfig
    from swmctl.avd.model import AVDModel
    from swmctl.policies.config import world_spec

    spec = world_spec(world)
    torch.manual_seed(0)
    return AVDModel.build(AVDConfig(world=world, source_image_size=spec.source_image_size,
                                    image_size=IMAGE_SIZES[world], action_dim=spec.action_dim,
                                    action_low=spec.action_low, action_high=spec.action_high, chunk=horizon,
                                    **overrides))


def default_model(world: str, task: str) -> Any:
    """An untrained embedded world model of the default size (same compute as a trained one)."""
    from swmctl.data.saqa.templates import get_templates
    from swmctl.model.actions import ActionStats
    from swmctl.model.swm import SemanticWorldModel
    from swmctl.model.train import WORLD_IO
    from swmctl.planning.spec import load_task_spec, spec_questions

    io = WORLD_IO[world]
    words = [t.text for tpls in get_templates().values() for t in tpls] + list(spec_questions(load_task_spec(world, task)))
    stats = ActionStats.from_bounds(io["low"], io["high"], dim=io["dim"])
    torch.manual_seed(0)
    return SemanticWorldModel.build(words, stats, world, io["source_image_size"], image_size=io["image_size"])


def frame_of(world: str, task: str, seed: int = 6000) -> np.ndarray:
    from swmctl.evaluation.envs import make_eval_env

    env = make_eval_env(world, task)
    frame, _ = env.reset(seed=seed)
    env.close()
    return frame


def _median_time(fn, repeats: int) -> tuple[float, list[float]]:
    fn()  # warm-up (allocations, thread pools)
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times), times


def bench_speed(model: Any, world: str, task: str, repeats: int = 5, horizon: int = 16,
                subchunk: int = 8, avd: Any = None) -> dict[str, Any]:
    """Median seconds per planned chunk (MPPI, gradient, AVD: MPPI 10 x 16 on predicted frames)
    and the batched/naive scoring ratio. ``avd``: an AVDModel (default: untrained, default size)."""
    from swmctl.planning.base import get_planner
    from swmctl.planning.gradient import defaults_for
    from swmctl.planning.spec import load_task_spec
    from swmctl.planning.value import ValueFunction

    if repeats < 1:
        raise SwmctlError("--repeats must be >= 1")
    model.freeze()
    frame = frame_of(world, task)
    goal = load_task_spec(world, task).subgoals[0]
    value = ValueFunction(model, frame, goal, horizon, subchunk)
    gen = torch.Generator().manual_seed(0)
    out: dict[str, Any] = {"world": world, "task": task, "horizon": horizon, "subchunk": subchunk,
                           "questions": len(goal.questions), "prefixes": value.prefixes,
                           "threads": torch.get_num_threads(), "repeats": repeats, "planners": {}}
    settings = {"mppi": {"iterations": 8, "samples": 16}, "gradient": defaults_for(world),
                "avd": {"iterations": 10, "samples": 16}}
    proposal = np.zeros((horizon, value.action_dim), np.float32)
    avd = avd if avd is not None else default_avd(world, horizon)
    for name, kw in settings.items():
        extra = {"avd": avd} if name == "avd" else {}
        planner = get_planner(name, **kw, **extra)
        prop = proposal if name == "gradient" else None
        calls: list[int] = []

        def one_plan() -> None:
            # a fresh value per plan: the image encoding is part of the cost of a chunk
            v = ValueFunction(model, frame, goal, horizon, subchunk)
            calls.append(planner.plan(v, prop, gen).model_calls + 1)

        med, times = _median_time(one_plan, repeats)
        out["planners"][name] = {"settings": kw, "median_s": med, "min_s": min(times), "max_s": max(times),
                                 "model_calls": calls[-1], "paper_gpu_s": PAPER_GPU_S[name]}
    # batched vs naive scoring of one MPPI iteration's candidates
    cands = value.low + (value.high - value.low) * torch.rand((16, horizon, value.action_dim), generator=gen)
    feats = value.features
    questions = goal.questions

    def batched() -> None:
        with torch.no_grad():
            model.score(None, cands, questions, value.prefixes, image_features=feats)

    def naive() -> None:
        with torch.no_grad():
            for c in cands:
                for pre in value.prefixes:
                    for q in questions:
                        model.score(None, c[None], [q], [pre], image_features=feats)

    t_batched, _ = _median_time(batched, repeats)
    t_naive, _ = _median_time(naive, max(1, repeats // 2))
    with torch.no_grad():
        a = model.score(None, cands, questions, value.prefixes, image_features=feats)
        b = torch.stack([torch.stack([torch.cat([model.score(None, c[None], [q], [pre], image_features=feats)[0, 0]
                                                 for q in questions]) for pre in value.prefixes]) for c in cands])
    out["scoring"] = {"rows": int(a.numel()), "batched_s": t_batched, "naive_s": t_naive,
                      "naive_calls": int(a.numel()), "speedup": t_naive / t_batched,
                      "max_abs_diff": float((a - b).abs().max())}
    out["avd_iteration"] = _avd_iteration(model, avd, frame, goal, cands, repeats)
    return out


def _avd_iteration(model: Any, avd: Any, frame: np.ndarray, goal: Any, cands: torch.Tensor,
                   repeats: int) -> dict[str, Any]:
    """One AVD-MPPI iteration split in two: predicting the candidates' frames (one batched DDIM
    pass), and the world model's value of the predicted frames, as one batched call against one
    call per frame (side by side)."""
    from swmctl.planning.avd import AVDValue

    value = AVDValue(avd, model, frame, goal, cands.shape[1], seed=0)
    predict_s, _ = _median_time(lambda: value.predict(cands), repeats)
    frames = value.predict(cands)
    with torch.no_grad():
        batched_s, _ = _median_time(lambda: value.frame_values(frames), repeats)
        per_frame_s, _ = _median_time(lambda: [value.frame_value(f) for f in frames], max(1, repeats // 2))
        a = value.frame_values(frames)
        b = torch.tensor([value.frame_value(f) for f in frames])
    return {"candidates": int(len(cands)), "predict_s": predict_s, "value_batched_s": batched_s,
            "value_per_frame_s": per_frame_s, "speedup": per_frame_s / batched_s,
            "max_abs_diff": float((a - b).abs().max())}
