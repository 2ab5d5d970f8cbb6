"""Process pools that never outlive the command that started them.

``collect`` and ``eval`` run episodes in spawned worker processes. Two ways of stopping the
parent used to leave its workers running, each finishing (minutes of) an episode nobody would
read: ``kill`` (SIGTERM), whose default action ends the parent without running its ``finally``
blocks, and ``kill -9``, which nothing in the parent can catch. Hence:

- ``spawn_pool`` starts workers that ignore Ctrl-C (the parent handles it and terminates them)
  and that watch their parent: a daemon thread waits on the parent's sentinel and ends the
  worker the moment the parent is gone, however it died.
- ``sigterm_as_interrupt`` makes SIGTERM act like Ctrl-C while a pool runs, so the parent's
  ``finally`` terminates the pool and keeps what finished, as after Ctrl-C.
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

PARENT_GONE_EXIT = 3  # a worker's exit status when it ended itself because its parent died


def spawn_pool(processes: int, initializer: Callable[..., None] | None = None,
               initargs: tuple[Any, ...] = ()) -> multiprocessing.pool.Pool:
    """A ``spawn`` pool of ``processes`` workers that ignore SIGINT and end with their parent;
    ``initializer(*initargs)`` runs in each worker after that (module-level, picklable)."""
    return mp.get_context("spawn").Pool(processes, initializer=_init_worker, initargs=(initializer, initargs))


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


@contextmanager
def sigterm_as_interrupt() -> Iterator[None]:
    """While active, SIGTERM raises KeyboardInterrupt in the main thread (as Ctrl-C does), so
    ``finally`` blocks run. Outside the main thread signals cannot be caught: no-op."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def interrupt(signum: int, frame: Any) -> None:
        raise KeyboardInterrupt(f"signal {signum}")

    previous = signal.signal(signal.SIGTERM, interrupt)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)
