"""A viser server that only this process can reach: it listens on a Unix socket in a private folder.

viser binds a TCP port of its own, which every local user and every web page in a local browser could
connect to, bypassing the checks of `jetx.web.proxy.GuardedProxy`. So the backend listens instead on a
Unix socket inside a folder made with mode 0700 (`tempfile.mkdtemp`): browsers cannot open Unix sockets
and other users cannot enter the folder. viser (1.1) hands its ``host`` to
``websockets.asyncio.server.serve``; `PrivateViser` passes a ``unix:PATH`` host, which
`_UnixAwareServe` (installed once, a subclass of websockets' ``serve`` that changes nothing for any
other host) turns into a Unix-socket server. If a viser release stops passing ``host`` that way, the
socket never appears and `PrivateViser` raises instead of serving on an open port.

The backend's event loop also gets an exception handler (set where ``serve`` is made, inside that loop),
so a browser message that viser accepts but cannot apply (a GUI value of the wrong type, say) costs one
log line instead of a traceback, and a full file-descriptor table one line a minute
(`jetx.web.log.ServerLog.repeated`).

The private folder is removed by `stop` and, should the process end without it, at interpreter exit.
"""

from __future__ import annotations

import asyncio
import atexit
import contextlib
import io
import os
import shutil
import stat
import tempfile
import threading
from pathlib import Path
from typing import Any, Callable

from jetx import escape
from jetx.errors import JetxError
from jetx.web.log import ServerLog

UNIX_PREFIX = "unix:"
START_TIMEOUT_S = 60.0
# Unix socket path -> exception handler for the event loop of the server listening there.
_LOOP_HANDLERS: dict[str, Callable[[asyncio.AbstractEventLoop, dict[str, Any]], None]] = {}


def _install_unix_serve() -> None:
    import websockets.asyncio.server as ws_server

    if getattr(ws_server.serve, "jetx_unix_aware", False):
        return
    base = ws_server.serve

    class _UnixAwareServe(base):  # type: ignore[misc, valid-type]
        """websockets' ``serve``; a host ``unix:PATH`` listens on the Unix socket PATH instead."""

        jetx_unix_aware = True

        def __init__(self, handler: Any, host: Any = None, port: Any = None, **kwargs: Any) -> None:
            if isinstance(host, str) and host.startswith(UNIX_PREFIX):
                path = host[len(UNIX_PREFIX):]
                super().__init__(handler, unix=True, path=path, **kwargs)
                on_error = _LOOP_HANDLERS.get(path)
                if on_error is not None:  # serve() is made inside the server's own event loop
                    asyncio.get_running_loop().set_exception_handler(on_error)
            else:
                super().__init__(handler, host, port, **kwargs)

    ws_server.serve = _UnixAwareServe


def log_callback_error(name: str, exc: BaseException, log: Callable[[str], None] | None = None) -> None:
    """One log line for a GUI callback that failed on a browser event (instead of viser's traceback)."""
    ServerLog(name, log)(f"dropped a browser event the page could not apply ({exc.__class__.__name__}: "
                         f"{str(exc)[:200]})")


class PrivateViser:
    """A running viser server on a private Unix socket (`server` is the `viser.ViserServer`).

    Args:
        label: the page title.
        name: the program named in log lines ('jetx view', 'jetx label: alice').
        log: receives one line for each browser message the server could not apply (default stderr).
    """

    def __init__(self, label: str, name: str = "jetx", log: Callable[[str], None] | None = None) -> None:
        import viser

        self.name = name
        self.log = ServerLog(name, log)
        _install_unix_serve()
        self.folder = Path(tempfile.mkdtemp(prefix="jetx-web-"))  # mode 0700
        atexit.register(self._remove_folder)
        self.socket_path = str(self.folder / "viser.sock")
        built: list[Any] = []
        failed: list[BaseException] = []
        _LOOP_HANDLERS[self.socket_path] = self._loop_exception

        def build() -> None:
            try:
                with contextlib.redirect_stdout(io.StringIO()):  # viser prints a banner of its own
                    built.append(viser.ViserServer(host=UNIX_PREFIX + self.socket_path, port=0,
                                                   label=escape.printable(label), verbose=False))
            except BaseException as exc:  # handed to the caller's thread below
                failed.append(exc)

        # In a helper thread: were the socket never bound, viser would wait for it forever.
        th = threading.Thread(target=build, name="jetx-viser-start", daemon=True)
        th.start()
        th.join(START_TIMEOUT_S)
        if failed:
            self._remove_folder()
            raise failed[0]
        if not built or not stat.S_ISSOCK(os.stat(self.socket_path).st_mode if os.path.exists(self.socket_path) else 0):
            self._remove_folder()
            raise JetxError(f"viser {viser.__version__} did not start on a private socket; this jetx needs "
                            "viser 1.1 (pip install 'viser>=1.1.1,<1.2')")
        self.server = built[0]

    def _loop_exception(self, loop: asyncio.AbstractEventLoop, context: dict[str, Any]) -> None:
        self.log.loop_error(context, "dropped a browser message the page could not apply")

    def stop(self) -> None:
        """Stop the server and remove its socket folder."""
        with contextlib.redirect_stdout(io.StringIO()):
            self.server.stop()
        self._remove_folder()

    def _remove_folder(self) -> None:
        _LOOP_HANDLERS.pop(self.socket_path, None)
        shutil.rmtree(self.folder, ignore_errors=True)
        atexit.unregister(self._remove_folder)
