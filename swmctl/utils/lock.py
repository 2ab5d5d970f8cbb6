"""An exclusive lock per output folder, so two commands never write into one folder at once.

``with FolderLock(out):`` creates ``out/.swmctl.lock`` holding the holder's pid, host, command and
start time, and takes an ``flock`` on it. A second command on the same folder finds the flock
held and stops with one line naming the holder. The kernel drops the flock when its process dies
(even by kill -9), so a lock file left by a dead process is taken over, with a note on stderr.
The file is removed when the holder finishes.

Under ``torchrun`` / ``accelerate launch`` only the main process (RANK 0) writes, so only it locks.
"""

from __future__ import annotations

import fcntl
import json
import os
import socket
import sys
import time
from pathlib import Path
from typing import Any

from swmctl.errors import SwmctlError

LOCK_NAME = ".swmctl.lock"


def _command() -> str:
    return " ".join(["swmctl", *sys.argv[1:]])


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def _read_holder(fd: int) -> dict[str, Any]:
    try:
        os.lseek(fd, 0, os.SEEK_SET)
        data = json.loads(os.read(fd, 65536).decode() or "{}")
        return data if isinstance(data, dict) else {}
    except (OSError, ValueError):
        return {}


class FolderBusy(SwmctlError):
    """The folder's lock is held by another live holder (``holder``: its pid, host, command, start)."""

    def __init__(self, message: str, holder: dict[str, Any]) -> None:
        super().__init__(message)
        self.holder = holder


def holder_of(folder: str | os.PathLike) -> dict[str, Any] | None:
    """Who holds ``folder``'s lock now (pid, command, ...), or None when nobody does. Takes nothing:
    a free lock is probed with a non-blocking shared flock and let go at once (a holder that
    tries to take it in that instant is refused as if busy: lanes then poll again)."""
    path = Path(folder) / LOCK_NAME
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:
        return None
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)
        except BlockingIOError:
            return _read_holder(fd) or {"pid": "?"}
        fcntl.flock(fd, fcntl.LOCK_UN)
        return None
    finally:
        os.close(fd)


def _main_process() -> bool:
    return os.environ.get("RANK", "0") in ("", "0")


class FolderLock:
    """Hold ``folder``'s lock while the ``with`` body runs (``what`` names the folder in errors)."""

    def __init__(self, folder: str | os.PathLike, what: str = "--out"):
        self.folder = Path(folder)
        self.path = self.folder / LOCK_NAME
        self.what = what
        self._fd: int | None = None
        self._created = False

    def acquire(self) -> "FolderLock":
        """Take the lock (again: a no-op while held); a folder held by a live process raises one line."""
        if not _main_process() or self._fd is not None:
            return self
        self._created = not self.folder.exists()
        self.folder.mkdir(parents=True, exist_ok=True)
        for _ in range(10):
            fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                holder = _read_holder(fd)
                os.close(fd)
                who = f"pid {holder.get('pid', '?')}"
                if holder.get("command"):
                    who += f" ({holder['command']})"
                raise FolderBusy(f"{self.what} {self.folder} is in use by {who}; wait for it to finish "
                                 "or use another folder", holder) from None
            # the holder may have removed the file between our open and our flock: lock the live file
            try:
                same = os.stat(self.path).st_ino == os.fstat(fd).st_ino
            except FileNotFoundError:
                same = False
            if not same:
                os.close(fd)
                continue
            old = _read_holder(fd)
            if old.get("pid") and old.get("pid") != os.getpid():
                state = "no longer running" if not _pid_alive(int(old["pid"])) else "no longer holding it"
                sys.stderr.write(f"note: took over the stale lock of pid {old['pid']} ({state}) in {self.folder}\n")
            info = {"pid": os.getpid(), "host": socket.gethostname(), "command": _command(),
                    "started": time.strftime("%Y-%m-%dT%H:%M:%S")}
            os.ftruncate(fd, 0)
            os.lseek(fd, 0, os.SEEK_SET)
            os.write(fd, (json.dumps(info) + "\n").encode())
            self._fd = fd
            return self
        self.release()
        raise SwmctlError(f"{self.what} {self.folder}: cannot take the lock {self.path}")

    def release(self) -> None:
        if self._fd is None:
            return
        try:
            self.path.unlink(missing_ok=True)
        finally:
            os.close(self._fd)  # closing drops the flock
            self._fd = None
        if self._created:
            try:
                self.folder.rmdir()  # a folder this command made and left empty (it failed early)
            except OSError:
                pass

    def __enter__(self) -> "FolderLock":
        return self.acquire()

    def __exit__(self, *exc: object) -> None:
        self.release()
