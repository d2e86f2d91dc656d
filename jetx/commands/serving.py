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
    ignored. Later signals are ignored until `stop` has run (its joins are bounded), so a second Ctrl-C
    cannot leave the servers' private folders behind. The previous handlers come back afterwards; off
    the main thread no handler is installed.
    """

    signalled: list[int] = []

    def on_signal(signum: int, frame: FrameType | None) -> None:
        if not signalled:  # the first one stops the servers; any later one must not interrupt that
            signalled.append(signum)
            raise KeyboardInterrupt

    previous: dict[int, Any] = {}
    if threading.current_thread() is threading.main_thread():
        for sig in (signal.SIGINT, signal.SIGTERM):
            previous[sig] = signal.signal(sig, on_signal)
    try:
        while True:
            time.sleep(poll_s)
    except KeyboardInterrupt:
        pass
    finally:
        signalled.append(0)  # from here on, signals are ignored until the previous handlers come back
        try:
            stop()
        finally:
            for sig, handler in previous.items():
                signal.signal(sig, handler)
