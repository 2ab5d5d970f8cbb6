"""Why does V rank a LangTable push task's candidates the way it does? Term by term.

benchmarks/value_ranking.py says *whether* V orders candidate chunks like their true gain (how
much closer the chunk brings blocks a and b). This script says *which part* of the value fails,
on the same episodes and candidates (``--proposer policy`` samples of a base policy, or the
oracle with noise), after ``--skip`` trunk actions:

- corr(V, gain) and, per spec question and prefix, corr(log p of the desired answer, gain);
- corr(predicted gain, gain), where the predicted gain is how much closer the model's own
  predicted future positions of a and b are (``object_future`` of the "closer" question): is the
  dynamics wrong, or the answer head reading it?
- how far block a moves, corr(moved, gain) and corr(p("closer"), moved): does the model equate
  "the block was pushed" with "it got closer"? With the share of candidates that move block a
  more than 2 cm and the mean gain of those and of the rest.

Correlations are within one replan, averaged over the replans where both sides vary. The options
are value_ranking.py's (LangTable push tasks only; a JSON list, one report per task).

    python benchmarks/push_terms.py --model swmctl/pretrained/swm_langtable --tasks push_red_pentagon_to_blue_moon \\
        --policy runs/table/policies/push_red_pentagon_to_blue_moon --seeds 6000-6005 --skip 24
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import sys
from pathlib import Path
from typing import Any

import numpy as np
import torch

from swmctl.errors import SwmctlError
from swmctl.model.commands import resolve_checkpoint
from swmctl.model.swm import SemanticWorldModel
from swmctl.planning.spec import load_task_spec
from swmctl.planning.value import ValueFunction
from swmctl.utils.seeds import parse_seed_spec

MOVED_M = 0.02  # a candidate "moves block a" if its centre ends more than this from where it was


def _value_ranking() -> Any:
    """benchmarks/ is not a package: load the sibling script that owns the episodes."""
    name = "value_ranking_benchmark"
    if name not in sys.modules:
        spec = importlib.util.spec_from_file_location(name, Path(__file__).with_name("value_ranking.py"))
        mod = importlib.util.module_from_spec(spec)
        sys.modules[name] = mod
        spec.loader.exec_module(mod)
    return sys.modules[name]


def mean_corr(xs: list[np.ndarray], ys: list[np.ndarray]) -> float | None:
    """corr(x, y) within each replan, averaged over the replans where both vary."""
    cs = [float(np.corrcoef(x, y)[0, 1]) for x, y in zip(xs, ys) if x.std() > 1e-9 and y.std() > 1e-9]
    return float(np.mean(cs)) if cs else None


def predicted_gain(model: SemanticWorldModel, image: np.ndarray, cands: np.ndarray, question: str) -> np.ndarray:
    """(N,) how much closer the model's predicted positions of the question's two blocks get over the chunk."""
    with torch.no_grad():
        out, _ = model.forward_rows(image, torch.from_numpy(cands), [question], [cands.shape[1]])
    if "object_future" not in out:
        raise SwmctlError("--model: only the embedded world model predicts object positions")
    now, fut = out["object_now"].numpy(), out["object_future"].numpy()  # (N, roles + robot, 2): a, b, robot
    return np.linalg.norm(now[:, 0] - now[:, 1], axis=-1) - np.linalg.norm(fut[:, 0] - fut[:, 1], axis=-1)


def measure(model: SemanticWorldModel, task: str, seeds: list[int], args: argparse.Namespace) -> dict[str, Any]:
    VR = _value_ranking()
    spec = load_task_spec("langtable", task)
    subgoal = spec.subgoals[0]
    closer = next((q for q in subgoal.questions if "closer" in q), None)
    if closer is None:
        raise SwmctlError(f"{task}: its spec asks no 'closer' question")
    proposer = VR.load_base_policy("langtable", task, args)
    gen = torch.Generator().manual_seed(0)
    rec: dict[str, list[np.ndarray]] = {k: [] for k in ("v", "gain", "moved", "pred", "p")}
    prefixes: list[int] = []
    for seed in seeds:
        ep = VR.LangTableEpisode(task, seed, args, proposer, VR.candidate_kinds(args), gen)
        try:
            if not ep.skip(args.skip, args.execute):
                continue
            ia = ep.names.index(ep.a)
            for _ in range(args.replans):
                cands, states = ep.candidates()
                value = ValueFunction(model, ep.obs, subgoal, VR.HORIZON, objective=args.objective)
                with torch.no_grad():
                    rec["p"].append(value.desired_probs(torch.from_numpy(cands)).numpy())  # (N, prefixes, questions)
                    rec["v"].append(value(torch.from_numpy(cands)).numpy())
                prefixes = list(value.prefixes)
                rec["gain"].append(ep.gains(0, states))
                rec["moved"].append(np.array([np.linalg.norm(s["block_xy"][-1, ia] - s["block_xy"][0, ia])
                                              for s in states]))
                rec["pred"].append(predicted_gain(model, ep.obs, cands, closer))
                if not ep.run(args.execute, VR.trunk_chunk(args, ep, cands, rec["v"][-1])):
                    break
        finally:
            ep.close()
    if not rec["v"]:
        raise SwmctlError(f"{task}: no replans (every episode ended within --skip {args.skip})")
    qc = subgoal.questions.index(closer)
    terms: dict[str, float | None] = {}
    for qi, q in enumerate(subgoal.questions):
        for j, length in enumerate(prefixes):
            logp = [np.log(np.clip(p[:, j, qi], 1e-6, 1.0)) for p in rec["p"]]
            terms[f"{q} @ {length}"] = mean_corr(logp, rec["gain"])
    moved = np.concatenate(rec["moved"]) > MOVED_M
    gains = np.concatenate(rec["gain"])
    return {"task": task, "proposer": args.proposer, "skip": args.skip, "replans": len(rec["v"]),
            "corr_value_gain": mean_corr(rec["v"], rec["gain"]),
            "corr_log_p_desired_gain": terms,
            "corr_predicted_gain_gain": mean_corr(rec["pred"], rec["gain"]),
            "corr_moved_gain": mean_corr(rec["moved"], rec["gain"]),
            "corr_p_closer_moved": mean_corr([p[:, -1, qc] for p in rec["p"]], rec["moved"]),
            "share_moving_a": float(moved.mean()),
            "gain_when_moving_a_m": float(gains[moved].mean()) if moved.any() else None,
            "gain_otherwise_m": float(gains[~moved].mean()) if (~moved).any() else None}


def main() -> None:
    VR = _value_ranking()
    ap = VR.build_parser()  # the same episodes and candidates as value_ranking, so the same options
    ap.description = __doc__
    args = ap.parse_args()
    tasks = VR.check_args(args)  # one-line exits for bad tasks, counts and a missing policy
    if args.world != "langtable":
        raise SystemExit("--world: push_terms takes LangTable push tasks apart (langtable only)")
    try:
        torch.set_num_threads(args.threads)
        model = SemanticWorldModel.load(resolve_checkpoint(Path(args.model)))
        reports = [measure(model, task, parse_seed_spec(args.seeds), args) for task in tasks]
    except SwmctlError as e:
        print(f"error: {e}", file=sys.stderr)
        raise SystemExit(2) from None
    text = json.dumps(reports, indent=1)
    print(text)
    if args.out:
        from swmctl.utils.io import atomic_path

        with atomic_path(Path(args.out)) as tmp:
            tmp.write_text(text + "\n")


if __name__ == "__main__":
    main()
