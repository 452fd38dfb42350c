"""The ASGI app (Starlette): pages, vendor modules, the twin's URDF and meshes, JSON endpoints and
the session WebSocket.

Routes:
    ``GET /headset``            the headset page (WebXR immersive-ar with hand tracking)
    ``GET /console``            the operator console (desktop browser)
    ``GET /js/*``, ``/css/*``   the pages' own scripts and styles
    ``GET /vendor/<pkg>/*``     three and urdf-loader built into the package (``webbuild.py``), else
                                from ``web/node_modules``; iwer (test emulator) from node_modules (no CDN)
    ``GET /robot/fetch.urdf``   the Fetch twin, generated from ardemo's MuJoCo model
    ``GET /robot/meshes/<f>``   its STL meshes, from gymnasium-robotics
    ``GET /api/health``         ``{"ok": true, "protocol": 1}``
    ``GET /api/state``          session state (what the console shows)
    ``GET /api/episodes``       the dataset's episode list
    ``POST /api/record``        ``{"action": "start"|"stop"|"discard", "session": id?}``
    ``GET /review``, ``/api/review/*``  the episode view and the review API (``review_api.py``)
    ``WS  /ws``                 the session protocol (``docs/protocol.md``)

Routes come in groups (:data:`ROUTE_GROUPS`: pages, robot, api, ws), mounted in one place by
:func:`create_app`; a new group is one function added there. Every request passes the Host check
(``guard.HostCheck``); ``/api/*`` (except health) and ``/ws`` pass :class:`~.guard.Guard`: Origin,
the pairing token when the run has one (``?token=`` or ``X-Ardemo-Token``; HTTP 403, a WebSocket is
refused before it opens, which browsers report as 1006), a token-failure rate limit (429), and for
POSTs a JSON content type or the token header (415).
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import logging
import re
import time
from pathlib import Path
from collections.abc import Callable, Sequence
from typing import Any

from starlette.applications import Starlette
from starlette.requests import Request
from starlette.responses import FileResponse, JSONResponse, PlainTextResponse, RedirectResponse, Response
from starlette.middleware import Middleware
from starlette.routing import BaseRoute, Mount, Route, WebSocketRoute
from starlette.staticfiles import StaticFiles
from starlette.websockets import WebSocket, WebSocketDisconnect

from ..errors import ArdemoError
from ..robot.assets import fetch_mesh_dir
from ..robot.urdf import fetch_urdf
from . import protocol as P
from .errors import CaptureFailed, SessionLost
from .guard import Guard, HostCheck
from .host import HeadsetClient, SessionHost
from .review_api import review_routes

log = logging.getLogger("ardemo.server")

WEB_DIR = Path(__file__).resolve().parent / "web"
NODE_MODULES = WEB_DIR / "node_modules"
BUILT_VENDOR = WEB_DIR / "vendor"
"""The pages' modules built into the package (``webbuild.py``, at wheel build time)."""
VENDOR_PACKAGES = ("three", "urdf-loader", "iwer")
"""npm packages served under ``/vendor/``: from the built-in copy, else ``web/node_modules``."""
PAGE_PACKAGES = ("three", "urdf-loader")
"""What the pages need (iwer is the test-only headset emulator)."""


def vendor_dir(pkg: str) -> Path:
    """Where ``/vendor/<pkg>/`` is served from: the package's built copy, else node_modules."""
    built = BUILT_VENDOR / pkg
    return built if (built / "package.json").is_file() else NODE_MODULES / pkg
_MESH_NAME = re.compile(r"^[A-Za-z0-9_.-]+\.stl$")
NO_CACHE = {"Cache-Control": "no-cache"}


def missing_vendor_packages() -> list[str]:
    """Packages the pages need that are neither built in nor installed by ``npm ci``."""
    return [p for p in PAGE_PACKAGES if not (vendor_dir(p) / "package.json").is_file()]


async def _receive(ws: WebSocket) -> str | bytes | None:
    """The next message's text (or bytes); raises WebSocketDisconnect when the peer left."""
    msg = await ws.receive()
    if msg["type"] == "websocket.disconnect":
        raise WebSocketDisconnect(msg.get("code", 1000))
    if msg.get("text") is not None:
        return msg["text"]
    return msg.get("bytes")


class Connection:
    """A WebSocket with a send lock (the reply path and the console pushes share it)."""

    def __init__(self, websocket: WebSocket) -> None:
        self.websocket = websocket
        self._lock = asyncio.Lock()
        self.closed = False

    async def send(self, obj: dict[str, Any]) -> bool:
        """Send one message; False if the socket is gone (never raises for a closed peer)."""
        if self.closed:
            return False
        try:
            async with self._lock:
                await self.websocket.send_text(P.dumps(obj))
            return True
        except (WebSocketDisconnect, RuntimeError, OSError):  # the peer went away mid-send
            self.closed = True
            return False

    async def close(self, code: int, reason: str = "") -> None:
        if self.closed:
            return
        self.closed = True
        with contextlib.suppress(RuntimeError, OSError):
            await self.websocket.close(code=code, reason=reason.encode()[:120].decode(errors="ignore"))


def json_response(obj: Any, status_code: int = 200) -> Response:
    """JSON with unknown numbers as null (never a 500 for a NaN)."""
    return Response(P.dumps(obj), status_code=status_code, media_type="application/json")


RouteGroup = Callable[[SessionHost, Guard], list[BaseRoute]]
"""A function returning one group of routes; API routes wrap their endpoints with
``guard.http(fn, mutating=...)`` (Origin, token, content type) and WebSocket routes call
``guard.check(ws)`` before accepting. Every route is behind the Host check."""


def api_error(exc: ArdemoError) -> Response:
    """The HTTP answer to a user error: 400 with one sentence."""
    return JSONResponse({"error": str(exc)}, status_code=400)


def page_routes(state: SessionHost, guard: Guard) -> list[BaseRoute]:
    """The headset page, the console page, their scripts and styles, the vendor modules."""

    def page(name: str):
        async def endpoint(request: Request) -> Response:
            missing = missing_vendor_packages()
            if missing:
                return PlainTextResponse(
                    f"The web vendor modules ({', '.join(missing)}) are not installed; run scripts/install_browser.sh "
                    f"(npm ci in {WEB_DIR}).",
                    status_code=503,
                )
            return FileResponse(WEB_DIR / name, media_type="text/html", headers=NO_CACHE)

        return endpoint

    async def index(request: Request) -> Response:
        q = request.url.query
        return RedirectResponse("/headset" + (f"?{q}" if q else ""), status_code=307)

    vendor = [Mount(f"/vendor/{p}", app=StaticFiles(directory=vendor_dir(p), check_dir=False), name=f"vendor-{p}") for p in VENDOR_PACKAGES]
    return [
        Route("/", index),
        Route("/headset", page("headset.html")),
        Route("/console", page("console.html")),
        Route("/review", page("episode.html")),  # the episode view (review_api.py)
        Mount("/js", app=StaticFiles(directory=WEB_DIR / "js"), name="js"),
        Mount("/css", app=StaticFiles(directory=WEB_DIR / "css"), name="css"),
        *vendor,
    ]


def robot_routes(state: SessionHost, guard: Guard) -> list[BaseRoute]:
    """The twin: a URDF generated from ardemo's MuJoCo model, and its STL meshes."""
    urdf_cache: dict[str, str] = {}
    mesh_dir = fetch_mesh_dir()

    async def urdf(request: Request) -> Response:
        if "urdf" not in urdf_cache:
            urdf_cache["urdf"] = await state.run(fetch_urdf, "meshes/")
        return Response(urdf_cache["urdf"], media_type="application/xml", headers=NO_CACHE)

    async def mesh(request: Request) -> Response:
        name = request.path_params["name"]
        path = mesh_dir / name
        if not _MESH_NAME.match(name) or not path.is_file():
            return PlainTextResponse(f"no mesh {name!r}", status_code=404)
        return FileResponse(path, media_type="model/stl", headers={"Cache-Control": "max-age=86400"})

    return [Route("/robot/fetch.urdf", urdf), Route("/robot/meshes/{name}", mesh)]


def api_routes(state: SessionHost, guard: Guard) -> list[BaseRoute]:
    """``/api/health``, ``/api/state``, ``/api/episodes``, ``POST /api/record``."""

    async def health(request: Request) -> Response:
        return JSONResponse({"ok": True, "protocol": P.PROTOCOL_VERSION, "task": state.config.task})

    async def api_state(request: Request) -> Response:
        return json_response(state.snapshot())

    async def api_episodes(request: Request) -> Response:
        eps = await state.run(state.episodes)
        return json_response({"episodes": eps, "episodes_version": state.episodes_version})

    async def api_record(request: Request) -> Response:
        try:
            body = json.loads(await request.body())
        except (json.JSONDecodeError, UnicodeDecodeError):
            return JSONResponse({"error": "the body must be JSON: {\"action\": \"start\"|\"stop\"|\"discard\"}."}, status_code=400)
        if not isinstance(body, dict):
            return JSONResponse({"error": "the body must be a JSON object."}, status_code=400)
        try:
            msg = P.parse_message({"type": "record", **body})
            client = state.find_headset(msg.session)
            return json_response(await state.record(client, msg.action, by="console"))
        except ArdemoError as exc:
            return api_error(exc)

    return [
        Route("/api/health", health),
        Route("/api/state", guard.http(api_state)),
        Route("/api/episodes", guard.http(api_episodes)),
        Route("/api/record", guard.http(api_record, mutating=True), methods=["POST"]),
    ]


def ws_routes(state: SessionHost, guard: Guard) -> list[BaseRoute]:
    """``/ws``: the session protocol of headsets and consoles (``docs/protocol.md``)."""

    async def ws_endpoint(ws: WebSocket) -> None:
        refusal = guard.check(ws)
        if refusal is not None:
            log.info("WebSocket refused (%d): %s", refusal.status, refusal.message)
            await ws.close(code=P.CLOSE_POLICY)  # before accept: the server answers HTTP 403
            return
        await ws.accept()
        conn = Connection(ws)
        try:
            text = await asyncio.wait_for(_receive(ws), timeout=state.config.hello_timeout_s)
            hello = P.parse_hello(P.decode(text))
        except asyncio.TimeoutError:
            await conn.send(P.error_json(f"no hello within {state.config.hello_timeout_s:g} s.", code="not_hello"))
            await conn.close(P.CLOSE_POLICY, "no hello")
            return
        except P.ProtocolError as exc:
            await conn.send(P.error_json(exc))
            await conn.close(exc.close or P.CLOSE_POLICY, exc.code)
            return
        except WebSocketDisconnect:
            return
        if hello.client == "headset":
            await headset_loop(ws, conn, hello)
        else:
            await console_loop(ws, conn, hello)

    async def headset_loop(ws: WebSocket, conn: Connection, hello: P.Hello) -> None:
        client_id = state.new_id("h")
        try:
            session = await state.open_session(client_id, hello.device)
        except ArdemoError as exc:
            await conn.send(P.error_json(str(exc), code="session_error"))
            await conn.close(P.CLOSE_POLICY, "session error")
            return
        peer = f"{ws.client.host}:{ws.client.port}" if ws.client else ""
        client = HeadsetClient(id=client_id, device=hello.device, app=hello.app, session=session, conn=conn, peer=peer)
        state.add_headset(client)
        log.info("headset %s connected (%s, %s)", client.id, hello.device, peer)
        try:
            await conn.send(state.welcome(client.id, "headset", session))
            while True:
                raw = await _receive(ws)
                t_recv = time.perf_counter()
                obj: dict[str, Any] | None = None
                try:
                    obj = P.decode(raw)
                    msg = P.parse_message(obj)
                except P.ProtocolError as exc:
                    client.errors += 1
                    seq = obj.get("seq") if isinstance(obj, dict) and type(obj.get("seq")) is int else None
                    await conn.send(P.error_json(exc, seq=seq))
                    if exc.close:
                        await conn.close(exc.close, exc.code)
                        return
                    continue
                try:
                    if isinstance(msg, P.FrameMsg):
                        reply = await state.handle_frame(client, msg, t_recv)
                    elif isinstance(msg, P.RecordMsg):
                        await state.record(client, msg.action, by="headset")
                        continue  # record() already sent record_state to this headset
                    elif isinstance(msg, P.CalibrationMsg):
                        reply = await state.calibrate(client, msg)
                    elif isinstance(msg, P.PingMsg):
                        reply = {"type": "pong", "t": msg.t, "server_time": time.time()}
                    else:  # pragma: no cover - parse_message returns one of the above
                        continue
                except P.ProtocolError as exc:
                    client.errors += 1
                    reply = P.error_json(exc)
                except SessionLost as exc:  # its worker died: this connection cannot go on
                    await conn.send(P.error_json(str(exc), code="session_lost"))
                    await conn.close(1011, "capture worker died")
                    return
                except CaptureFailed as exc:  # the solver raised on this frame: answer it, go on
                    client.errors += 1
                    reply = P.error_json(str(exc), code="capture_error", seq=getattr(msg, "seq", None))
                except ArdemoError as exc:
                    client.errors += 1
                    code = "record_error" if isinstance(msg, P.RecordMsg) else "capture_error"
                    reply = P.error_json(str(exc), code=code, seq=getattr(msg, "seq", None))
                if not await conn.send(reply):
                    return
        except WebSocketDisconnect:
            pass
        finally:
            eid = await state.end_session(client)
            log.info("headset %s disconnected%s", client.id, f"; take {eid} kept (incomplete)" if eid else "")

    async def console_loop(ws: WebSocket, conn: Connection, hello: P.Hello) -> None:
        state.consoles.add(conn)
        cid = state.new_id("c")
        period = 1.0 / max(0.5, float(state.config.console_hz))

        async def push() -> None:
            while not conn.closed:
                try:
                    snap = state.snapshot()
                except Exception:  # noqa: BLE001 - a failed snapshot skips one update, never ends them
                    log.exception("console state snapshot failed; the next one is tried in %.2f s", period)
                    snap = None
                if snap is not None and not await conn.send(snap):
                    return
                await asyncio.sleep(period)

        pusher = asyncio.create_task(push())
        try:
            await conn.send(state.welcome(cid, "console"))
            while True:
                raw = await _receive(ws)
                try:
                    obj = P.decode(raw)
                    msg = P.parse_message(obj)
                    if isinstance(msg, P.RecordMsg):
                        client = state.find_headset(msg.session)
                        reply = await state.record(client, msg.action, by="console")
                    elif isinstance(msg, P.PingMsg):
                        reply = {"type": "pong", "t": msg.t, "server_time": time.time()}
                    else:
                        raise P.ProtocolError(f"a console cannot send {obj['type']!r} messages.", code="not_allowed")
                except P.ProtocolError as exc:
                    await conn.send(P.error_json(exc))
                    if exc.close:
                        await conn.close(exc.close, exc.code)
                        return
                    continue
                except ArdemoError as exc:
                    reply = P.error_json(str(exc), code="record_error")
                await conn.send(reply)
        except WebSocketDisconnect:
            pass
        finally:
            state.consoles.discard(conn)
            conn.closed = True
            pusher.cancel()
            with contextlib.suppress(asyncio.CancelledError, Exception):
                await pusher

    return [WebSocketRoute("/ws", ws_endpoint)]


ROUTE_GROUPS: list[RouteGroup] = [page_routes, robot_routes, api_routes, review_routes, ws_routes]
"""Every route group of the app, mounted in this order (add a group here to extend the app)."""


def allowed_hosts(config: Any) -> list[str]:
    """Host names the server answers for: its bound address, loopback names, and when bound to
    all interfaces the machine's LAN addresses and host name."""
    import socket

    from .tls import local_addresses

    hosts = [config.host]
    if config.host in ("0.0.0.0", "::", ""):
        hosts += local_addresses()
        name = socket.gethostname()
        hosts += [name, f"{name}.local"]
    return hosts


def create_app(state: SessionHost, groups: Sequence[RouteGroup] | None = None) -> Starlette:
    """The Starlette app of one server process (all state lives in ``state``): the route groups
    (default :data:`ROUTE_GROUPS`) behind one :class:`~.guard.Guard`."""
    guard = Guard(allowed_hosts(state.config), state.token)
    routes = [r for group in (ROUTE_GROUPS if groups is None else groups) for r in group(state, guard)]

    @contextlib.asynccontextmanager
    async def lifespan(app: Starlette):
        yield
        await state.close_all()

    app = Starlette(routes=routes, lifespan=lifespan, middleware=[Middleware(HostCheck, guard=guard)])
    app.state.guard = guard
    return app
