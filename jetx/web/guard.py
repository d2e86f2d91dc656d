"""Same-origin rules for jetx's web servers (pure functions, no I/O).

A browser page on any other site can send requests to a server on this machine, and a DNS-rebinding
page can even read the answers, because the browser believes it is talking to the page's own site.
Both are recognisable from the request alone:

* a DNS-rebinding page's requests carry its own name in ``Host`` (``Host: evil.example:8080``), so a
  request is served only when ``Host`` names the address it actually reached: the local IP the
  connection arrived on, ``localhost`` on loopback, the ``--host`` name given, or (for a wildcard bind
  such as 0.0.0.0) this machine's host name;
* a cross-site page's websocket or ``fetch`` carries its own origin in ``Origin``, so a request with an
  ``Origin`` header is served only when that origin is ``http://`` plus one of those same names and
  this server's port. Requests without ``Origin`` (a typed URL, curl) are not cross-site.
"""

from __future__ import annotations

import socket
from dataclasses import dataclass
from urllib.parse import urlsplit

from jetx.web.net import WILDCARD_HOSTS, ip_literal, is_loopback


def normalise_host(name: str) -> str:
    """A host name or IP literal in one spelling: lower case, no brackets, no trailing dot, IPs compressed
    (an IPv4-mapped IPv6 address as its IPv4 address)."""
    name = name.strip().lower().rstrip(".")
    if name.startswith("[") and name.endswith("]"):
        name = name[1:-1]
    ip = ip_literal(name.split("%", 1)[0])
    return name if ip is None else ip.compressed


def split_host_port(value: str, default_port: int) -> tuple[str, int] | None:
    """('name', port) of a ``Host`` header value ('a:1', '[::1]:2', 'a'); None if it is not one."""
    value = value.strip()
    if not value or any(c.isspace() or c in "/?#@\\" for c in value):
        return None
    if value.startswith("["):
        end = value.find("]")
        if end < 0:
            return None
        name, rest = value[1:end], value[end + 1:]
        if rest and not rest.startswith(":"):
            return None
        port_text = rest[1:] if rest else ""
    elif value.count(":") > 1:  # a bare IPv6 literal is not a valid Host value
        return None
    else:
        name, _, port_text = value.partition(":")
        if not name:
            return None
    if port_text:
        if not port_text.isdigit() or not 0 < int(port_text) <= 65535:
            return None
        port = int(port_text)
    elif ":" in value.rsplit("]", 1)[-1]:
        return None  # 'name:' with an empty port
    else:
        port = default_port
    return normalise_host(name), port


@dataclass(frozen=True)
class Site:
    """Where a server listens: the ``--host`` it was given and the port it got."""

    host: str
    port: int

    def names(self, local_ip: str) -> set[str]:
        """The host names a request that arrived on `local_ip` may carry (all normalised)."""
        names = {normalise_host(local_ip)}
        bound = normalise_host(self.host)
        if self.host in WILDCARD_HOSTS:
            for name in (socket.gethostname(), socket.getfqdn()):
                if name:
                    names.add(normalise_host(name))
        else:
            names.add(bound)
        if is_loopback(normalise_host(local_ip)):  # an IP literal: never resolved
            names.add("localhost")
        return names

    def refusal(self, host: str | None, origin: str | None, local_ip: str) -> str | None:
        """Why a request with these ``Host`` and ``Origin`` headers must be refused, or None if it may pass.

        `host` None means the header is missing (HTTP/1.1 requires it); `origin` None means no Origin
        header. `local_ip` is the address the connection arrived on.
        """
        names = self.names(local_ip)
        if host is None:
            return "no Host header"
        parsed = split_host_port(host, 80)
        if parsed is None or parsed[0] not in names or parsed[1] != self.port:
            return f"Host {host[:80]!r} is not this server's address"
        if origin is None:
            return None
        parts = urlsplit(origin.strip())
        try:
            port = parts.port if parts.port is not None else 80
        except ValueError:
            port = -1
        if (parts.scheme != "http" or parts.hostname is None or normalise_host(parts.hostname) not in names
                or port != self.port or parts.path not in ("", "/") or parts.username or parts.password):
            return f"Origin {origin[:80]!r} is not this server's"
        return None
