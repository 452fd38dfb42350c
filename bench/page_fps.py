"""Frame rate of the headset page against a bare WebXR page, same browser, same IWER, same run.

Both pages run an emulated Quest 3 (IWER) with tracked hands in headless Chromium (the flags of
``ardemo.server.testing``) against one real server on 127.0.0.1:

* ``bare``: three.js + IWER, an ``immersive-ar`` session with hand tracking, an empty scene, a
  render loop that reads the 25 right-hand joint poses and draws nothing else;
* ``headset``: the real page (``/headset?emulate=quest3``): the Fetch twin, the hand, the gripper,
  the buttons and labels, the stream to the server and the twin updated from its replies.

Each page runs alone for ``--seconds`` after a warm-up, alternating ``--rounds`` times, so a busy
machine slows both alike; the XR frames per second of each, and the ratio headset / bare, are
printed. The issue's goal: the headset page at >= 80 % of the bare page's frame rate.

    .venv/bin/python bench/page_fps.py [--seconds 8] [--rounds 2]
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

from rich.console import Console
from rich.table import Table

from ardemo.server.config import ServeConfig
from ardemo.server.runner import LiveServer
from ardemo.server.testing import HeadsetDriver, launch_browser, new_context

BARE = """<!doctype html><html><head><meta charset="utf-8">
<script type="importmap">{"imports": {"three": "/vendor/three/build/three.module.js", "iwer": "/vendor/iwer/build/iwer.module.js"}}</script>
</head><body><canvas id="view"></canvas><script type="module">
import * as THREE from 'three';
import * as IWER from 'iwer';
const device = new IWER.XRDevice(IWER.metaQuest3);
device.installRuntime({ forceInstall: true });
device.primaryInputMode = 'hand';
window.__iwer = device;
const renderer = new THREE.WebGLRenderer({ canvas: document.getElementById('view'), antialias: true, alpha: true });
renderer.setSize(640, 480);
renderer.xr.enabled = true;
const scene = new THREE.Scene();
const camera = new THREE.PerspectiveCamera(70, 640 / 480, 0.01, 20);
window.__frames = 0;
renderer.setAnimationLoop((time, frame) => {
  if (frame) {
    window.__frames += 1;
    const ref = renderer.xr.getReferenceSpace();
    for (const src of frame.session.inputSources) {
      if (src.hand && src.handedness === 'right') for (const space of src.hand.values()) frame.getJointPose(space, ref);
    }
  }
  renderer.render(scene, camera);
});
window.__enter = async () => {
  const s = await navigator.xr.requestSession('immersive-ar', { requiredFeatures: ['hand-tracking'], optionalFeatures: ['local-floor'] });
  renderer.xr.setReferenceSpaceType('local-floor');
  await renderer.xr.setSession(s);
  return true;
};
window.__ready = true;
</script></body></html>"""


def fps(page, counter: str, seconds: float) -> float:
    n0, t0 = page.evaluate(counter), time.perf_counter()
    time.sleep(seconds)
    return (page.evaluate(counter) - n0) / (time.perf_counter() - t0)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=8.0)
    ap.add_argument("--rounds", type=int, default=2)
    args = ap.parse_args()
    from playwright.sync_api import sync_playwright

    tmp = Path(tempfile.mkdtemp(prefix="ardemo-page-fps-"))
    srv = LiveServer(ServeConfig(dataset=tmp / "ds", task="reach3", port=0, ros_tcp_port=None, ik_processes=0))
    info = srv.start()
    base = f"http://127.0.0.1:{info.port}"
    results: dict[str, list[float]] = {"bare": [], "headset": []}
    try:
        with sync_playwright() as p:
            browser = launch_browser(p)
            for _ in range(args.rounds):
                ctx = new_context(browser)
                ctx.route(f"{base}/bench-bare", lambda route: route.fulfill(status=200, content_type="text/html", body=BARE))
                page = ctx.new_page()
                page.goto(f"{base}/bench-bare")
                page.wait_for_function("window.__ready === true", timeout=60_000)
                page.evaluate("window.__enter()")
                page.wait_for_function("window.__frames > 30", timeout=60_000)
                results["bare"].append(fps(page, "window.__frames", args.seconds))
                ctx.close()

                ctx = new_context(browser)
                h = HeadsetDriver(ctx, f"{base}/headset")
                h.wait_ready(60)
                h.enter_xr()
                h.set_hand((0.05, 1.0, -0.4))
                h.wait_frames(30, 60)
                results["headset"].append(fps(h.page, "window.__ardemo.stats.xrFrames", args.seconds))
                ctx.close()
            browser.close()
    finally:
        srv.stop()
    console = Console(width=120)
    table = Table(title=f"XR frames per second, emulated Quest 3 (IWER) in headless Chromium, {args.seconds:g} s x {args.rounds} rounds")
    for col in ("page", *[f"round {i + 1}" for i in range(args.rounds)], "mean"):
        table.add_column(col, justify="right")
    for name, v in results.items():
        table.add_row(name, *[f"{x:.1f}" for x in v], f"{sum(v) / len(v):.1f}")
    console.print(table)
    ratio = (sum(results["headset"]) / len(results["headset"])) / max(1e-9, sum(results["bare"]) / len(results["bare"]))
    console.print(f"headset / bare = {ratio:.2f} (goal >= 0.80)")


if __name__ == "__main__":
    main()
