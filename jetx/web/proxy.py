"""`GuardedProxy`: the only listener of `jetx view` and `jetx label`.

Every connection's request head is read here first (at most `MAX_HEAD` bytes, within
`HEAD_TIMEOUT_S`). Before any byte reaches a backend:

1. the method must be GET or HEAD (viser serves nothing else);
2. `jetx.web.guard.Site.refusal` must pass: ``Host`` names the address the connection reached,
   ``Origin`` (when present) is this server's own; otherwise 403;
3. `decide` routes the target: an answer given here (a redirect, a 403 for a missing token: see
   `jetx.label.proxy.TokenProxy`) or a backend and the target to ask it for.

A forwarded request goes to its backend's Unix socket (`jetx.web.backend`) with ``Connection: close``
(one request per connection, so a second request on it cannot skip these checks). A websocket upgrade
goes with any ``Sec-WebSocket-Extensions`` removed (no compression: the frames stay readable) and from
then on what the backend sends is copied as it is, while what the browser sends is read message by
message (`jetx.web.frames`): a malformed or unexpected message is dropped with one log line, a broken
frame closes the connection with one log line.

At most `connection_cap()` connections are served at once (`jetx.limits.MAX_CONNECTIONS`, fewer where
the file-descriptor limit is low: each costs up to `FDS_PER_CONNECTION` descriptors); one more is
answered 503 at once and closed. Were the descriptors to run out all the same, asyncio stops accepting
for a second at a time, and the log says so once a minute (`jetx.web.log.ServerLog.repeated`), never a
traceback per connection. Every log line is escaped for the terminal. ``--host ::`` listens on IPv6 and
IPv4 alike (`jetx.web.net.dual_stack`).

Limits, by design: there is no TLS, so off loopback use it on a network you trust.
"""

from __future__ import annotations

import asyncio
import resource
import threading
from dataclasses import dataclass
from typing import Any, Callable
from urllib.parse import urlsplit

from jetx import escape
from jetx.errors import JetxError
from jetx.limits import MAX_CONNECTIONS
from jetx.web import frames
from jetx.web.guard import Site, normalise_host
from jetx.web.log import ServerLog
from jetx.web.net import dual_stack, dual_stack_socket

MAX_HEAD = 64 * 1024
HEAD_TIMEOUT_S = 15.0
HOP_HEADERS = ("connection", "keep-alive", "proxy-connection", "sec-websocket-extensions")
# A proxied connection holds the browser's socket, the proxy's end of the backend's Unix socket and
# viser's end of it (all in this process), plus a static file being served.
FDS_PER_CONNECTION = 4
FD_RESERVE = 64  # descriptors kept for everything else: the run store, viser's files, logs
MIN_CONNECTIONS = 8


def connection_cap() -> int:
    """Connections a server takes at once: `MAX_CONNECTIONS`, or what this process's file-descriptor
    limit (RLIMIT_NOFILE) leaves room for after `FD_RESERVE`, whichever is smaller (at least
    `MIN_CONNECTIONS`)."""
    soft, _ = resource.getrlimit(resource.RLIMIT_NOFILE)
    if soft == resource.RLIM_INFINITY:
        return MAX_CONNECTIONS
    return max(MIN_CONNECTIONS, min(MAX_CONNECTIONS, (int(soft) - FD_RESERVE) // FDS_PER_CONNECTION))


def http_response(status: int, reason: str, body: str = "", headers: tuple[tuple[str, str], ...] = ()) -> bytes:
    """A complete HTTP/1.1 response that closes the connection (HTML body)."""
    payload = body.encode("utf-8")
    lines = [f"HTTP/1.1 {status} {reason}", "Content-Type: text/html; charset=utf-8",
             f"Content-Length: {len(payload)}", "Cache-Control: no-store", "Connection: close"]
    lines += [f"{k}: {v}" for k, v in headers]
    return ("\r\n".join(lines) + "\r\n\r\n").encode("latin-1") + payload


def html_page(title: str, head: str, text: str) -> str:
    """A minimal HTML page (everything escaped)."""
    return (f"<!doctype html><title>{escape.html_text(title)}</title><h3>{escape.html_text(head)}</h3>"
            f"<p>{escape.html_text(text)}</p>")


@dataclass(frozen=True)
class Decision:
    """What to do with one request: answer it here, or forward it to `backend` (a Unix socket path) as
    `target`. `refused` marks answers that turn a request away (they are counted and logged);
    `route_name` names the page a forwarded request goes to (an annotator, for the labelling proxy)."""

    response: bytes | None = None
    backend: str | None = None
    target: str = "/"
    refused: bool = False
    why: str = ""
    route_name: str = ""


@dataclass
class RequestHead:
    """A parsed request head: method, target, version and headers (names lower case, in order)."""

    method: str
    target: str
    version: str
    headers: list[tuple[str, str]]

    def get(self, name: str) -> list[str]:
        """Every value of header `name` (case-insensitive)."""
        return [v for k, v in self.headers if k == name.lower()]

    @classmethod
    def parse(cls, head: bytes) -> "RequestHead | None":
        """The head of `head` (bytes up to and including the blank line), or None if it is malformed."""
        try:
            lines = head.decode("latin-1").split("\r\n")
            method, target, version = lines[0].split(" ")
        except ValueError:
            return None
        if not version.startswith("HTTP/1.") or not target.startswith("/"):
            return None
        headers = []
        for line in lines[1:]:
            if not line:
                continue
            name, sep, value = line.partition(":")
            if not sep or not name or name != name.strip() or any(c in name for c in " \t"):
                return None
            headers.append((name.lower(), value.strip()))
        return cls(method, target, version, headers)

    def forwarded(self, target: str) -> bytes:
        """The head to send a backend: the new target, hop-by-hop headers dropped, one request only."""
        upgrade = [v.lower() for v in self.get("upgrade")] == ["websocket"]
        lines = [f"{self.method} {target} {self.version}"]
        lines += [f"{k}: {v}" for k, v in self.headers if k not in HOP_HEADERS]
        lines.append("Connection: Upgrade" if upgrade else "Connection: close")
        return ("\r\n".join(lines) + "\r\n\r\n").encode("latin-1")


class GuardedProxy:
    """The proxy (see the module docstring). `start()` binds, `stop()` shuts it down.

    Args:
        host, port: where browsers connect (port 0: any free port; `port` then tells which).
        backend: the Unix socket every request goes to, for subclasses that do not override `decide`.
        title: shown on the small pages the proxy serves itself.
        name: the program named in log lines ('jetx view', 'jetx label').
        log: receives one line per refused request or dropped message (default: stderr).
        max_connections: connections served at once (default `connection_cap()`).
    """

    def __init__(self, host: str, port: int, backend: str | None = None, title: str = "jetx",
                 name: str = "jetx", log: Callable[[str], None] | None = None,
                 max_connections: int | None = None) -> None:
        self.host, self.port = host, int(port)
        self.backend = backend
        self.title, self.name = title, name
        self._log = ServerLog(name, log)
        self.max_connections = connection_cap() if max_connections is None else int(max_connections)
        self.open_connections = 0
        self.refused = 0  # requests turned away (tests and the log read it)
        self.dropped = 0  # browser websocket messages dropped
        self.over_cap = 0  # connections answered 503 because `max_connections` were open
        self._loop: asyncio.AbstractEventLoop | None = None
        self._server: asyncio.base_events.Server | None = None
        self._thread: threading.Thread | None = None
        self._tasks: set[asyncio.Task] = set()

    @property
    def log(self) -> Callable[[str], None]:
        """Where the log lines go (settable: tests collect them)."""
        return self._log.sink

    @log.setter
    def log(self, sink: Callable[[str], None]) -> None:
        self._log.sink = sink

    @property
    def site(self) -> Site:
        """The address and port this proxy serves (the port is the bound one once started)."""
        return Site(self.host, self.port)

    # -- routing (subclasses override `decide`) -------------------------------------------------------

    def decide(self, target: str) -> Decision:
        """Route one request target (path and query): here, everything to the one backend."""
        assert self.backend is not None, "GuardedProxy without a backend must override decide()"
        return Decision(backend=self.backend, target=target)

    def refuse(self, why: str, status: int = 403, reason: str = "Forbidden") -> Decision:
        """A refusal answered here, counted and logged with `why`."""
        page = html_page(self.title, f"{status} {reason.lower()}", why)
        return Decision(response=http_response(status, reason, page), refused=True, why=why)

    def check(self, head: RequestHead, local_ip: str) -> Decision | None:
        """The refusal a request head earns before routing (method, Host, Origin), or None."""
        if head.method not in ("GET", "HEAD"):
            return self.refuse(f"method {head.method[:20]} is not served", 405, "Method Not Allowed")
        hosts, origins = head.get("host"), head.get("origin")
        if len(hosts) > 1 or len(origins) > 1:
            return self.refuse("repeated Host or Origin header")
        why = self.site.refusal(hosts[0] if hosts else None, origins[0] if origins else None, local_ip)
        return None if why is None else self.refuse(why)

    # -- serving -------------------------------------------------------------------------------------

    def start(self) -> None:
        """Bind and serve on a background thread; JetxError if the address cannot be listened on."""
        ready = threading.Event()
        failure: list[BaseException] = []

        def run() -> None:
            loop = asyncio.new_event_loop()
            loop.set_exception_handler(self._loop_exception)
            self._loop = loop
            try:
                if dual_stack(self.host):
                    serving = asyncio.start_server(self._handle, sock=dual_stack_socket(self.port), limit=MAX_HEAD)
                else:
                    serving = asyncio.start_server(self._handle, self.host or None, self.port, limit=MAX_HEAD,
                                                   reuse_address=True)
                self._server = loop.run_until_complete(serving)
            except (OSError, UnicodeError) as exc:
                failure.append(exc)
                ready.set()
                loop.close()
                return
            self.port = int(self._server.sockets[0].getsockname()[1])
            ready.set()
            try:
                loop.run_forever()
            finally:
                loop.run_until_complete(loop.shutdown_asyncgens())
                loop.close()

        self._thread = threading.Thread(target=run, name=f"{self.name}-proxy", daemon=True)
        self._thread.start()
        ready.wait()
        if failure:
            exc = failure[0]
            if getattr(exc, "errno", None) == 98:
                why = "already in use (pick another --port)"
            elif isinstance(exc, (UnicodeError,)) or exc.__class__.__name__ == "gaierror":
                why = "unknown host (give an address or name of this machine as --host)"
            else:
                why = getattr(exc, "strerror", None) or str(exc)
            raise JetxError(f"cannot listen on {self.host}:{self.port}: {why}")

    def stop(self) -> None:
        """Close the listening socket and every open connection; returns when the thread has ended."""
        loop, server = self._loop, self._server
        if loop is None or server is None or self._thread is None:
            return

        async def shutdown() -> None:
            server.close()
            for task in list(self._tasks):
                task.cancel()
            await asyncio.gather(*self._tasks, return_exceptions=True)
            loop.stop()

        asyncio.run_coroutine_threadsafe(shutdown(), loop)
        self._thread.join(timeout=5.0)
        self._server = None

    def _note(self, text: str) -> None:
        self._log(text)

    def _loop_exception(self, loop: asyncio.AbstractEventLoop, context: dict[str, Any]) -> None:
        self._log.loop_error(context, "internal error, a connection was dropped")

    async def _answer(self, writer: asyncio.StreamWriter, decision: Decision, method: str, path: str,
                      peer: str) -> None:
        if decision.refused:
            self.refused += 1
            self._note(f"refused {method[:10]} {path[:80]} from {peer} ({decision.why})")
        assert decision.response is not None
        writer.write(decision.response)
        await writer.drain()

    async def _handle(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        task = asyncio.current_task()
        if task is not None:
            self._tasks.add(task)
        upstream: asyncio.StreamWriter | None = None
        peer_info = writer.get_extra_info("peername")
        peer = normalise_host(str(peer_info[0])) if peer_info else "?"
        local = writer.get_extra_info("sockname")
        local_ip = str(local[0]) if local else ""
        self.open_connections += 1
        try:
            if self.open_connections > self.max_connections:
                self.over_cap += 1
                self._log.repeated("cap", f"refused a connection from {peer}: {self.max_connections} are open, the "
                                          "most this server takes at once")
                writer.write(http_response(503, "Service Unavailable", html_page(
                    self.title, "503 too many connections", "the server is busy; try again shortly")))
                await writer.drain()
                return
            try:
                raw = await asyncio.wait_for(reader.readuntil(b"\r\n\r\n"), HEAD_TIMEOUT_S)
            except (asyncio.IncompleteReadError, asyncio.LimitOverrunError, asyncio.TimeoutError, ConnectionError):
                return
            head = RequestHead.parse(raw)
            if head is None:
                await self._answer(writer, self.refuse("malformed request", 400, "Bad Request"), "?", "?", peer)
                return
            path = urlsplit(head.target).path
            decision = self.check(head, local_ip) or self.decide(head.target)
            if decision.response is not None:
                await self._answer(writer, decision, head.method, path, peer)
                return
            assert decision.backend is not None
            try:
                up_reader, upstream = await asyncio.open_unix_connection(decision.backend, limit=MAX_HEAD)
            except OSError:
                writer.write(http_response(502, "Bad Gateway", html_page(self.title, "502", "the page is not running")))
                await writer.drain()
                return
            upstream.write(head.forwarded(decision.target))
            await upstream.drain()
            if [v.lower() for v in head.get("upgrade")] == ["websocket"]:
                await self._relay_websocket(reader, writer, up_reader, upstream, peer)
            else:
                await self._splice(reader, writer, up_reader, upstream)
        except (ConnectionError, asyncio.CancelledError):
            pass
        finally:
            self.open_connections -= 1
            for w in (writer, upstream):
                if w is not None:
                    try:
                        w.close()
                    except Exception:  # already torn down by the peer
                        pass
            if task is not None:
                self._tasks.discard(task)

    async def _relay_websocket(self, r1: asyncio.StreamReader, w1: asyncio.StreamWriter,
                               r2: asyncio.StreamReader, w2: asyncio.StreamWriter, peer: str) -> None:
        """Browser (r1, w1) <-> backend (r2, w2) after an upgrade request: the backend's answer and
        everything after it copied as is; the browser's messages checked one by one."""

        async def browser_to_backend() -> None:
            try:
                while True:
                    for msg in await frames.read_message(r1):
                        problem = None if msg.opcode >= frames.CLOSE else frames.message_problem(msg)
                        if problem is not None:
                            self.dropped += 1
                            self._note(f"dropped a websocket message from {peer}: {problem}")
                            continue
                        w2.write(msg.raw)
                        await w2.drain()
            except frames.FrameError as exc:
                self._note(f"closed a websocket from {peer}: {exc}")
            except (ConnectionError, asyncio.IncompleteReadError):
                pass
            finally:  # let the backend see the browser leave now, not at its next ping
                if w2.can_write_eof():
                    try:
                        w2.write_eof()
                    except (ConnectionError, OSError):
                        pass

        await self._pump(browser_to_backend(), self._copy(r2, w1, False))

    async def _splice(self, r1: asyncio.StreamReader, w1: asyncio.StreamWriter, r2: asyncio.StreamReader,
                      w2: asyncio.StreamWriter) -> None:
        """Copy bytes both ways: browser (r1, w1) <-> backend (r2, w2), until the backend side ends."""
        await self._pump(self._copy(r1, w2, True), self._copy(r2, w1, False))

    @staticmethod
    async def _copy(src: asyncio.StreamReader, dst: asyncio.StreamWriter, half_close: bool) -> None:
        try:
            while True:
                data = await src.read(65536)
                if not data:
                    break
                dst.write(data)
                await dst.drain()
            if half_close and dst.can_write_eof():
                dst.write_eof()  # the browser is done sending; let the answer finish
        except (ConnectionError, asyncio.IncompleteReadError):
            pass

    @staticmethod
    async def _pump(up_coro, down_coro) -> None:
        """Run both directions until the backend-to-browser one ends (or the browser's ends first)."""
        up = asyncio.ensure_future(up_coro)
        down = asyncio.ensure_future(down_coro)
        try:
            done, _ = await asyncio.wait([up, down], return_when=asyncio.FIRST_COMPLETED)
            if down not in done:
                await down
        finally:
            for t in (up, down):
                t.cancel()
            await asyncio.gather(up, down, return_exceptions=True)
