"""Signals in long work: graceful stops of training loops (Ctrl-C / SIGTERM ask the loop to stop
after its step), and SIGTERM as Ctrl-C while a worker pool runs."""

from __future__ import annotations

import signal
import threading
from contextlib import contextmanager
from typing import Any, Callable, Iterator


@contextmanager
def stop_requests() -> Iterator[Callable[[], bool]]:
    """While active, SIGINT/SIGTERM ask the loop to stop after its current step (a second
    Ctrl-C interrupts at once). Outside the main thread signals cannot be caught: no-op."""
    flag = threading.Event()
    if threading.current_thread() is not threading.main_thread():
        yield flag.is_set
        return
    previous = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}

    def handler(signum: int, frame: Any) -> None:
        flag.set()
        signal.signal(signum, previous[signum])  # the next one acts as usual

    for s in previous:
        signal.signal(s, handler)
    try:
        yield flag.is_set
    finally:
        for s, h in previous.items():
            signal.signal(s, h)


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
