"""Drive the headset page in headless Chromium with an emulated Quest 3 (IWER): for tests and demos.

The page is loaded with ``?emulate=quest3``, which makes it import Meta's IWER from the server's
``node_modules`` and install it as the WebXR runtime; :class:`HeadsetDriver` then moves the
emulated right hand and pinches through IWER's remote-control API, and records every protocol
message the page sends and receives (Playwright's WebSocket events), so a test can compare what
the server answered with what the page shows. Requires ``scripts/install_browser.sh`` (Debian
chromium + ``npm ci``); Playwright's own browser download is not used.
"""

from __future__ import annotations

import json
import os
import shutil
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from .app import missing_vendor_packages, vendor_dir

CHROMIUM_ARGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
]


def chromium_path() -> str | None:
    """The Chromium executable: ``$ARDEMO_CHROMIUM`` or Debian's ``/usr/bin/chromium``."""
    p = os.environ.get("ARDEMO_CHROMIUM") or shutil.which("chromium") or "/usr/bin/chromium"
    return p if Path(p).is_file() else None


def browser_problem() -> str | None:
    """Why the browser tests cannot run here (None when they can)."""
    if chromium_path() is None:
        return "Chromium is not installed; run scripts/install_browser.sh."
    missing = missing_vendor_packages() + ([] if (vendor_dir("iwer") / "package.json").is_file() else ["iwer"])
    if missing:
        return f"the web vendor modules {missing} are not installed; run scripts/install_browser.sh."
    try:
        import playwright.sync_api  # noqa: F401
    except ImportError:
        return "playwright is not installed; pip install -e '.[dev]'."
    return None


@dataclass
class WsLog:
    """Protocol messages seen on the page's session WebSocket."""

    sent: list[dict[str, Any]] = field(default_factory=list)
    received: list[dict[str, Any]] = field(default_factory=list)
    closed: list[str] = field(default_factory=list)

    def feedback(self) -> dict[int, dict[str, Any]]:
        return {m["seq"]: m for m in self.received if m.get("type") == "feedback"}

    def frames(self) -> dict[int, dict[str, Any]]:
        return {m["seq"]: m for m in self.sent if m.get("type") == "frame"}

    def of_type(self, kind: str, received: bool = True) -> list[dict[str, Any]]:
        return [m for m in (self.received if received else self.sent) if m.get("type") == kind]


def launch_browser(playwright: Any) -> Any:
    """Headless Debian Chromium (a fresh temporary profile) with the flags WebXR emulation needs.

    Give each page its own ``browser.new_context()`` (:func:`new_context`): a page that shares a
    window with another is a background tab, and background tabs get no animation (XR) frames.
    """
    exe = chromium_path()
    if exe is None:
        raise RuntimeError("Chromium is not installed; run scripts/install_browser.sh.")
    return playwright.chromium.launch(executable_path=exe, args=CHROMIUM_ARGS, headless=True)


def new_context(browser: Any, viewport: tuple[int, int] = (640, 480)) -> Any:
    """A browser context (its own window) of the given viewport size."""
    return browser.new_context(viewport={"width": viewport[0], "height": viewport[1]})


class HeadsetDriver:
    """One headset page with an emulated Quest 3 and tracked hands."""

    def __init__(self, context: Any, url: str, emulate: str = "quest3") -> None:
        self.page = context.new_page()
        self.log = WsLog()
        self.page_errors: list[str] = []
        self.hand_pos: tuple[float, float, float] | None = None
        self.page.on("pageerror", lambda e: self.page_errors.append(str(e)))
        self.page.on("websocket", self._on_ws)
        sep = "&" if "?" in url else "?"
        self.page.goto(f"{url}{sep}emulate={emulate}")

    def _on_ws(self, ws: Any) -> None:
        def parse(payload: Any) -> dict[str, Any] | None:
            try:
                return json.loads(payload)
            except (TypeError, ValueError):
                return None

        ws.on("framesent", lambda p: (m := parse(p)) is not None and self.log.sent.append(m))
        ws.on("framereceived", lambda p: (m := parse(p)) is not None and self.log.received.append(m))
        ws.on("close", lambda _ws: self.log.closed.append(ws.url))

    # -- page state ----------------------------------------------------------------------------
    def js(self, expr: str, arg: Any = None) -> Any:
        return self.page.evaluate(expr, arg)

    def wait(self, expr: str, timeout: float = 20.0) -> None:
        self.page.wait_for_function(expr, timeout=timeout * 1000)

    def wait_ready(self, timeout: float = 30.0) -> None:
        self.wait("window.__ardemo && window.__ardemo.ready", timeout)

    def enter_xr(self) -> str:
        mode = self.js("window.__ardemo.enterXR()")
        self.wait("window.__ardemo.stats.sent > 2")
        return mode

    def stats(self) -> dict[str, Any]:
        return self.js("window.__ardemo.stats")

    def wait_frames(self, n: int, timeout: float = 20.0) -> None:
        """Wait until ``n`` more frames have been answered."""
        start = self.js("window.__ardemo.stats.replies")
        self.wait(f"window.__ardemo.stats.replies >= {start + n}", timeout)

    # -- the emulated hand ---------------------------------------------------------------------
    def dispatch(self, method: str, params: dict[str, Any]) -> Any:
        return self.js("([m, p]) => window.__iwer.remote.dispatch(m, p)", [method, params])

    def set_hand(self, position: tuple[float, float, float], orientation: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 1.0)) -> None:
        """Put the right hand's origin at ``position`` (IWER world = local-floor, m), x,y,z,w."""
        x, y, z = position
        qx, qy, qz, qw = orientation
        self.hand_pos = (float(x), float(y), float(z))
        self.dispatch("set_transform", {"device": "hand-right", "position": {"x": x, "y": y, "z": z}, "orientation": {"x": qx, "y": qy, "z": qz, "w": qw}})

    def look_at(self, target: tuple[float, float, float]) -> None:
        """Turn the emulated headset (its position kept) to look at ``target`` (IWER world, m)."""
        x, y, z = target
        self.dispatch("look_at", {"device": "headset", "target": {"x": x, "y": y, "z": z}})

    def pinch(self, value: float) -> None:
        """IWER pinch value 0 (open, thumb–index ≈ 9.4 cm) .. 1 (closed, ≈ 0.2 cm)."""
        self.dispatch("set_select_value", {"device": "hand-right", "value": float(value)})

    def set_tracked(self, tracked: bool) -> None:
        """Tracking loss (False) and recovery (True) of the right hand."""
        self.js("(v) => { window.__iwer.hands.right.connected = v; }", bool(tracked))

    def last_sent_joints(self) -> list[list[float]] | None:
        frames = [m for m in self.log.sent if m.get("type") == "frame" and m["hand"].get("tracked")]
        return frames[-1]["hand"]["joints"] if frames else None

    def settle(self, frames: int = 4, timeout: float = 20.0) -> None:
        """Let a remote call apply and a few frames reach the server and come back."""
        self.wait_frames(frames, timeout)

    def pinch_offset(self) -> list[float]:
        """Pinch midpoint minus the hand origin (m), from the last frames sent (hand at rest)."""
        j = self.last_sent_joints()
        assert j is not None and self.hand_pos is not None, "no tracked frame sent yet"
        return [(j[4][i] + j[9][i]) / 2 - self.hand_pos[i] for i in range(3)]

    def screenshot(self, path: Path) -> Path:
        path.parent.mkdir(parents=True, exist_ok=True)
        self.page.screenshot(path=str(path))
        return path


def copy_artefact(src: Path, name: str) -> Path:
    """Copy a test artefact (screenshot) to ``out/screenshots/`` of the repository (git-ignored)."""
    root = Path(__file__).resolve().parents[3]
    dest = root / "out" / "screenshots" / name
    dest.parent.mkdir(parents=True, exist_ok=True)
    shutil.copyfile(src, dest)
    return dest


def wait_until(fn, timeout: float = 10.0, interval: float = 0.05) -> Any:
    """Poll ``fn`` until it returns a truthy value (returned) or ``timeout`` s pass (None)."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        v = fn()
        if v:
            return v
        time.sleep(interval)
    return None
