"""Worker pools never outlive their command: SIGTERM stops them as Ctrl-C does, kill -9 of the
parent ends them too (real processes: a parent script with a spawn pool of sleeping workers)."""

import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from swmctl.utils.signals import sigterm_as_interrupt

PARENT = textwrap.dedent("""
    import os, sys, time
    from pathlib import Path
    from swmctl.utils.worker_pool import worker_pool

    def note_pid(folder):
        Path(folder, f"worker_{os.getpid()}").touch()

    def nap(seconds):
        time.sleep(seconds)
        return seconds

    if __name__ == "__main__":
        folder = sys.argv[1]
        try:
            with worker_pool(2, initializer=note_pid, initargs=(folder,)) as pool:
                for s in pool.imap_unordered(nap, [60.0] * 4):
                    print("finished", s, flush=True)
        except KeyboardInterrupt:
            print("interrupted", flush=True)
""")


def alive(pid: int) -> bool:
    """Running (a zombie counts as gone: in a container nobody may reap a reparented child)."""
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except (FileNotFoundError, ProcessLookupError):
        return False
    return state not in ("Z", "X")


def start_parent(tmp_path: Path) -> tuple[subprocess.Popen, list[int]]:
    script = tmp_path / "parent.py"
    script.write_text(PARENT)
    p = subprocess.Popen([sys.executable, str(script), str(tmp_path)], stdout=subprocess.PIPE, text=True)
    deadline = time.time() + 60
    while len(pids := [int(f.name.split("_")[1]) for f in tmp_path.glob("worker_*")]) < 2:
        assert p.poll() is None and time.time() < deadline, "the workers did not start"
        time.sleep(0.1)
    return p, pids


def wait_gone(pids: list[int], seconds: float = 15) -> list[int]:
    deadline = time.time() + seconds
    while (left := [pid for pid in pids if alive(pid)]) and time.time() < deadline:
        time.sleep(0.1)
    return left


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
def test_sigterm_to_the_parent_stops_its_workers_like_ctrl_c(tmp_path):
    p, workers = start_parent(tmp_path)
    p.send_signal(signal.SIGTERM)
    out, _ = p.communicate(timeout=30)
    assert p.returncode == 0 and "interrupted" in out  # its except/finally ran
    assert wait_gone(workers) == []


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
def test_kill_9_of_the_parent_ends_its_workers(tmp_path):
    p, workers = start_parent(tmp_path)
    p.send_signal(signal.SIGKILL)
    p.wait(timeout=30)
    assert wait_gone(workers) == [], "the workers went on after their parent died"


def test_sigterm_as_interrupt_raises_then_restores_the_handler():
    before = signal.getsignal(signal.SIGTERM)
    with pytest.raises(KeyboardInterrupt):
        with sigterm_as_interrupt():
            os.kill(os.getpid(), signal.SIGTERM)
            time.sleep(5)  # the handler interrupts this
    assert signal.getsignal(signal.SIGTERM) is before
