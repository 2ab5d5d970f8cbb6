"""Training throughput on a shared machine, before and after the thread choice of issue 14.

    python benchmarks/threads_under_load.py --saqa SAQA_DIR [--seconds 60] [--no-burner]

Starts one CPU-burning process (a busy Python loop, like another job on the machine), then trains
the default world model on ``SAQA_DIR`` for ``--seconds`` twice: with ``threads: N`` = one per core
(torch's default, what swmctl used before) and with swmctl's own choice (no ``threads``, no
OMP_NUM_THREADS: swmctl.utils.threads picks from the load). Prints samples/s of each run from its
log.jsonl.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def train(saqa: Path, out: Path, seconds: float, threads: int | None) -> tuple[float, str]:
    cfg = out.with_suffix(".yaml")
    cfg.write_text("eval_every: 1000000\neval_rows: 256\n" + (f"threads: {threads}\n" if threads else ""))
    env = {k: v for k, v in os.environ.items() if k not in ("OMP_NUM_THREADS", "MKL_NUM_THREADS")}
    env["PYTHONPATH"] = str(REPO)
    r = subprocess.run([sys.executable, "-m", "swmctl", "train", "--saqa", str(saqa), "--out", str(out), "--config",
                        str(cfg), "--max-minutes", str(seconds / 60)], capture_output=True, text=True, env=env)
    if r.returncode != 0:
        raise SystemExit(r.stderr[-2000:])
    rec = json.loads((out / "log.jsonl").read_text().splitlines()[-1])
    notes = " ".join(ln for ln in r.stderr.splitlines() if ln.startswith("note:"))
    return rec["samples_per_s"], notes


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--saqa", type=Path, required=True)
    ap.add_argument("--seconds", type=float, default=60)
    ap.add_argument("--no-burner", action="store_true")
    a = ap.parse_args()
    burner = None if a.no_burner else subprocess.Popen([sys.executable, "-c", "while True: pass"])
    cores = os.cpu_count() or 1
    try:
        with tempfile.TemporaryDirectory() as tmp:
            before, _ = train(a.saqa, Path(tmp) / "before", a.seconds, threads=cores)
            after, notes = train(a.saqa, Path(tmp) / "after", a.seconds, threads=None)
    finally:
        if burner is not None:
            burner.kill()
            burner.wait()
    load = os.getloadavg()[0]
    print(json.dumps({"cores": cores, "burner": burner is not None, "seconds": a.seconds,
                      "before_threads": cores, "before_samples_per_s": round(before, 1),
                      "after_samples_per_s": round(after, 1), "after_note": notes, "load1_at_end": load}))


if __name__ == "__main__":
    main()
