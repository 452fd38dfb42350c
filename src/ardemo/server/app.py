"""The ASGI app (Starlette): pages, vendor modules, the twin's URDF and meshes, JSON endpoints and
the session WebSocket.

Routes:
    ``GET /headset``            the headset page (WebXR immersive-ar with hand tracking)
    ``GET /console``            the operator console (desktop browser)
    ``GET /js/*``, ``/css/*``   the pages' own scripts and styles
    ``GET /vendor/<pkg>/*``     three, urdf-loader and iwer from ``web/node_modules`` (no CDN)
    ``GET /robot/fetch.urdf``   the Fetch twin, generated from ardemo's MuJoCo model
    ``GET /robot/meshes/<f>``   its STL meshes, from gymnasium-robotics
    ``GET /api/health``         ``{"ok": true, "protocol": 1}``
    ``GET /api/state``          session state (what the console shows)
    ``GET /api/episodes``       the dataset's episode list
    ``POST /api/record``        ``{"action": "start"|"stop"|"discard", "session": id?}``
    ``WS  /ws``                 the session protocol (``docs/protocol.md``)

When the run has a pairing token, ``/api/*`` and ``/ws`` require it (``?token=`` or the header
``X-Ardemo-Token``): HTTP 403 without it, and a WebSocket is refused before it opens (HTTP 403,
which browsers report as close code 1006; clients that get as far as an open socket get 1008).
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import re
import time
from pathlib import Path
from typing import Any

from starlette.applications import Starlette
from starlette.requests import Request
from starlette.responses import FileResponse, JSONResponse, PlainTextResponse, RedirectResponse, Response
from starlette.routing import Mount, Route, WebSocketRoute
from starlette.staticfiles import StaticFiles
from starlette.websockets import WebSocket, WebSocketDisconnect

from ..errors import ArdemoError
from ..robot.assets import fetch_mesh_dir
from ..robot.urdf import fetch_urdf
from . import protocol as P
from .hub import Connection, HeadsetClient, ServerState
from .review_api import review_routes
from .workers import WorkerDied

log = logging.getLogger("ardemo.server")

WEB_DIR = Path(__file__).resolve().parent / "web"
NODE_MODULES = WEB_DIR / "node_modules"
VENDOR_PACKAGES = ("three", "urdf-loader", "iwer")
"""npm packages served under ``/vendor/`` (installed by ``npm ci`` in ``web/``)."""
_MESH_NAME = re.compile(r"^[A-Za-z0-9_.-]+\.stl$")
NO_CACHE = {"Cache-Control": "no-cache"}


def missing_vendor_packages() -> list[str]:
    """Vendor packages that ``npm ci`` has not installed yet (the pages cannot load without them)."""
    return [p for p in VENDOR_PACKAGES if not (NODE_MODULES / p / "package.json").is_file()]


def _token_of(request: Request | WebSocket) -> str | None:
    return request.query_params.get("token") or request.headers.get("x-ardemo-token")


async def _receive(ws: WebSocket) -> str | bytes | None:
    """The next message's text (or bytes); raises WebSocketDisconnect when the peer left."""
    msg = await ws.receive()
    if msg["type"] == "websocket.disconnect":
        raise WebSocketDisconnect(msg.get("code", 1000))
    if msg.get("text") is not None:
        return msg["text"]
    return msg.get("bytes")


def create_app(state: ServerState) -> Starlette:
    """The Starlette app of one server process (all state lives in ``state``)."""
    urdf_cache: dict[str, str] = {}
    mesh_dir = fetch_mesh_dir()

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

    async def urdf(request: Request) -> Response:
        if "urdf" not in urdf_cache:
            urdf_cache["urdf"] = await asyncio.get_running_loop().run_in_executor(state.executor, fetch_urdf, "meshes/")
        return Response(urdf_cache["urdf"], media_type="application/xml", headers=NO_CACHE)

    async def mesh(request: Request) -> Response:
        name = request.path_params["name"]
        path = mesh_dir / name
        if not _MESH_NAME.match(name) or not path.is_file():
            return PlainTextResponse(f"no mesh {name!r}", status_code=404)
        return FileResponse(path, media_type="model/stl", headers={"Cache-Control": "max-age=86400"})

    def guarded(fn):
        async def endpoint(request: Request) -> Response:
            if not state.authorized(_token_of(request)):
                return JSONResponse({"error": "a valid pairing token is required (the ?token= of the printed URL)."}, status_code=403)
            try:
                return await fn(request)
            except ArdemoError as exc:
                return JSONResponse({"error": str(exc)}, status_code=400)

        return endpoint

    async def health(request: Request) -> Response:
        return JSONResponse({"ok": True, "protocol": P.PROTOCOL_VERSION, "task": state.config.task})

    async def api_state(request: Request) -> Response:
        return JSONResponse(state.snapshot())

    async def api_episodes(request: Request) -> Response:
        eps = await state.run(state.episodes)
        return JSONResponse({"episodes": eps, "episodes_version": state.episodes_version})

    async def api_record(request: Request) -> Response:
        try:
            body = await request.json()
        except ValueError:
            return JSONResponse({"error": "the body must be JSON: {\"action\": \"start\"|\"stop\"|\"discard\"}."}, status_code=400)
        if not isinstance(body, dict):
            return JSONResponse({"error": "the body must be a JSON object."}, status_code=400)
        try:
            msg = P.parse_message({"type": "record", **body})
        except P.ProtocolError as exc:
            return JSONResponse({"error": str(exc)}, status_code=400)
        client = state.find_headset(msg.session)
        return JSONResponse(await state.record(client, msg.action, by="console"))

    # -- the WebSocket ---------------------------------------------------------------------------
    async def ws_endpoint(ws: WebSocket) -> None:
        if not state.authorized(_token_of(ws)):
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
                except WorkerDied as exc:  # its session is gone: this connection cannot go on
                    await conn.send(P.error_json(str(exc), code="session_lost"))
                    await conn.close(1011, "capture worker died")
                    return
                except ArdemoError as exc:
                    client.errors += 1
                    code = "record_error" if isinstance(msg, P.RecordMsg) else "capture_error"
                    reply = P.error_json(str(exc), code=code, seq=getattr(msg, "seq", None))
                except ValueError as exc:  # e.g. a degenerate target the IK refuses
                    client.errors += 1
                    reply = P.error_json(f"the frame could not be processed: {exc}", code="capture_error", seq=getattr(msg, "seq", None))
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
                if not await conn.send(state.snapshot()):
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

    @contextlib.asynccontextmanager
    async def lifespan(app: Starlette):
        yield
        await state.close_all()

    vendor = [Mount(f"/vendor/{p}", app=StaticFiles(directory=NODE_MODULES / p, check_dir=False), name=f"vendor-{p}") for p in VENDOR_PACKAGES]
    routes = [
        Route("/", index),
        Route("/headset", page("headset.html")),
        Route("/console", page("console.html")),
        Route("/review", page("episode.html")),  # the episode view (review_api.py)
        *review_routes(state),
        Route("/robot/fetch.urdf", urdf),
        Route("/robot/meshes/{name}", mesh),
        Route("/api/health", health),
        Route("/api/state", guarded(api_state)),
        Route("/api/episodes", guarded(api_episodes)),
        Route("/api/record", guarded(api_record), methods=["POST"]),
        WebSocketRoute("/ws", ws_endpoint),
        Mount("/js", app=StaticFiles(directory=WEB_DIR / "js"), name="js"),
        Mount("/css", app=StaticFiles(directory=WEB_DIR / "css"), name="css"),
        *vendor,
    ]
    return Starlette(routes=routes, lifespan=lifespan)
