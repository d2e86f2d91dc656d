"""Addresses for jetx's web servers: the one loopback rule, the port check and the URLs printed.

`is_loopback` is the only test of "this machine only" in jetx: it decides whether `jetx label` demands a
token and whether `jetx view` warns, and `jetx.web.guard` uses it to accept ``localhost`` on a loopback
connection.
"""

from __future__ import annotations

import ipaddress
import socket

from jetx.errors import JetxError

WILDCARD_HOSTS = ("0.0.0.0", "::", "")
# Where a browser on this machine reaches a server bound to a wildcard address.
_LOCAL_FOR_WILDCARD = {"0.0.0.0": "127.0.0.1", "::": "::1", "": "127.0.0.1"}


def ip_literal(text: str) -> ipaddress.IPv4Address | ipaddress.IPv6Address | None:
    """The address `text` spells (an IPv4-mapped IPv6 address as its IPv4 address: what a dual-stack
    socket reports for an IPv4 peer), or None if it is not an IP literal."""
    try:
        ip = ipaddress.ip_address(text)
    except ValueError:
        return None
    if isinstance(ip, ipaddress.IPv6Address) and ip.ipv4_mapped is not None:
        return ip.ipv4_mapped
    return ip


def is_loopback(host: str) -> bool:
    """Whether `host` names only this machine: an IP literal in 127.0.0.0/8 or ::1 (or 127.x mapped into
    IPv6), 'localhost', or a name every address of which is one of those (names are resolved; an IP
    literal never is)."""
    if host == "localhost":
        return True
    ip = ip_literal(host)
    if ip is not None:
        return ip.is_loopback
    try:
        infos = socket.getaddrinfo(host, None)
    except (socket.gaierror, UnicodeError):
        return False
    return all(ip_literal(i[4][0]).is_loopback for i in infos)  # type: ignore[union-attr]


def dual_stack(host: str) -> bool:
    """Whether a server bound to `host` takes IPv6 and IPv4 connections on one socket: `::` on a system
    that can (asyncio alone would bind `::` for IPv6 only, so the IPv4 URLs printed would not work)."""
    return host == "::" and socket.has_dualstack_ipv6()


def dual_stack_socket(port: int) -> socket.socket:
    """A listening socket on [::]:`port` with IPV6_V6ONLY off (OSError if the port is taken)."""
    return socket.create_server(("::", int(port)), family=socket.AF_INET6, dualstack_ipv6=True)


def check_port_free(host: str, port: int) -> None:
    """JetxError (one line) if `host:port` cannot be listened on (port 0, any free port: if `host` cannot).

    Tried before the pages are built, so a busy port or an unknown host fails at once.
    """
    if not 0 <= port <= 65535:
        raise JetxError(f"--port {port} is outside 0..65535")
    if dual_stack(host):
        try:
            dual_stack_socket(port).close()
        except OSError as exc:
            why = "already in use" if exc.errno == 98 else exc.strerror
            raise JetxError(f"cannot listen on [{host}]:{port}: {why} (pick another --port)") from None
        return
    try:
        infos = socket.getaddrinfo(host or None, port, type=socket.SOCK_STREAM)
    except (socket.gaierror, UnicodeError) as exc:
        why = getattr(exc, "strerror", None) or str(exc)
        raise JetxError(f"cannot listen on {host}:{port}: unknown host ({why})") from None
    family, _, _, _, addr = infos[0]
    with socket.socket(family, socket.SOCK_STREAM) as s:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)  # as the server will
        try:
            s.bind(addr)
        except OSError as exc:
            why = "already in use" if exc.errno == 98 else exc.strerror
            raise JetxError(f"cannot listen on {host}:{port}: {why} (pick another --port)") from None


def http_url(host: str, port: int, rest: str = "") -> str:
    """``http://host:port`` + `rest`, an IPv6 literal in brackets."""
    return f"http://{f'[{host}]' if ':' in host else host}:{int(port)}{rest}"


def local_url(host: str, port: int) -> str:
    """The address a browser on this machine opens for a server bound to `host` (a wildcard: loopback)."""
    return http_url(_LOCAL_FOR_WILDCARD.get(host, host), port)


def shared_url_host(host: str) -> str:
    """The host name to give people on other machines for a server bound to `host` (a wildcard: this
    machine's name)."""
    return socket.gethostname() if host in WILDCARD_HOSTS else host
