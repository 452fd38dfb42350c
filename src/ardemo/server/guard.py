"""Browser and network safety of the HTTP API and the WebSocket: one guard for every route.

A page on another site can make a visitor's browser send requests to the capture server (it
listens on the visitor's own machine or lab network). The guard refuses what a browser would send
on such a page's behalf, for every WebSocket upgrade and every ``/api/*`` call, loopback and LAN:

* **Host** must name this server (its bound address, ``localhost``/127.0.0.1/::1, or one of the
  machine's LAN addresses when bound to all interfaces): a foreign Host header is what a DNS
  rebinding attack sends. HTTP 421.
* **Origin**, when present (browsers always send it on WebSocket upgrades and cross-site POSTs),
  must be this server (same host set, any port of ours): HTTP 403, and a WebSocket is refused
  before it opens.
* **State-changing calls** (POST) need ``Content-Type: application/json`` or the
  ``X-Ardemo-Token`` header: both make a cross-site request non-simple, so the browser asks first
  (CORS preflight), and the server grants no cross-origin access. HTTP 415.
* **Token failures** are rate-limited per client address: after ``MAX_FAILURES`` wrong or
  missing tokens within ``WINDOW_S`` seconds that address gets HTTP 429 until the window passes
  (guessing a 128-bit token is hopeless anyway; this keeps a flood cheap).

Use :meth:`Guard.http` to wrap an endpoint (``mutating=True`` for POST) and :meth:`Guard.websocket`
before accepting a WebSocket; ``app.py`` mounts every route group through them.
"""

from __future__ import annotations

import ipaddress
import secrets
import time
from collections import deque
from collections.abc import Awaitable, Callable, Iterable
from dataclasses import dataclass
from urllib.parse import urlsplit

from starlette.requests import HTTPConnection, Request
from starlette.responses import JSONResponse, Response

from .errors import AccessDenied

MAX_FAILURES = 20
"""Wrong or missing tokens allowed per client address within WINDOW_S."""
WINDOW_S = 10.0


@dataclass(frozen=True)
class Refusal:
    status: int
    message: str

    def response(self) -> Response:
        return JSONResponse({"error": self.message}, status_code=self.status)

    def error(self) -> AccessDenied:
        return AccessDenied(self.message)


def _hostname(host_header: str) -> str:
    """``example:8443`` / ``[::1]:8443`` / ``1.2.3.4`` -> the host name, lower case, no brackets."""
    h = host_header.strip().lower()
    if h.startswith("["):
        return h[1 : h.find("]")] if "]" in h else h
    if h.count(":") == 1:
        h = h.split(":", 1)[0]
    return h.rstrip(".")


def _canonical(name: str) -> str:
    try:
        return str(ipaddress.ip_address(name))
    except ValueError:
        return name.lower()


class Guard:
    """Host/Origin checks, the pairing token and its failure rate limit (see the module doc)."""

    def __init__(self, hosts: Iterable[str], token: str | None, clock: Callable[[], float] = time.monotonic) -> None:
        self.hosts = frozenset(_canonical(h) for h in hosts) | {"localhost", "127.0.0.1", "::1"}
        self.token = token
        self._clock = clock
        self._failures: dict[str, deque[float]] = {}

    # -- checks ----------------------------------------------------------------------------------
    def host_ok(self, host_header: str | None) -> bool:
        return host_header is not None and _canonical(_hostname(host_header)) in self.hosts

    def origin_ok(self, origin: str | None) -> bool:
        if origin is None:
            return True  # not a browser (curl, a Python client, the Unity app's HTTP): token rules
        parts = urlsplit(origin)
        return parts.scheme in ("http", "https") and parts.hostname is not None and _canonical(parts.hostname) in self.hosts

    def _limited(self, peer: str) -> bool:
        q = self._failures.get(peer)
        if not q:
            return False
        now = self._clock()
        while q and now - q[0] > WINDOW_S:
            q.popleft()
        if not q:
            del self._failures[peer]
        return len(q) >= MAX_FAILURES

    def _fail(self, peer: str) -> None:
        q = self._failures.setdefault(peer, deque())
        q.append(self._clock())
        while len(q) > MAX_FAILURES:
            q.popleft()
        if len(self._failures) > 10_000:  # bounded memory under a flood from many addresses
            self._failures.pop(next(iter(self._failures)))

    def token_ok(self, token: str | None) -> bool:
        if self.token is None:
            return True
        return token is not None and secrets.compare_digest(str(token), self.token)

    def check(self, conn: HTTPConnection, mutating: bool = False) -> Refusal | None:
        """Why ``conn`` is refused, or None when it may go on."""
        h = conn.headers
        if not self.host_ok(h.get("host")):
            return Refusal(421, f"this server does not answer for the host {h.get('host')!r} (a DNS-rebinding guard).")
        if not self.origin_ok(h.get("origin")):
            return Refusal(403, f"requests from the page origin {h.get('origin')!r} are not allowed; open the server's own pages.")
        peer = conn.client.host if conn.client else "?"
        if self._limited(peer):
            return Refusal(429, f"too many requests with a wrong pairing token from {peer}; wait {WINDOW_S:g} s.")
        token = conn.query_params.get("token") or h.get("x-ardemo-token")
        if not self.token_ok(token):
            self._fail(peer)
            return Refusal(403, "a valid pairing token is required (the ?token= of the printed URL).")
        if mutating:
            ctype = h.get("content-type", "").split(";", 1)[0].strip().lower()
            if ctype != "application/json" and h.get("x-ardemo-token") is None:
                return Refusal(415, "state-changing calls need Content-Type: application/json (or the X-Ardemo-Token header).")
        return None

    # -- wrappers ---------------------------------------------------------------------------------
    def http(self, fn: Callable[[Request], Awaitable[Response]], mutating: bool = False) -> Callable[[Request], Awaitable[Response]]:
        """``fn`` behind the guard (``mutating=True`` for calls that change state)."""

        async def endpoint(request: Request) -> Response:
            refusal = self.check(request, mutating)
            if refusal is not None:
                return refusal.response()
            return await fn(request)

        endpoint.__name__ = getattr(fn, "__name__", "endpoint")
        endpoint.__doc__ = fn.__doc__
        return endpoint



class HostCheck:
    """ASGI middleware: every HTTP request and WebSocket upgrade (pages, assets, API) must carry a
    Host header naming this server (HTTP 421 otherwise; a WebSocket is closed before it opens)."""

    def __init__(self, app, guard: Guard) -> None:
        self.app = app
        self.guard = guard

    async def __call__(self, scope, receive, send) -> None:
        if scope["type"] in ("http", "websocket"):
            host = None
            for k, v in scope.get("headers", []):
                if k == b"host":
                    host = v.decode("latin-1")
                    break
            if not self.guard.host_ok(host):
                if scope["type"] == "websocket":
                    await send({"type": "websocket.close", "code": 1008})
                    return
                resp = Refusal(421, f"this server does not answer for the host {host!r} (a DNS-rebinding guard).").response()
                await resp(scope, receive, send)
                return
        await self.app(scope, receive, send)
