"""Time SAQA generation: rows/s, wall time, on-disk size and peak memory.

    python benchmarks/bench_saqa.py /tmp/lt_data/expert /tmp/lt_data/random --out /tmp/saqa/bench
    python benchmarks/bench_saqa.py --synthetic 300 --steps 120 --out /tmp/saqa/bench_syn

``--synthetic N`` first writes an N-episode synthetic LangTable collection (states only matter;
frames are 8x8) so the generator can be timed at the target scale without a simulator.
"""

from __future__ import annotations

import argparse
import json
import resource
import sys
import time
from pathlib import Path

from swmctl.data.saqa.generate import SaqaOptions, make_saqa
from swmctl.data.saqa.splits import make_rule
from swmctl.data.saqa.synthetic import write_collection


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("collections", nargs="*", type=Path)
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--synthetic", type=int, default=0, help="write and use an N-episode synthetic collection")
    ap.add_argument("--steps", type=int, default=120)
    ap.add_argument("--horizons", type=int, default=4)
    ap.add_argument("--max-horizon", type=int, default=20)
    ap.add_argument("--balance", action="store_true")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    colls = list(args.collections)
    if args.synthetic:
        t = time.perf_counter()
        colls.append(write_collection(args.out.parent / f"{args.out.name}_synthetic_collection", "langtable",
                                      list(range(args.synthetic)), steps=args.steps))
        print(f"wrote synthetic collection ({args.synthetic} x {args.steps} steps) in {time.perf_counter() - t:.1f} s")
    if not colls:
        ap.error("give collection folders or --synthetic N")
    opts = SaqaOptions(horizons=args.horizons, max_horizon=args.max_horizon, seed=args.seed, balance=args.balance)
    rss0 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    rep = make_saqa(colls, args.out, opts, make_rule())
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    result = {"collections": [str(c) for c in colls], "episodes": rep.episodes, "rows": rep.rows,
              "wall_s": round(rep.wall_s, 2), "rows_per_s": round(rep.rows_per_s), "parquet_mb": round(rep.bytes / 1e6, 2),
              "bytes_per_row": round(rep.bytes / max(rep.rows, 1), 2),
              "peak_rss_mb_before": round(rss0 / 1024), "peak_rss_mb_after": round(rss / 1024),
              "balance": args.balance}
    print(json.dumps(result, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
