"""Loading JSBSim's F-16, and where JSBSim's messages go.

JSBSim writes its start-up banner, its trimmer's reports and its errors as log records. Left alone they
all go to standard output (JSBSim 1.3.3's default logger prints through Python's ``sys.stdout``), into
the middle of a command's table or JSON. Here they go to Python's `logging` instead, to the logger named
``jsbsim``, at the record's own level: the banner is a debug record and is not shown, while warnings and
errors still reach stderr through `logging`'s default handler (or wherever the application sends them).
The trimmer's messages while `EgoJet.trim_point` searches are demoted to debug: a failed trim is an
expected outcome there, reported by its None result.

JSBSim versions without a Python logger interface (before 1.3.3) print to the C++ standard output;
there the banner is silenced by pointing file descriptor 1 at the null device while an FDM is created.
"""

from __future__ import annotations

import logging
import os
import sys
import threading
from contextlib import contextmanager, nullcontext
from typing import Any, Iterator, Optional

from jetx.errors import JetxError

LOG = logging.getLogger("jsbsim")

# JSBSim's LogLevel (BULK, DEBUG, INFO, WARN, ERROR, FATAL, STDOUT) -> logging's levels.
_LEVELS = (logging.DEBUG, logging.DEBUG, logging.INFO, logging.WARNING, logging.ERROR, logging.CRITICAL,
           logging.INFO)

_thread = threading.local()  # this thread's JSBSim logger (JSBSim keeps one per thread)
_devnull_fd: Optional[int] = None


def _logger_class(jsbsim: Any) -> type:
    """A `jsbsim.FGLogger` that assembles each record and hands it to `LOG`."""

    class ToLogging(jsbsim.FGLogger):
        def __init__(self) -> None:
            super().__init__()
            self.level = logging.INFO
            self.parts: list[str] = []
            self.demoted = False  # every record at debug level (the trimmer's search)

        def set_level(self, level: Any) -> None:
            self.level = _LEVELS[min(int(level), len(_LEVELS) - 1)]
            self.parts = []

        def file_location(self, filename: str, line: int) -> None:
            self.parts.append(f"{filename}:{line}: ")

        def message(self, message: str) -> None:
            self.parts.append(message)

        def format(self, format: Any) -> None:  # colours and emphasis: not for a log
            pass

        def flush(self) -> None:
            text = "".join(self.parts).strip()
            self.parts = []
            if text:
                LOG.log(logging.DEBUG if self.demoted else self.level, "%s", text)

    return ToLogging


def _thread_logger(jsbsim: Any) -> Any:
    """This thread's JSBSim logger, installed on first use; None where jsbsim has no logger interface."""
    if not hasattr(jsbsim, "set_logger"):
        return None
    logger = getattr(_thread, "logger", None)
    if logger is None:
        logger = _thread.logger = _logger_class(jsbsim)()  # kept referenced: JSBSim holds it for the thread
        jsbsim.set_logger(logger)
    return logger


@contextmanager
def _quiet_stdout() -> Iterator[None]:
    """Silence C++ writes to stdout (older JSBSim versions' start-up banner) for the duration."""
    global _devnull_fd
    try:
        fd = sys.stdout.fileno()
    except (AttributeError, OSError, ValueError):  # stdout replaced by a non-file (some test runners)
        yield
        return
    sys.stdout.flush()
    if _devnull_fd is None:
        _devnull_fd = os.open(os.devnull, os.O_WRONLY)
    saved = os.dup(fd)
    os.dup2(_devnull_fd, fd)
    try:
        yield
    finally:
        os.dup2(saved, fd)
        os.close(saved)


def new_fdm(dt_s: float):  # noqa: ANN201 - jsbsim.FGFDMExec
    """A new JSBSim FDM with the F-16 loaded, at time step `dt_s` s; its messages go to `LOG`."""
    import jsbsim  # imported here: ~50 ms, only paid by code that flies

    logged = _thread_logger(jsbsim) is not None
    with nullcontext() if logged else _quiet_stdout():  # the start-up banner prints once per process
        fdm = jsbsim.FGFDMExec(None)
        fdm.set_debug_level(0)
        if not fdm.load_model("f16"):
            raise JetxError("JSBSim could not load its F-16 model ('f16') from the jsbsim package")
    fdm.set_dt(dt_s)
    return fdm


@contextmanager
def trimmer_messages_demoted() -> Iterator[None]:
    """JSBSim's messages as debug records for the duration (the trimmer's search; see the module doc).

    Where jsbsim has no logger interface, C++ writes to stdout are silenced instead.
    """
    import jsbsim

    logger = _thread_logger(jsbsim)
    if logger is None:
        with _quiet_stdout():
            yield
        return
    before, logger.demoted = logger.demoted, True
    try:
        yield
    finally:
        logger.demoted = before
