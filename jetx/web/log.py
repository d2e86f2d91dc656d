"""The log lines of jetx's web servers: one line per event, safe for the operator's terminal, floods summed up.

What the servers log quotes what browsers sent (a request line, a header, a websocket problem) and what
the run holds (paths, names), so every line passes `jetx.escape.terminal`: an escape sequence in a
request cannot recolour, retitle or clear the operator's terminal. Events that come in floods (a full
file-descriptor table, connections over the cap) are logged once per `REPEAT_S` seconds of a kind, the
next line saying how many were held back.
"""

from __future__ import annotations

import math
import sys
import threading
import time
from typing import Any, Callable

from jetx import escape

REPEAT_S = 60.0  # seconds between two lines of one flooding kind


def stderr_line(line: str) -> None:
    """The default sink: one line on stderr, flushed."""
    print(line, file=sys.stderr, flush=True)


class ServerLog:
    """Log lines ``NAME: text`` of one server, written to `sink` (default stderr).

    Args:
        name: the program named at the start of each line ('jetx view', 'jetx label: alice').
        sink: receives each finished line (tests pass a list's append); a sink that fails is ignored,
            so a broken log never takes a connection down.
        repeat_s: seconds within which a `repeated` kind is counted instead of logged again.
    """

    def __init__(self, name: str, sink: Callable[[str], None] | None = None, repeat_s: float = REPEAT_S) -> None:
        self.name = name
        self.sink = sink or stderr_line
        self.repeat_s = float(repeat_s)
        self._lock = threading.Lock()
        self._kinds: dict[str, tuple[float, int]] = {}  # kind -> (monotonic time last logged, held back since)

    def __call__(self, text: str) -> None:
        """Log one line (escaped for the terminal, so it is one line whatever `text` holds)."""
        try:
            self.sink(escape.terminal(f"{self.name}: {text}"))
        except Exception:  # a log sink that fails must not take the server down with it
            pass

    def repeated(self, kind: str, text: str) -> None:
        """Log `text` unless a line of `kind` was logged in the last `repeat_s` seconds (then only count it)."""
        now = time.monotonic()
        with self._lock:
            last, held = self._kinds.get(kind, (-math.inf, 0))
            if now - last < self.repeat_s:
                self._kinds[kind] = (last, held + 1)
                return
            self._kinds[kind] = (now, 0)
        self(text + (f" ({held} more like this since the last such line)" if held else ""))

    def loop_error(self, context: dict[str, Any], dropped: str) -> None:
        """One line for an event loop's exception `context` (an asyncio exception handler's argument).

        asyncio's "socket.accept() out of system resource" (EMFILE, ENFILE, ENOBUFS, ENOMEM: it then stops
        accepting for a second by itself) is logged once a minute; anything else one line, `dropped`
        saying what was lost, once a minute per kind of error (sockets torn down while descriptors are
        short fail by the hundred, alike).
        """
        exc = context.get("exception")
        if isinstance(exc, OSError) and "accept" in str(context.get("message", "")):
            self.repeated("accept", f"cannot accept connections ({exc}); asyncio retries every second")
            return
        what = f"{exc.__class__.__name__}: {exc}" if exc is not None else context.get("message", "?")
        self.repeated(f"{dropped}: {exc.__class__.__name__ if exc is not None else what}",
                      f"{dropped} ({str(what)[:200]})")
