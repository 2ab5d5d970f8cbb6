"""How many torch CPU threads a training, evaluation or planning process uses.

torch's default is one thread per core. On a machine where another process is busy, those
threads keep waiting for each other while the other process holds a core: measured on 2 cores
with another CPU-bound job, ``swmctl train`` ran 71 samples/s with 2 threads and 505 with 1
(docs/reliability.md). So unless the user chose (``OMP_NUM_THREADS``, or ``threads:`` in a train
config), swmctl takes one thread per core that no other process is using, at least one, and says
so when that is fewer than the cores.
"""

from __future__ import annotations

import os
import sys


def busy_other_processes() -> float:
    """CPU demand of other processes: the larger of the runnable tasks now (minus this one) and
    the 1-minute load average (which lags, and counts this process once it has run a while)."""
    try:
        with open("/proc/loadavg") as f:
            parts = f.read().split()
        running_now = max(0, int(parts[3].split("/")[0]) - 1)
        load1 = float(parts[0])
    except (OSError, ValueError, IndexError):
        try:
            load1, running_now = os.getloadavg()[0], 0
        except OSError:
            return 0.0
    return max(float(running_now), load1)


def choose_threads(requested: int | None = None, workers: int = 1, note: bool = True) -> int:
    """Threads per process for ``workers`` processes: ``requested`` if given (> 0), the
    ``OMP_NUM_THREADS`` the user set, or the free cores split among the workers (at least 1)."""
    if requested:
        return int(requested)
    env = os.environ.get("OMP_NUM_THREADS", "").strip()
    if env.isdigit() and int(env) > 0:
        return int(env)
    cores = os.cpu_count() or 1
    busy = busy_other_processes()
    free = max(1, int(cores - busy + 0.5))
    threads = max(1, free // max(1, workers))
    if note and free < cores:
        sys.stderr.write(f"note: other processes keep {busy:.1f} of {cores} CPU cores busy: using {threads} torch "
                         f"thread(s) per process (set OMP_NUM_THREADS to choose)\n")
    return threads


def apply_threads(requested: int | None = None, workers: int = 1, note: bool = True) -> int:
    """:func:`choose_threads`, then ``torch.set_num_threads``; returns the count."""
    import torch

    n = choose_threads(requested, workers, note)
    if n != torch.get_num_threads():
        torch.set_num_threads(n)
    return n
