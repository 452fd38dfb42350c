"""After STOP the headset page replays the take on the twin in place and offers ACCEPT / REDO as
pinchable buttons (emulated Quest 3, IWER): ACCEPT accepts the take; REDO rejects it ("redo") and
starts a new take. The live server computed the take's quality flags when it ended."""

from __future__ import annotations

import numpy as np
import pytest

from ardemo.server.config import ServeConfig
from ardemo.server.runner import LiveServer
from ardemo.server.testing import HeadsetDriver, copy_artefact, new_context, wait_until

pytestmark = [pytest.mark.browser, pytest.mark.slow, pytest.mark.timeout(240)]

P0 = np.array([0.0, 0.78, -0.42])  # hand origin, IWER world = local-floor (m)


@pytest.fixture()
def server(tmp_path):
    srv = LiveServer(ServeConfig(dataset=tmp_path / "ds", task="reach3", port=0, ros_tcp_port=None, operator="tester"))
    srv.start()
    yield srv
    srv.stop()


def _press(h: HeadsetDriver, where: list[float], closed_offset: np.ndarray) -> None:
    """Pinch with the closed-pinch point on ``where`` (IWER world, m)."""
    h.set_hand(tuple(np.asarray(where) - closed_offset))
    h.settle(3)
    h.pinch(1.0)
    h.settle(3)
    h.pinch(0.0)
    h.settle(3)


def _take(h: HeadsetDriver, closed_off: np.ndarray, start: bool = True) -> str:
    """Record a short take with one pinch in it (REC, three hand positions, STOP); its id."""
    if start:
        _press(h, h.js("window.__ardemo.buttonWorld('record')"), closed_off)
        h.wait("window.__ardemo.recording === true")
    for dx, pinch in ((0.0, 0.0), (0.06, 1.0), (0.1, 0.0)):
        h.set_hand(tuple(P0 + [dx, 0.0, 0.0]))
        h.pinch(pinch)
        h.settle(6)
    eid = h.js("window.__ardemo.episode")
    _press(h, h.js("window.__ardemo.buttonWorld('record')"), closed_off)
    h.wait("window.__ardemo.recording === false")
    return eid


def test_headset_replays_the_take_and_accepts_or_redoes_it(server, browser, tmp_path):
    ds = server.state.dataset
    h = HeadsetDriver(new_context(browser), server.info.headset_url)
    h.wait_ready()
    h.wait("window.__takeReview && window.__takeReview.ready === true")
    h.enter_xr()
    h.set_hand(tuple(P0))
    h.settle()
    h.pinch(1.0)
    h.settle()
    closed_off = np.array(h.pinch_offset())
    h.pinch(0.0)
    h.settle()

    first = _take(h, closed_off)
    h.wait(f"window.__takeReview.state === 'replaying' && window.__takeReview.episode === '{first}'")
    assert h.js("window.__ardemo.robot.visible") is False  # the replay twin stands in for the live one
    ep = ds.load(first)
    # the replay twin moves through the recorded joints (read together, in one frame)
    seen = set()
    for _ in range(12):
        idx, joints = h.js("[window.__takeReview.index, window.__takeReview.ghostJoints()]")
        assert np.allclose(joints, ep.joints[idx], atol=1e-6)
        seen.add(idx)
        h.settle(2)
    assert len(seen) >= 4
    grips = set()
    h.wait("window.__takeReview.replays >= 1", timeout=30)  # it loops
    for _ in range(30):
        grips.add(h.js("window.__takeReview.gripper"))
        if grips == {0, 1}:
            break
        h.settle(2)
    assert grips == {0, 1} and set(np.unique(ep.gripper)) == {0, 1}  # the gripper closes and opens
    shot = h.screenshot(tmp_path / "review_take.png")
    copy_artefact(shot, "headset_take_review.png")

    # the server's end-of-take hook stored the quality flags
    assert wait_until(lambda: "quality" in next(r for r in ds.catalog() if r.id == first).metrics, 30)

    _press(h, h.js("window.__takeReview.buttonWorld('accept')"), closed_off)
    h.wait("window.__takeReview.decision === 'accept' && window.__takeReview.state === 'done'")
    assert ds.load(first).meta.verdict == "accepted" and ds.load(first).meta.verdict_by == "headset"
    assert h.js("window.__ardemo.robot.visible") is True

    second = _take(h, closed_off)
    h.wait(f"window.__takeReview.state === 'replaying' && window.__takeReview.episode === '{second}'")
    _press(h, h.js("window.__takeReview.buttonWorld('redo')"), closed_off)
    h.wait("window.__takeReview.decision === 'redo'")
    h.wait("window.__ardemo.recording === true")  # REDO started a new take
    meta = ds.load(second).meta
    assert meta.verdict == "rejected" and meta.verdict_reason == "redo"
    third = _take(h, closed_off, start=False)
    assert third not in (first, second) and wait_until(lambda: third in ds.ids(), 10)
    assert ds.load(third).meta.verdict is None
    assert h.page_errors == [] and h.js("window.__takeReview.errors") == []
