"""The serving loop of `jetx view` and `jetx label`: wait until Ctrl-C or SIGTERM, then stop cleanly."""

from __future__ import annotations

import signal
import threading
import time
from types import FrameType
from typing import Any, Callable


def serve_until_stopped(stop: Callable[[], None], poll_s: float = 0.5) -> None:
    """Sleep until Ctrl-C (SIGINT) or SIGTERM, then call `stop` (also on any other exit).

    SIGINT is caught explicitly too: a process started in the background of a script inherits SIGINT
    ignored. Once a signal has arrived, later ones are ignored (`stop`'s joins are bounded), so a second
    Ctrl-C can neither leave the servers' private folders behind nor interrupt the exit with a traceback.
    After a stop for any other reason the previous handlers come back; off the main thread no handler is
    installed.
    """
    previous: dict[int, Any] = {}
    signalled: list[int] = []

    def on_signal(signum: int, frame: FrameType | None) -> None:
        signalled.append(signum)
        for sig in previous:  # ignored by the OS from now on, through the interpreter's own shutdown too
            signal.signal(sig, signal.SIG_IGN)
        raise KeyboardInterrupt

    if threading.current_thread() is threading.main_thread():
        for sig in (signal.SIGINT, signal.SIGTERM):
            previous[sig] = signal.signal(sig, on_signal)
    try:
        while True:
            time.sleep(poll_s)
    except KeyboardInterrupt:
        pass
    finally:
        try:
            stop()
        finally:
            if not signalled:  # after a signal the process is on its way out: later ones stay ignored
                for sig, handler in previous.items():
                    signal.signal(sig, handler)
