"""`pip install` of the wheel is enough to serve the headset page (issue 8 §5): the wheel is built
from this tree, installed into a fresh virtual environment, and run there with no npm on PATH and
no node_modules anywhere it can see; the page loads in Chromium (modules, twin and welcome) and
every module it imports comes from the package."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import sysconfig
import venv
from pathlib import Path

import pytest

pytestmark = [pytest.mark.slow, pytest.mark.browser, pytest.mark.timeout(600)]

ROOT = Path(__file__).resolve().parents[1]
SERVE = """
import sys
from pathlib import Path
import ardemo.server.app as app
assert "site-packages" in str(app.WEB_DIR) and not app.NODE_MODULES.exists(), app.WEB_DIR
from ardemo.server.config import ServeConfig
from ardemo.server.runner import LiveServer
srv = LiveServer(ServeConfig(dataset=Path(sys.argv[1]), task="reach3", port=0, ros_tcp_port=None, ik_processes=0))
srv.serve_forever(lambda info: print("PORT", info.port, flush=True))
"""


def test_the_installed_wheel_serves_the_headset_page_without_npm(tmp_path, browser):
    if not (ROOT / "src/ardemo/server/web/node_modules/three/package.json").is_file():
        pytest.fail("npm ci has not run in src/ardemo/server/web (scripts/install_browser.sh): the wheel cannot be built with its pages")
    wheels = tmp_path / "wheels"
    subprocess.run(
        [sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-q", "-w", str(wheels), str(ROOT)],
        check=True, cwd=tmp_path, timeout=300,
    )
    (wheel,) = wheels.glob("ardemo-*.whl")
    env_dir = tmp_path / "venv"
    venv.EnvBuilder(with_pip=False).create(env_dir)
    py = env_dir / "bin" / "python"
    site = Path(subprocess.run([py, "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"], capture_output=True, text=True, check=True).stdout.strip())
    # ardemo's dependencies come from this test's environment (a path entry: its .pth files, among
    # them this tree's editable install, are not run); ardemo itself only from the wheel
    (site / "deps.pth").write_text(sysconfig.get_paths()["purelib"] + "\n")
    subprocess.run([sys.executable, "-m", "pip", "install", "--no-deps", "-q", "--target", str(site), str(wheel)], check=True, timeout=300)
    assert (site / "ardemo/server/web/vendor/three/build/three.module.js").is_file()
    path = os.pathsep.join(p for p in os.environ["PATH"].split(os.pathsep) if not (Path(p) / "npm").exists())
    assert shutil.which("npm", path=path) is None
    proc = subprocess.Popen([py, "-c", SERVE, str(tmp_path / "ds")], stdout=subprocess.PIPE, text=True, cwd=tmp_path, env={**os.environ, "PATH": path})
    try:
        line = proc.stdout.readline()
        assert line.startswith("PORT"), line
        port = int(line.split()[1])
        from ardemo.server.testing import new_context

        ctx = new_context(browser)
        page = ctx.new_page()
        failed: list[str] = []
        page.on("requestfailed", lambda r: failed.append(r.url))
        page.on("response", lambda r: failed.append(f"{r.status} {r.url}") if r.status >= 400 else None)
        page.goto(f"http://127.0.0.1:{port}/headset")
        page.wait_for_function("window.__ardemo && window.__ardemo.ready", timeout=120_000)
        modules = page.evaluate("performance.getEntriesByType('resource').map(e => e.name).filter(n => n.includes('/vendor/'))")
        ctx.close()
        assert not failed, failed
        assert any(m.endswith("/vendor/three/build/three.module.js") for m in modules), modules
        assert any("urdf-loader" in m for m in modules), modules
    finally:
        proc.terminate()
        proc.wait(30)
