"""End to end: the headset page in headless Chromium with an emulated Quest 3 (IWER) records a take.

The test moves the emulated right hand along a known path, pinches, loses tracking, and presses
the floating REC / STOP button with a pinch; then it checks the episode the server wrote against
the hand path mapped into the robot base frame, and the twin on the page against the server's
IK replies.
"""

from __future__ import annotations

import numpy as np
import pytest

from ardemo.hands.calibration import default_headset_calibration
from ardemo.robot.kinematics import FetchKinematics
from ardemo.server.config import ServeConfig
from ardemo.server.runner import LiveServer
from ardemo.server.testing import HeadsetDriver, copy_artefact, new_context, wait_until
from ardemo.transforms import transform_points

pytestmark = [pytest.mark.browser, pytest.mark.slow, pytest.mark.timeout(180)]

P0 = np.array([0.0, 0.78, -0.42])  # hand origin, IWER world = local-floor (m)
DX = np.array([0.12, 0.0, 0.0])  # headset +x = the user's right = robot base +y
DY = np.array([0.0, 0.10, 0.0])  # headset +y = up = robot base +z


@pytest.fixture()
def server(tmp_path):
    srv = LiveServer(ServeConfig(dataset=tmp_path / "ds", task="reach3", port=0, ros_tcp_port=None, operator="tester"))
    srv.start()
    yield srv
    srv.stop()


def _pinch_mid(rows) -> np.ndarray:
    j = np.asarray(rows, dtype=np.float64)
    return 0.5 * (j[4, :3] + j[9, :3])


def _press(h: HeadsetDriver, button: str, closed_offset: np.ndarray) -> None:
    """Pinch the floating button: the closed-pinch point lands on it."""
    b = np.array(h.js(f"window.__ardemo.buttonWorld('{button}')"))
    h.set_hand(tuple(b - closed_offset))
    h.settle(3)
    h.pinch(1.0)
    h.settle(3)
    h.pinch(0.0)
    h.settle(3)


_ARRIVED = (
    "(() => { const f = window.__ardemo.lastFeedback;"
    " if (!f || !f.achieved || !f.target) return false;"
    " const a = f.achieved.position, t = f.target.position;"
    " return Math.hypot(a[0] - t[0], a[1] - t[1], a[2] - t[2]) < 0.002; })()"
)
"""JS: the last reply's FK (achieved) is within 2 mm of its target."""


def _dwell(h, frames: int = 12) -> None:
    """Let the new hand pose reach the server, wait for the arm to arrive there, then stay."""
    h.settle(3)
    h.wait(_ARRIVED, timeout=30)
    h.settle(frames)


def _end_of_longest_run(mask: np.ndarray) -> int:
    """Index of the last True in the longest run of consecutive Trues."""
    edges = np.flatnonzero(np.diff(np.concatenate([[0], mask.astype(np.int8), [0]])))
    starts, ends = edges[::2], edges[1::2]
    k = int(np.argmax(ends - starts))
    return int(ends[k] - 1)


def test_headset_page_records_the_hand_path(server, browser, tmp_path):
    h = HeadsetDriver(new_context(browser), server.info.headset_url)
    h.wait_ready()
    assert h.enter_xr() == "immersive-ar"
    status = h.dispatch("get_session_status", {})
    assert "hand-tracking" in status["enabledFeatures"]

    # Measure where the pinch point sits relative to the hand origin, open and closed.
    h.set_hand(tuple(P0))
    h.settle()
    open_off = np.array(h.pinch_offset())
    h.pinch(1.0)
    h.settle()
    closed_off = np.array(h.pinch_offset())
    h.pinch(0.0)
    h.settle()
    assert np.linalg.norm(open_off - closed_off) > 0.02  # the fingers really moved

    # REC with a pinch on the floating button.
    _press(h, "record", closed_off)
    h.wait("window.__ardemo.recording === true")
    ind = h.js("window.__ardemo.indicators()")  # in-scene state, where the user looks
    assert ind["link"].startswith("● LINK") and ind["rec"].startswith("● REC") and ind["hand"].startswith("● HAND"), ind
    rec = h.log.of_type("record_state")
    assert rec and rec[-1]["recording"] and rec[-1]["by"] == "headset"
    episode_id = rec[-1]["episode"]

    # The known path: P0 (open) -> P1 = P0 + DX (open, then pinched) -> P2 = P1 + DY (open),
    # tracking lost for a moment at P2.
    # Each dwell waits until the arm has arrived (it travels at the Fetch's joint velocity limits,
    # and the IK's dt is the frames' t, so a count of frames is too short at a high frame rate or
    # on a busy machine), then stays a few frames so that several samples sit at the waypoint.
    h.set_hand(tuple(P0))
    _dwell(h)
    h.set_hand(tuple(P0 + DX))
    _dwell(h)
    h.pinch(1.0)
    h.settle(8)
    h.pinch(0.0)
    h.settle(3)
    h.set_hand(tuple(P0 + DX + DY))
    _dwell(h)
    h.set_tracked(False)
    h.settle(6)
    assert h.js("window.__ardemo.tracked") is False
    assert h.js("window.__ardemo.indicators()")["hand"].startswith("○ HAND")
    assert h.js("window.__ardemo.lastFeedback.reason") == "untracked"
    h.set_tracked(True)
    h.settle(6)
    assert h.js("window.__ardemo.tracked") is True

    # The twin on the page = the server's IK reply it last applied (the reply as sent on the wire).
    twin = h.js("[window.__ardemo.twinSeq, window.__ardemo.twinJoints()]")
    replies = h.log.feedback()
    assert twin[0] in replies
    assert twin[1] == pytest.approx(replies[twin[0]]["joints"], abs=1e-9)
    # and the twin's grip link sits where the server's FK says, mapped into the headset frame
    grip = np.array(h.js("window.__ardemo.twinGripWorld()"))
    achieved = np.array(h.js("window.__ardemo.baseToHeadset(window.__ardemo.lastFeedback.achieved.position)"))
    assert np.linalg.norm(grip - achieved) < 1e-3

    h.look_at((0.1, 0.75, -0.7))  # look down at the hand and the twin for the picture
    h.settle(4)
    shot = h.screenshot(tmp_path / "headset.png")
    copy_artefact(shot, "headset_emulated_quest3.png")

    # STOP with a pinch on the button.
    _press(h, "record", closed_off)
    h.wait("window.__ardemo.recording === false")
    stop = [m for m in h.log.of_type("record_state") if m["action"] == "stop"]
    assert stop and stop[-1]["last_episode"] == episode_id and stop[-1]["saved"]
    assert h.page_errors == []

    # ---- the episode on disk ----
    ds = server.state.dataset
    assert wait_until(lambda: episode_id in ds.ids(), 10)
    ep = ds.load(episode_id)
    assert ep.meta.source == "webxr" and ep.meta.complete
    assert "IWER" in ep.meta.device and ep.meta.operator == "tester"
    cal = default_headset_calibration().T_base_headset
    assert np.allclose(ep.meta.calibration, cal)
    assert ep.hand is not None and ep.hand.shape == (len(ep), 25, 7)
    assert np.all(np.diff(ep.time) > 0)

    # Every recorded sample is the frame the page sent: raw joints (x,y,z,w on the wire -> w first
    # in the file) and the EE target = the pinch point mapped through the calibration.
    frames = h.log.frames()
    replies = h.log.feedback()
    by_sample = {m["sample"]: m for m in replies.values() if m.get("episode") == episode_id and m.get("sample") is not None}
    assert len(by_sample) == len(ep)
    for i, fb in by_sample.items():
        fr = frames[fb["seq"]]
        assert ep.joints[i] == pytest.approx(fb["joints"], abs=1e-12)
        if not fr["hand"]["tracked"]:
            assert not ep.tracked[i] and np.isnan(ep.pinch[i])
            continue
        rows = np.asarray(fr["hand"]["joints"])
        assert ep.hand[i, :, :3] == pytest.approx(rows[:, :3], abs=1e-6)
        assert ep.hand[i, :, 3] == pytest.approx(rows[:, 6], abs=1e-6)  # qw
        assert ep.hand[i, :, 4:] == pytest.approx(rows[:, 3:6], abs=1e-6)  # qx, qy, qz
        assert ep.ee_pos[i] == pytest.approx(transform_points(cal, _pinch_mid(rows)), abs=1e-6)

    # The EE path follows the hand path: clusters of samples at each mapped waypoint.
    def near(p_headset, tol=0.004):
        return np.linalg.norm(ep.ee_pos - transform_points(cal, p_headset), axis=1) < tol

    at_p0 = near(P0 + open_off)
    at_p1 = near(P0 + DX + open_off)
    at_p1_pinched = near(P0 + DX + closed_off)
    at_p2 = near(P0 + DX + DY + open_off)
    for name, mask in (("P0", at_p0), ("P1", at_p1), ("P1 pinched", at_p1_pinched), ("P2", at_p2)):
        assert mask.sum() >= 3, f"too few samples at {name}: {mask.sum()}"
    # displacement in the base frame: headset +x -> base +y, headset +y -> base +z
    d1 = ep.ee_pos[at_p1].mean(0) - ep.ee_pos[at_p0].mean(0)
    d2 = ep.ee_pos[at_p2].mean(0) - ep.ee_pos[at_p1].mean(0)
    assert d1 == pytest.approx([0.0, 0.12, 0.0], abs=0.003)
    assert d2 == pytest.approx([0.0, 0.0, 0.10], abs=0.003)
    # the arm follows (at the Fetch's joint velocity limits): by the end of each dwell, FK of the
    # recorded joints (the twin's joints) reaches the waypoint. The dwell is the longest run of
    # samples at a waypoint; a short later run (the hand back at P1 after the pinch, the arm still
    # on its way back) is the arm in motion, not a dwell.
    kin = FetchKinematics()
    fk, _ = kin.fk_many(ep.joints)
    for name, mask in (("P0", at_p0), ("P1", at_p1), ("P2", at_p2)):
        last = _end_of_longest_run(mask)
        assert np.linalg.norm(fk[last] - ep.ee_pos[last]) < 0.005, name
        assert ep.ik_error[last] < 0.005

    # The gripper closes during the pinch at P1 and is open at the open waypoints.
    assert np.all(ep.gripper[at_p1_pinched] == 1)
    assert np.all(ep.pinch[at_p1_pinched] < 0.01)
    assert np.all(ep.gripper[at_p0] == 0) and np.all(ep.gripper[at_p2] == 0)

    # Tracking loss is marked in the recording.
    assert (~ep.tracked).sum() >= 2
    assert np.all(np.isnan(ep.pinch[~ep.tracked]))


def test_page_skips_a_frame_by_the_age_of_its_oldest_unanswered_one(server, browser):
    """The page's send rule: frames go on while the oldest unanswered one is younger than
    ``SEND_WINDOW_MS`` (150 ms), however many are unanswered up to ``MAX_IN_FLIGHT`` (32).

    Unanswered frames are put into the page's own table (seqs the server never answers, with the
    send times each case needs), and the real XR loop then decides on the next frames: 5 young
    ones must not stop it (the old rule, 3 frames, would have skipped), one 1 s old must, and 32
    young ones must."""
    h = HeadsetDriver(new_context(browser), server.info.headset_url)
    h.wait_ready()
    assert h.enter_xr() == "immersive-ar"
    h.set_hand(tuple(P0))
    h.settle()

    def unanswered(n: int, age_ms: float) -> None:  # n frames sent age_ms ago (negative: later)
        h.js("([n, age]) => { const m = window.__ardemo.inFlight; m.clear();"
             " for (let k = 0; k < n; k++) m.set(1e12 + k, performance.now() - age); }", [n, age_ms])

    def after_frames(n: int = 4) -> dict:
        s0 = h.stats()
        h.wait(f"window.__ardemo.stats.xrFrames >= {s0['xrFrames'] + n}")
        s1 = h.stats()
        return {k: s1[k] - s0[k] for k in ("sent", "skipped", "untracked")}

    unanswered(5, -60_000.0)  # young for the whole check
    d = after_frames()
    assert d["sent"] >= 3 and d["skipped"] == 0, d
    unanswered(1, 1000.0)
    d = after_frames()
    assert d["sent"] == 0 and d["skipped"] >= 3, d
    unanswered(32, -60_000.0)
    d = after_frames()
    assert d["sent"] == 0 and d["skipped"] >= 3, d
    h.js("window.__ardemo.inFlight.clear()")
    d = after_frames()
    assert d["sent"] >= 3 and d["skipped"] == 0, d
