"""The labelling session's router in front of the annotators' pages: routes each browser to its
annotator's viser backend and, in token mode, refuses every request that does not carry that annotator's
token. Serving, the same-origin checks (``Host``, ``Origin``) and the checks of websocket messages are
`jetx.web.proxy.GuardedProxy`'s; this module only decides where a request goes.

Routing puts the key in the *path*, not a cookie: the viser client opens its websocket at the page's own
URL minus the query string, so with the page at ``/l/<key>/`` the page request, any relative asset and
the websocket handshake (``/l/<key>``) all carry the key, tab by tab. The proxy strips the ``/l/<key>``
prefix and forwards the rest. ``<key>`` is

* with ``require_token``: a random per-session token (``secrets.token_urlsafe``), printed as
  ``http://host:port/?token=...``; that URL answers with a redirect to ``/l/<token>/``. A request with no
  token or a wrong one gets 403 and never reaches viser. The token alone decides the annotator, so a
  name cannot be claimed without its token, and one annotator's token never opens another's session;
* on loopback without ``require_token``: the annotator's name (``/?annotator=alice`` redirects to
  ``/l/alice/``; with a single annotator ``/`` does), stable across restarts so an open tab reconnects
  by itself when the server comes back.

The backends listen on Unix sockets in private folders (`jetx.web.backend`), so the proxy is the only
way in: with a token, nothing reaches a page without it.
"""

from __future__ import annotations

import hmac
import secrets
from dataclasses import dataclass
from typing import Callable
from urllib.parse import parse_qs, quote, urlsplit

from jetx import escape
from jetx.web.net import http_url
from jetx.web.proxy import Decision, GuardedProxy, html_page, http_response

PREFIX = "/l/"


@dataclass(frozen=True)
class Route:
    """One annotator's session behind the proxy."""

    annotator: str
    key: str  # the path segment that selects it: its token, or its name on open loopback
    backend: str  # the Unix socket of its viser server


def new_token() -> str:
    """A fresh unguessable session token (URL-safe, 128 bits)."""
    return secrets.token_urlsafe(16)


class TokenProxy(GuardedProxy):
    """The labelling proxy (see the module docstring). `start()` binds, `stop()` shuts it down.

    Args:
        host, port: where browsers connect (port 0: any free port).
        routes: one per annotator.
        require_token: refuse requests without a valid token (always on off loopback).
        title: shown on the small pages the proxy serves itself.
        log: receives one line per refused request or dropped message (default: stderr).
    """

    def __init__(self, host: str, port: int, routes: list[Route], require_token: bool, title: str = "jetx label",
                 log: Callable[[str], None] | None = None) -> None:
        super().__init__(host, port, title=title, name="jetx label", log=log)
        self.routes = list(routes)
        self.require_token = bool(require_token)

    # -- routing (pure; the tests call it directly) --------------------------------------------------

    def _lookup(self, key: str) -> Route | None:
        found = None
        for r in self.routes:  # constant-time compare on every route, so timing reveals nothing
            if hmac.compare_digest(r.key.encode(), key.encode()):
                found = r
        return found

    def entry_url(self, route: Route, host: str | None = None) -> str:
        """The URL to give the annotator of `route`."""
        param = "token" if self.require_token else "annotator"
        return http_url(host or self.host, self.port, f"/?{param}={quote(route.key)}")

    def decide(self, target: str) -> Decision:
        """Route one request target (path and query)."""
        parts = urlsplit(target)
        path, query = parts.path or "/", parse_qs(parts.query)
        if path.startswith(PREFIX) or path == PREFIX.rstrip("/"):
            key, _, rest = path[len(PREFIX):].partition("/")
            route = self._lookup(key) if key else None
            if route is None:
                return self.refuse("this link is not (or no longer) valid for this labelling session")
            new = "/" + rest + (f"?{parts.query}" if parts.query else "")
            return Decision(backend=route.backend, target=new, route_name=route.annotator)
        if path != "/":
            return self.refuse("unknown address") if self.require_token else \
                Decision(response=http_response(404, "Not Found", self._page("not found", "")))
        token = query.get("token", [None])[0]
        if token is not None:
            route = self._lookup(token)
            if route is None:
                return self.refuse("wrong token")
            return self._redirect(route)
        if self.require_token:
            return self.refuse("this labelling session needs the link with ?token=... that `jetx label` "
                                "printed when it started")
        name = query.get("annotator", [None])[0]
        if name is not None:
            route = next((r for r in self.routes if r.annotator == name), None)
            if route is None:
                return Decision(response=http_response(404, "Not Found", self._index(f"no annotator {name!r} here")))
            return self._redirect(route)
        if len(self.routes) == 1:
            return self._redirect(self.routes[0])
        return Decision(response=http_response(200, "OK", self._index("")))

    def _redirect(self, route: Route) -> Decision:
        loc = f"{PREFIX}{quote(route.key)}/"
        return Decision(response=http_response(303, "See Other", "", (("Location", loc),)))

    def _page(self, head: str, text: str) -> str:
        return html_page(self.title, head, text)

    def _index(self, note: str) -> str:
        links = "".join(f'<li><a href="/?annotator={quote(r.annotator)}">{escape.html_text(r.annotator)}</a></li>'
                        for r in self.routes)
        return self._page(self.title, note) + f"<p>Label as:</p><ul>{links}</ul>"
