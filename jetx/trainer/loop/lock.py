"""One exclusive lock per folder, so two processes never work on one run (``RUN/train.lock``) or one sweep
output folder (``OUT/sweep.lock``).

The locks are flock(2) advisory locks: they vanish with their process, so a SIGKILLed process never leaves
a stale lock behind. The lock file holds the holder's pid, for the message another process gets.
"""

from __future__ import annotations

import fcntl
import os
from pathlib import Path
from typing import Any

from jetx.errors import JetxError


class FolderLock:
    """An exclusive flock on ``folder/filename``; `busy` is the error text when another process holds it.

    `busy` may name ``{folder}`` and ``{pid}``. Use as a context manager or with `acquire` / `release`.
    """

    def __init__(self, folder: str | Path, filename: str, busy: str) -> None:
        self.path = Path(folder) / filename
        self.busy = busy
        self._fh: Any = None

    def acquire(self) -> None:
        """Take the lock or raise JetxError naming the process that holds it."""
        self.path.parent.mkdir(parents=True, exist_ok=True)
        fh = open(self.path, "a+")
        try:
            fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            fh.seek(0)
            holder = fh.read().strip() or "another process"
            fh.close()
            raise JetxError(self.busy.format(folder=self.path.parent, pid=holder)) from None
        fh.seek(0)
        fh.truncate()
        fh.write(str(os.getpid()))
        fh.flush()
        self._fh = fh

    def release(self) -> None:
        """Drop the lock (a no-op when not held)."""
        if self._fh is not None:
            fcntl.flock(self._fh, fcntl.LOCK_UN)
            self._fh.close()
            self._fh = None

    def held(self) -> bool:
        """Whether some live process (this one included) holds the lock."""
        if self._fh is not None:
            return True
        if not self.path.exists():
            return False
        with open(self.path, "a+") as fh:
            try:
                fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                return True
            fcntl.flock(fh, fcntl.LOCK_UN)
        return False

    def __enter__(self) -> "FolderLock":
        self.acquire()
        return self

    def __exit__(self, *exc: object) -> None:
        self.release()


def run_lock(run_dir: str | Path) -> FolderLock:
    """The lock a training process holds on its run folder."""
    return FolderLock(run_dir, "train.lock", "{folder}: already being trained by pid {pid}")


def sweep_lock(out: str | Path) -> FolderLock:
    """The lock a `jetx sweep` process holds on its output folder."""
    return FolderLock(out, "sweep.lock", "{folder}: a sweep is already running there (pid {pid})")
