"""Process pools that never outlive the command that started them.

``collect`` and ``eval`` run episodes in spawned worker processes. Two ways of stopping the
parent used to leave its workers running, each finishing (minutes of) an episode nobody would
read: ``kill`` (SIGTERM), whose default action ends the parent without running its ``finally``
blocks, and ``kill -9``, which nothing in the parent can catch. Hence ``worker_pool``:

- its workers ignore Ctrl-C (the parent handles it and terminates them) and watch their parent:
  a daemon thread waits on the parent's sentinel and ends the worker the moment the parent is
  gone, however it died;
- while it is open, SIGTERM acts like Ctrl-C in the parent (``sigterm_as_interrupt``), and any
  exception terminates the workers, so what finished is kept and nothing runs on.
"""

from __future__ import annotations

import multiprocessing as mp
import multiprocessing.connection
import multiprocessing.pool
import os
import signal
import threading
from contextlib import contextmanager
from typing import Any, Callable, Iterator

from swmctl.utils.signals import sigterm_as_interrupt

PARENT_GONE_EXIT = 3  # a worker's exit status when it ended itself because its parent died


@contextmanager
def worker_pool(processes: int, initializer: Callable[..., None] | None = None,
                initargs: tuple[Any, ...] = ()) -> Iterator[multiprocessing.pool.Pool]:
    """A ``spawn`` pool of ``processes`` workers that ignore SIGINT and end with their parent;
    ``initializer(*initargs)`` runs in each worker after that (module-level, picklable). On
    leaving, the pool is closed and joined; on any exception (Ctrl-C, or SIGTERM, which raises
    KeyboardInterrupt meanwhile) it is terminated first and the exception goes on."""
    pool = mp.get_context("spawn").Pool(processes, initializer=_init_worker, initargs=(initializer, initargs))
    try:
        with sigterm_as_interrupt():  # `kill` stops the workers too, as Ctrl-C does
            yield pool
    except BaseException:
        pool.terminate()
        pool.join()
        raise
    pool.close()
    pool.join()


def _init_worker(initializer: Callable[..., None] | None, initargs: tuple[Any, ...]) -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the parent handles Ctrl-C and terminates the pool
    watch_parent()
    if initializer is not None:
        initializer(*initargs)


def watch_parent() -> bool:
    """In a multiprocessing child: end this process as soon as its parent is gone. Returns False
    where there is no parent to watch (the main process)."""
    parent = mp.parent_process()
    if parent is None:
        return False
    sentinel = parent.sentinel  # becomes ready when the parent process ends, by any signal

    def wait_then_exit() -> None:
        multiprocessing.connection.wait([sentinel])
        os._exit(PARENT_GONE_EXIT)  # no cleanup: nobody reads this worker's results any more

    threading.Thread(target=wait_then_exit, name="swmctl-watch-parent", daemon=True).start()
    return True
