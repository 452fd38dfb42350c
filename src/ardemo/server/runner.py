"""Run the live-capture server: the ASGI app on uvicorn plus the ROS-TCP endpoint, one process.

:func:`serve` is what ``ardemo serve`` calls: it binds the sockets, reports the URLs through
``on_ready`` (the CLI prints them and a QR code), serves until Ctrl-C / SIGTERM, then finalizes
every open take (marked incomplete) and returns a :class:`ServeSummary`.
:class:`LiveServer` runs the same thing in a background thread (tests, ``bench/live_load.py``).
"""

from __future__ import annotations

import asyncio
import contextlib
import io
import logging
import signal
import socket
import threading
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import uvicorn

from ..errors import ArdemoError
from .app import create_app, missing_vendor_packages
from .config import ServeConfig
from .host import SessionHost
from .sessions import freeze_heap
from .tls import Certificate, ensure_certificate, local_addresses

log = logging.getLogger("ardemo.server")

WS_MAX_SIZE = 1 << 20
"""uvicorn's frame limit; the protocol's own 64 KiB limit is enforced by the app (with an error
reply and close 1009); anything over 1 MiB is cut by uvicorn (close 1009, no reply)."""


@dataclass(frozen=True)
class ServerInfo:
    """Where the running server can be reached."""

    scheme: str
    host: str
    port: int
    url_host: str
    """The address to put in URLs (a LAN address when bound to 0.0.0.0)."""
    token: str | None
    certificate: Certificate | None
    ros_port: int | None
    warnings: tuple[str, ...] = ()
    other_hosts: tuple[str, ...] = ()
    """Further LAN addresses of this machine the server answers on (bound to all interfaces)."""

    def url_for(self, host: str, path: str = "/headset") -> str:
        """``path`` (with the token) at another address of this server."""
        h = f"[{host}]" if ":" in host else host
        return f"{self.scheme}://{h}:{self.port}{path}{self._q()}"

    def _q(self) -> str:
        return f"?token={self.token}" if self.token else ""

    @property
    def base_url(self) -> str:
        host = f"[{self.url_host}]" if ":" in self.url_host else self.url_host
        return f"{self.scheme}://{host}:{self.port}"

    @property
    def headset_url(self) -> str:
        return f"{self.base_url}/headset{self._q()}"

    @property
    def console_url(self) -> str:
        return f"{self.base_url}/console{self._q()}"

    @property
    def ws_url(self) -> str:
        ws = "wss" if self.scheme == "https" else "ws"
        host = f"[{self.url_host}]" if ":" in self.url_host else self.url_host
        return f"{ws}://{host}:{self.port}/ws{self._q()}"


@dataclass
class ServeSummary:
    """What a run recorded."""

    takes: list[str] = field(default_factory=list)
    """Episode ids saved during the run (headset and ROS-TCP takes), in order."""
    closed_open_takes: list[str] = field(default_factory=list)
    """Of those, the takes still open at shutdown (saved, marked incomplete)."""


def qr_text(data: str) -> str:
    """A QR code of ``data`` as terminal text (half-block characters), for the headset URL."""
    import qrcode

    qr = qrcode.QRCode(border=1, error_correction=qrcode.constants.ERROR_CORRECT_L)
    qr.add_data(data)
    qr.make(fit=True)
    out = io.StringIO()
    qr.print_ascii(out=out, invert=True)
    return out.getvalue()


def describe(info: ServerInfo) -> list[str]:
    """The lines ``ardemo serve`` prints when it is up: URLs, pairing, certificate, warnings."""
    lines = [f"headset page : {info.headset_url}", f"console      : {info.console_url}", f"websocket    : {info.ws_url}"]
    if info.host in ("0.0.0.0", "::", ""):
        lines.append(f"open on the headset: {info.headset_url} (this machine's LAN address; the QR code above is this URL)")
        for h in info.other_hosts:
            lines.append(f"also reachable : {info.url_for(h)}")
    if info.ros_port is not None:
        lines.append(f"ROS-TCP      : {info.url_host}:{info.ros_port} (Unity ROS-TCP-Connector)")
    if info.token:
        lines.append(f"pairing token: {info.token} (in the URLs above; connections without it are refused)")
    if info.certificate is not None:
        c = info.certificate
        lines.append(f"certificate  : {c.cert_path} ({'new' if c.created else 'reused'}; covers {', '.join(c.addresses)})")
        lines.append(f"SHA-256      : {c.fingerprint_sha256}")
        lines.append(
            "trust it once: open the headset URL in the headset's browser, check that the fingerprint shown by "
            "'certificate details' matches, then accept (see docs/headsets.md)."
        )
    if info.host in ("127.0.0.1", "localhost", "::1"):
        lines.append("loopback only: a Quest can reach it over USB with `adb reverse tcp:%d tcp:%d`; use --host for the lab network." % (info.port, info.port))
    lines.extend(f"warning: {w}" for w in info.warnings)
    return lines


class _QuietInvalidUtf8(logging.Filter):
    """uvicorn logs a client's invalid UTF-8 text frame (it closes 1007, see docs/protocol.md)
    with a traceback; a client's mistake is one line, not a server error."""

    def filter(self, record: logging.LogRecord) -> bool:
        if str(record.msg).startswith("Invalid UTF-8"):
            record.exc_info = None
            record.exc_text = None
            record.levelno, record.levelname = logging.INFO, "INFO"
            return logging.getLogger("uvicorn.error").isEnabledFor(logging.INFO)
        return True


_UTF8_FILTER = _QuietInvalidUtf8()


def _bind(host: str, port: int) -> socket.socket:
    family = socket.AF_INET6 if ":" in host else socket.AF_INET
    sock = socket.socket(family, socket.SOCK_STREAM)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    # Accepted sockets inherit TCP_NODELAY (Linux). Without it Nagle holds each small reply until
    # the headset's next frame carries the ACK: a frame of extra latency (~17 ms at 60 Hz).
    sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
    try:
        sock.bind((host, port))
    except OSError as exc:
        sock.close()
        raise ArdemoError(f"cannot listen on {host}:{port} ({exc.strerror or exc}).") from None
    sock.listen(128)
    sock.setblocking(False)
    return sock


def run_event_loop(main: Any) -> Any:
    """Run a coroutine to completion on uvloop where it is installed (libuv's event loop: each
    WebSocket message and worker reply costs less of the event loop's core than on asyncio's own
    loop), else on asyncio's."""
    try:
        import uvloop
    except ImportError:  # pragma: no cover - uvloop is a dependency on Linux and macOS
        return asyncio.run(main)
    with asyncio.Runner(loop_factory=uvloop.new_event_loop) as runner:
        return runner.run(main)


class LiveServer:
    """One server process's worth of state, app, sockets and ROS-TCP endpoint.

    Use :meth:`serve_forever` (blocking, the CLI) or :meth:`start` / :meth:`stop` (background
    thread, tests and benchmarks).
    """

    def __init__(self, config: ServeConfig) -> None:
        self.config = config
        self.state = SessionHost(config)
        self.app = create_app(self.state)
        self.certificate: Certificate | None = None
        try:
            if config.use_tls:
                self.certificate = ensure_certificate(config.host, config.cert_dir)
            self.sock = _bind(config.host, config.port)
        except BaseException:
            self.state.shutdown_executor()
            self.state.dataset.close()
            raise
        self.port = int(self.sock.getsockname()[1])
        self.ros = None
        self._uvicorn: uvicorn.Server | None = None
        self._thread: threading.Thread | None = None
        self._ready = threading.Event()
        self._error: BaseException | None = None
        self.summary = ServeSummary()
        self.info: ServerInfo | None = None
        self._tasks: set[asyncio.Task] = set()

    def _make_ros(self):
        if self.config.ros_tcp_port is None:
            return None
        from .rostcp import RosTcpServer

        return RosTcpServer(
            host=self.config.ros_host or self.config.host,
            port=self.config.ros_tcp_port,
            session_host=self.state,
            allow=list(self.config.ros_allow) or None,  # exactly these addresses; none given = loopback only
        )

    def _info(self) -> ServerInfo:
        c = self.config
        url_host = c.host
        others: tuple[str, ...] = ()
        warnings: list[str] = []
        if c.host in ("0.0.0.0", "::", ""):
            addrs = local_addresses()
            url_host = addrs[0] if addrs else "127.0.0.1"
            others = tuple(addrs[1:])
            if not addrs:
                warnings.append("no LAN address of this machine was found: headsets on the network cannot reach it; check its network connection.")
        missing = missing_vendor_packages()
        if missing:
            warnings.append(f"the web vendor modules ({', '.join(missing)}) are not installed: run scripts/install_browser.sh.")
        if not c.loopback and not c.use_tls:
            warnings.append(f"serving plain HTTP on {c.host}: headsets refuse WebXR on insecure origins.")
        if self.ros is not None:
            w = self.ros.warning()
            if w:
                warnings.append(w)
        return ServerInfo(
            scheme="https" if c.use_tls else "http",
            host=c.host,
            port=self.port,
            url_host=url_host,
            token=self.state.token,
            certificate=self.certificate,
            ros_port=None if self.ros is None else self.ros.port,
            warnings=tuple(warnings),
            other_hosts=others,
        )

    async def _main(self, on_ready: Callable[[ServerInfo], None] | None, install_signals: bool) -> None:
        c = self.config
        kwargs = {}
        if self.certificate is not None:
            kwargs = {"ssl_certfile": str(self.certificate.cert_path), "ssl_keyfile": str(self.certificate.key_path)}
        ucfg = uvicorn.Config(
            self.app,
            log_level="warning",
            lifespan="on",
            ws_max_size=WS_MAX_SIZE,
            ws_per_message_deflate=False,  # zlib cost ~0.8 ms a message on the event loop; frames are small
            timeout_graceful_shutdown=5,
            access_log=False,
            **kwargs,
        )
        server = uvicorn.Server(ucfg)
        logging.getLogger("uvicorn.error").addFilter(_UTF8_FILTER)  # after Config set up uvicorn's logging
        # Signals are ours, not uvicorn's: uvicorn re-raises a captured signal after its shutdown,
        # which for SIGTERM would kill the process before the ROS-TCP takes are finalized.
        server.capture_signals = contextlib.nullcontext  # type: ignore[method-assign]
        if install_signals:
            loop = asyncio.get_running_loop()

            def on_signal() -> None:
                if server.should_exit:
                    server.force_exit = True
                server.should_exit = True

            for sig in (signal.SIGINT, signal.SIGTERM):
                loop.add_signal_handler(sig, on_signal)
        self._uvicorn = server
        self.ros = self._make_ros()
        try:
            if c.ik_processes is not None and c.ik_processes > 0:
                await self.state.start_workers(c.ik_processes)
            if self.ros is not None:
                await self.ros.start()
                self.state.ros_port = self.ros.port
            self.info = self._info()
            freeze_heap()  # no full garbage collection rescans the set-up heap while serving
            serve_task = asyncio.create_task(server.serve(sockets=[self.sock]))
            while not server.started and not serve_task.done():
                await asyncio.sleep(0.01)
            if serve_task.done():
                serve_task.result()
                return
            if on_ready is not None:
                on_ready(self.info)
            self._ready.set()
            await serve_task
        finally:
            if self.ros is not None:
                await self.ros.stop()
            saved = await self.state.close_all()
            await self.state.stop_workers()
            self.summary.closed_open_takes.extend(saved)
            self.summary.takes[:] = list(dict.fromkeys(self.state.takes))
            self.state.shutdown_executor()
            self.state.dataset.close()
            self._ready.set()

    def serve_forever(self, on_ready: Callable[[ServerInfo], None] | None = None) -> ServeSummary:
        """Serve until Ctrl-C or SIGTERM; then finalize open takes and return the summary."""
        run_event_loop(self._main(on_ready, install_signals=True))
        return self.summary

    # -- background thread (tests, bench) ----------------------------------------------------------
    def start(self, timeout: float = 30.0) -> ServerInfo:
        """Serve in a daemon thread; returns once the server accepts connections."""

        def run() -> None:
            try:
                run_event_loop(self._main(None, install_signals=False))
            except BaseException as exc:  # noqa: BLE001 - reported to the starting thread
                self._error = exc
                self._ready.set()

        self._thread = threading.Thread(target=run, name="ardemo-server", daemon=True)
        self._thread.start()
        if not self._ready.wait(timeout):
            raise ArdemoError(f"the server did not start within {timeout:g} s.")
        if self._error is not None:
            raise self._error
        assert self.info is not None
        return self.info

    def stop(self, timeout: float = 30.0) -> ServeSummary:
        """Shut the background server down (as Ctrl-C would) and wait for it."""
        if self._uvicorn is not None:
            self._uvicorn.should_exit = True
        if self._thread is not None:
            self._thread.join(timeout)
        return self.summary


def serve(config: ServeConfig, on_ready: Callable[[ServerInfo], None] | None = None) -> ServeSummary:
    """Run ``ardemo serve``: the web app and the ROS-TCP endpoint until Ctrl-C (see module doc)."""
    return LiveServer(config).serve_forever(on_ready)
