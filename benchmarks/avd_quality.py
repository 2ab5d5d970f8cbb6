"""How good are AVD's predicted frames? Pixel quality, and what the world model reads from them.

For held-out SAQA rows whose horizon is the AVD chunk (16 actions) and whose family describes a
state (not a change since the start: those need the start frame, which a zero-horizon question
on one predicted frame does not see), this benchmark takes the recorded frame t, the recorded
actions t..t+15 and the recorded frame t+16, and reports:

- PSNR and SSIM (scikit-image, Wang et al. 2004) of AVD's prediction against the true frame at
  AVD's resolution, next to the "copy" baseline (frame t itself as the prediction: a model that
  ignores the actions scores this);
- PSNR on the moving pixels only (those where the true frame t+16 differs from frame t by more
  than 10 of 255 in a channel: where a block or the arm moved). The copy baseline is wrong there
  by construction, so this is where AVD must beat it to have learnt what the actions do;
- the world model's accuracy on those rows when asked at zero horizon about the true frame t+16,
  about AVD's predicted frame (upsampled to the camera size, as the AVD planner does), about frame
  t itself (what a model that ignores the actions would give), and, for reference, when asked
  about frame t with the actions (the SWM's own way of predicting).

    python benchmarks/avd_quality.py --avd runs/avd --model runs/lt --saqa data/saqa --frames 200

Prints a table; ``--json`` prints the numbers as JSON instead.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import torch


def ssim(a: np.ndarray, b: np.ndarray) -> float:
    """Mean SSIM over frames of two uint8 (N, h, w, 3) arrays (scikit-image, 7x7 window)."""
    from skimage.metrics import structural_similarity

    return float(np.mean([structural_similarity(x, y, channel_axis=-1, data_range=255) for x, y in zip(a, b)]))


def masked_psnr(a: np.ndarray, b: np.ndarray, mask: np.ndarray) -> float:
    """PSNR (dB) of uint8 (N, h, w, 3) frames over the pixels of ``mask`` (N, h, w), all frames pooled."""
    err = ((a.astype(np.float64) - b.astype(np.float64)) ** 2).mean(-1)[mask]
    if err.size == 0:
        return float("nan")
    return float(10 * np.log10(255.0 ** 2 / max(float(err.mean()), 1e-10)))


def moving_pixels(start: np.ndarray, after: np.ndarray, threshold: int = 10) -> np.ndarray:
    """(N, h, w) mask of the pixels where ``after`` differs from ``start`` by more than ``threshold``."""
    return (np.abs(after.astype(np.int16) - start.astype(np.int16)) > threshold).any(-1)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--avd", required=True, help="AVD run or checkpoint folder")
    ap.add_argument("--model", required=True, help="world-model run or checkpoint folder")
    ap.add_argument("--saqa", required=True, help="SAQA dataset whose test split is measured")
    ap.add_argument("--split", default="test", help="test | ood")
    ap.add_argument("--frames", type=int, default=200, help="start frames (each with its questions)")
    ap.add_argument("--questions", type=int, default=8, help="questions per start frame, at most")
    ap.add_argument("--ddim-steps", type=int, default=None,
                    help="DDIM steps per prediction (default: the checkpoint's num_inference_steps)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)

    from swmctl.avd.model import AVDModel, resolve_avd_checkpoint, to_uint8
    from swmctl.avd.train import psnr
    from swmctl.data.saqa import SaqaDataset
    from swmctl.model.batching import start_frame_keys
    from swmctl.errors import SwmctlError
    from swmctl.model.commands import resolve_checkpoint
    from swmctl.model.swm import SemanticWorldModel

    try:
        avd = AVDModel.load(resolve_avd_checkpoint(args.avd))
        if args.ddim_steps is not None:
            avd = AVDModel(avd.network, replace(avd.config, num_inference_steps=args.ddim_steps), avd.info)
        swm = SemanticWorldModel.load(resolve_checkpoint(args.model))
        ds = SaqaDataset(args.saqa, args.split)
    except SwmctlError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    if avd.config.world != swm.world:
        print(f"error: the AVD model is for {avd.config.world}, the world model for {swm.world}", file=sys.stderr)
        return 2
    chunk = avd.config.chunk
    relative = {n for n, f in ds.meta["families"].items() if f.get("relative")}
    fam = np.array(ds.family_names, dtype=object)[ds.family_codes]
    ok = (ds.branch_ids < 0) & (ds.horizons == chunk) & ~np.isin(fam, list(relative))
    rows = np.flatnonzero(ok)
    if len(rows) == 0:
        print(f"error: no {args.split} rows of horizon {chunk} about a state in {args.saqa}", file=sys.stderr)
        return 2
    key = start_frame_keys(ds)[rows]
    starts, inverse = np.unique(key, return_inverse=True)
    rng = np.random.default_rng(args.seed)
    picked = rng.choice(len(starts), size=min(args.frames, len(starts)), replace=False)
    gen = torch.Generator().manual_seed(args.seed)
    pred_s, true_s, copy_s = [], [], []
    labels, p_true, p_pred, p_act, p_copy, fams = [], [], [], [], [], []
    t0 = time.perf_counter()
    predict_s = 0.0
    for g in picked:
        members = rows[inverse == g][: args.questions]
        r0 = int(members[0])
        ep = ds.store(int(ds.collections[r0])).load(int(ds.seeds[r0]), with_branches=False)
        t = int(ds.starts[r0])
        frame, after = ep.rgb[t], ep.rgb[t + chunk]
        acts = np.asarray(ep.actions[t:t + chunk], np.float32)
        tp = time.perf_counter()
        x = avd.predict_unit(frame, acts[None], generator=gen)
        predict_s += time.perf_counter() - tp
        small = to_uint8(x)[0]
        pred_cam = avd.camera_frames(x)[0]  # upsampled as the AVD planner hands frames to the world model
        pred_s.append(small)
        true_s.append(avd.small_frames(after))
        copy_s.append(avd.small_frames(frame))
        qs = [str(ds.table["question"][int(r)].as_py()) for r in members]
        labels.extend(bool(ds.answers[int(r)]) for r in members)
        fams.extend(fam[int(r)] for r in members)
        p_true.extend(swm.prob_yes(after, None, qs))
        p_pred.extend(swm.prob_yes(pred_cam, None, qs))
        p_act.extend(swm.prob_yes(frame, acts, qs))
        p_copy.extend(swm.prob_yes(frame, None, qs))
    y = np.array(labels)

    def acc(p: list[float]) -> float:
        return float(((np.array(p) >= 0.5) == y).mean())

    pred, true, copy = np.stack(pred_s), np.stack(true_s), np.stack(copy_s)
    moving = moving_pixels(copy, true)
    out = {"frames": len(picked), "questions": int(len(y)), "chunk": chunk,
           "avd_resolution": list(avd.config.image_size),
           "psnr_avd": psnr(pred, true), "psnr_copy": psnr(copy, true),
           "ssim_avd": ssim(pred, true), "ssim_copy": ssim(copy, true),
           "moving_pixel_fraction": float(moving.mean()),
           "psnr_moving_avd": masked_psnr(pred, true, moving), "psnr_moving_copy": masked_psnr(copy, true, moving),
           "swm_accuracy_true_frame": acc(p_true), "swm_accuracy_avd_frame": acc(p_pred),
           "swm_accuracy_start_frame_with_actions": acc(p_act), "swm_accuracy_copy_frame": acc(p_copy),
           "yes_rate": float(y.mean()),
           "avd_seconds_per_prediction": predict_s / max(1, len(picked)),
           "families": {f: int(n) for f, n in zip(*np.unique(np.array(fams, dtype=object), return_counts=True))},
           "wall_s": time.perf_counter() - t0}
    if args.json:
        print(json.dumps(out, indent=2))
        return 0
    print(f"{out['frames']} start frames, {out['questions']} questions (horizon {chunk}, state families), "
          f"AVD at {out['avd_resolution'][0]}x{out['avd_resolution'][1]}")
    print(f"{'':28s}{'AVD':>10s}{'copy frame t':>14s}")
    print(f"{'PSNR (dB)':28s}{out['psnr_avd']:10.2f}{out['psnr_copy']:14.2f}")
    print(f"{'SSIM':28s}{out['ssim_avd']:10.3f}{out['ssim_copy']:14.3f}")
    print(f"{'PSNR of moving pixels (dB)':28s}{out['psnr_moving_avd']:10.2f}{out['psnr_moving_copy']:14.2f}"
          f"   ({100 * out['moving_pixel_fraction']:.1f}% of pixels)")
    print("world-model accuracy: true frame t+16 {:.3f} | AVD frame {:.3f} | frame t alone {:.3f} | "
          "frame t + actions {:.3f} (yes-rate {:.2f})".format(
              out["swm_accuracy_true_frame"], out["swm_accuracy_avd_frame"], out["swm_accuracy_copy_frame"],
              out["swm_accuracy_start_frame_with_actions"], out["yes_rate"]))
    print(f"AVD {out['avd_seconds_per_prediction']:.3f} s per predicted frame; {out['wall_s']:.0f} s in all")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
