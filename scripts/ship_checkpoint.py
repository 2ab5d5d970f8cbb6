"""Copy a trained checkpoint into the package (swmctl/pretrained/NAME) with its model card.

The card is the checkpoint's own README.md plus what was measured: held-out accuracy and
ranking AUC from `swmctl train --eval-only --json` output, closed-loop success from eval
folders' eval_info.json, and free-form provenance lines (data, training time, command).

    python scripts/ship_checkpoint.py runs/lt/best swm_langtable --eval-only lt_eval.json \
        --eval eval/reach_blue_cube_mppi --note "data: ..." --note "training: 60 min on one CPU thread"
"""

from __future__ import annotations

import argparse
import json
import shutil
from pathlib import Path

from swmctl.evaluation.records import objective_label
from swmctl.policies.train import SPLIT, STATE
from swmctl.pretrained import PACKAGE_ROOT as ROOT
from swmctl.utils.io import atomic_dir

# what a last/ folder keeps only to resume training: never shipped (the trainer state is a pickle)
RESUME_ONLY = {STATE, SPLIT}


def accuracy_lines(path: Path) -> list[str]:
    rep = json.loads(path.read_text())
    lines = []
    for split, r in rep.items():
        if "accuracy" in r and "balanced_accuracy" in r:
            lines.append(f"held-out {split} accuracy {r['accuracy']:.3f} (balanced {r['balanced_accuracy']:.3f}, "
                         f"ECE {r['ece']:.3f}, {r['n']} rows)")
        elif "mean_auc" in r:
            lines.append(f"{split}: within-start ranking AUC {r['mean_auc']:.3f} (oracle/noisy-oracle pairs "
                         f"{r['mean_auc_fine']:.3f}) over {r['groups']} held-out branch question groups")
    return lines


def success_line(folder: Path) -> str:
    info = json.loads((folder / "eval_info.json").read_text())
    c, a = info["config"], info["aggregated"]
    agent = (c["planner"] or "policy alone") + (" + base policy" if c["planner"] and c["policy"] else "")
    if c["planner"] and c["policy"] and int(c.get("proposals") or 1) > 1:
        # gradient / select refine or pick the best proposal; MPPI and AVD start their sampling from them
        picks = c["planner"] in ("gradient", "select")
        agent += f" (best of {c['proposals']} proposals)" if picks else f" (from {c['proposals']} base proposals)"
    if c["planner"]:  # evaluations from before the objective existed planned on probabilities
        agent += f" (value {objective_label(c)})"
    if c.get("done_threshold") is not None:  # a completion test other than the task spec's own
        agent += f" (subgoal done above {c['done_threshold']})"
    lo, hi = a["ci95"]
    return (f"closed loop {c['task']}{' (ood)' if c['ood'] else ''}, {agent}: {a['successes']}/{a['episodes']} = "
            f"{a['pc_success']:.0f}% [{lo:.0f}, {hi:.0f}] (95% Wilson), seeds {min(c['seeds'])}-{max(c['seeds'])}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("checkpoint", type=Path, help="checkpoint folder (e.g. RUN/best)")
    ap.add_argument("name", help="swm_<world>, policy_<task> (policy_<task>_ood: its OOD scene's base) or avd_<world>")
    ap.add_argument("--eval-only", type=Path, action="append", default=[], help="swmctl train --eval-only --json output")
    ap.add_argument("--eval", type=Path, action="append", default=[], help="swmctl eval output folder")
    ap.add_argument("--note", action="append", default=[], help="a provenance line for the card")
    args = ap.parse_args()
    src = args.checkpoint
    if not (src / "config.json").is_file() or not (src / "model.safetensors").is_file():
        raise SystemExit(f"error: {src} is not a checkpoint folder (config.json + model.safetensors)")
    if not args.name.startswith(("swm_", "policy_", "avd_")):
        raise SystemExit("error: the name must be swm_<world>, policy_<task> or avd_<world>")
    card = (src / "README.md").read_text() if (src / "README.md").is_file() else f"# {args.name}\n"
    lines = list(args.note)
    for p in args.eval_only:
        lines += accuracy_lines(p)
    for folder in args.eval:
        lines.append(success_line(folder))
    with atomic_dir(ROOT / args.name) as tmp:
        for f in src.iterdir():
            if f.is_file() and f.name != "README.md" and f.name not in RESUME_ONLY:
                shutil.copy2(f, tmp / f.name)
        extra = "".join(f"- {line}\n" for line in lines)
        (tmp / "README.md").write_text(card.rstrip("\n") + "\n\n## Shipped as the default\n\n" + extra)
    size = sum(f.stat().st_size for f in (ROOT / args.name).iterdir())
    print(f"shipped {src} as {ROOT / args.name} ({size / 1e6:.2f} MB)")


if __name__ == "__main__":
    main()
