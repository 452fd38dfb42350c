"""The console's episode view in a real browser: load an episode, scrub the twin along the
recorded joints, reject it with a reason, reload: the verdict is there, and in `ardemo info`;
the keyboard flow (next / accept); the review API's token guard and NaN-free JSON."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import urllib.error
import urllib.request

import numpy as np
import pytest

from ardemo.demonstrator import synthesize_dataset
from ardemo.dataset import Dataset
from ardemo.review import QualityAssessor, assess_take
from ardemo.server.config import ServeConfig
from ardemo.server.runner import LiveServer
from ardemo.server.testing import copy_artefact, new_context

pytestmark = [pytest.mark.browser, pytest.mark.slow, pytest.mark.timeout(240)]
TOKEN = "review-test-token"


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    path = tmp_path_factory.mktemp("review-browser") / "ds"
    ds = Dataset.open_or_create(path)
    with QualityAssessor() as qa:
        synthesize_dataset(ds, "pick_place", 2, seed=5, on_take=lambda eid: assess_take(ds, eid, qa))
    ep = ds.load(ds.ids()[1])  # unknown pinch values (NaN in the file) must reach the browser as null
    ep.pinch[::7] = np.nan
    ds.write_episode(ep, overwrite=True)
    import imageio.v2 as imageio  # a stand-in replay video of the first episode (ardemo replay --video writes these)

    (path / "videos").mkdir()
    imageio.mimwrite(path / "videos" / f"{ds.ids()[0]}.mp4", [np.full((64, 64, 3), 40 * i, np.uint8) for i in range(5)], fps=5)
    ds.close()
    srv = LiveServer(ServeConfig(dataset=path, task="pick_place", port=0, ros_tcp_port=None, token=TOKEN))
    srv.start()
    yield srv
    srv.stop()


def _get(url: str):
    try:
        with urllib.request.urlopen(url, timeout=30) as r:
            return r.status, r.read().decode()
    except urllib.error.HTTPError as e:
        return e.code, e.read().decode()


def test_review_api_needs_the_token_and_never_sends_nan(server):
    base = server.info.base_url
    eid = server.state.dataset.ids()[1]
    assert _get(f"{base}/api/review/episodes")[0] == 403
    assert _get(f"{base}/api/review/episodes/{eid}")[0] == 403
    status, text = _get(f"{base}/api/review/episodes/{eid}?token={TOKEN}")
    assert status == 200
    body = json.loads(text, parse_constant=lambda c: pytest.fail(f"JSON holds {c}"))
    ep = server.state.dataset.load(eid)
    assert body["n_samples"] == len(ep) and np.allclose(body["joints"], ep.joints, atol=1e-6)
    assert np.isnan(ep.pinch).any() and None in body["pinch"]  # unknown pinch -> null
    assert {e["kind"] for e in body["events"]} == {"grasp", "release"}
    assert _get(f"{base}/api/review/episodes/nope?token={TOKEN}")[0] == 404
    assert _get(f"{base}/api/review/episodes/{eid}/video?token={TOKEN}")[0] == 404  # none rendered
    first = server.state.dataset.ids()[0]
    with urllib.request.urlopen(f"{base}/api/review/episodes/{first}/video?token={TOKEN}", timeout=30) as r:
        assert r.status == 200 and r.headers["content-type"] == "video/mp4" and len(r.read()) > 100
    assert body["video"] is False and json.loads(_get(f"{base}/api/review/episodes/{first}?token={TOKEN}")[1])["video"] is True
    req = urllib.request.Request(f"{base}/api/review/episodes/{eid}/verdict?token={TOKEN}", data=b'{"verdict": "rejected"}',
                                 headers={"Content-Type": "application/json"}, method="POST")
    with pytest.raises(urllib.error.HTTPError) as err:
        urllib.request.urlopen(req, timeout=30)
    assert err.value.code == 400 and "reason" in json.loads(err.value.read())["error"]
    assert server.state.dataset.load(eid).meta.verdict is None


def test_episode_view_scrub_reject_reload_and_keyboard(server, browser, tmp_path):
    ds = server.state.dataset
    first, second = ds.ids()
    page = new_context(browser, (1400, 850)).new_page()
    errors: list[str] = []
    page.on("pageerror", lambda e: errors.append(str(e)))
    page.goto(f"{server.info.base_url}/review?token={TOKEN}")
    page.wait_for_function("window.__episode && window.__episode.ready && window.__episode.list.length === 2", timeout=60000)
    page.click(f'#list tr[data-episode="{first}"]')
    page.wait_for_function(f"window.__episode.loaded === '{first}'", timeout=30000)
    ep = ds.load(first)
    assert page.evaluate("window.__episode.data.n_samples") == len(ep)
    assert page.locator("#quality").inner_text().count("%") >= 3  # the flags computed at the end of the take
    page.wait_for_function("document.getElementById('video').readyState >= 1", timeout=20000)  # its replay video

    # scrub: the twin takes the recorded joints of that sample
    k = len(ep) // 2
    page.evaluate(f"(() => {{ const s = document.getElementById('scrub'); s.value = '{k}'; s.dispatchEvent(new Event('input')); }})()")
    assert page.evaluate("window.__episode.index") == k
    assert np.allclose(page.evaluate("window.__episode.twinJoints()"), ep.joints[k], atol=1e-6)
    assert f"sample {k + 1}/{len(ep)}" in page.locator("#tlabel").inner_text()
    # play moves the timeline forward
    page.click("#play")
    page.wait_for_function(f"window.__episode.index > {k + 5}", timeout=20000)
    page.click("#play")
    shot = tmp_path / "review.png"
    page.screenshot(path=str(shot))
    copy_artefact(shot, "review.png")

    # reject without a reason is refused; with one it is stored
    page.click("#reject")
    assert ds.load(first).meta.verdict is None
    page.fill("#reason", "the block slipped out of the gripper")
    page.click("#reject")
    page.wait_for_function("window.__episode.data.verdict === 'rejected'", timeout=20000)

    page.reload()
    page.wait_for_function(f"window.__episode && window.__episode.ready && window.__episode.loaded === '{first}'", timeout=60000)
    assert "rejected" in page.locator("#d-verdict").inner_text()
    assert "the block slipped out of the gripper" in page.locator("#d-reason").inner_text()
    assert "rejected" in page.locator(f'#list tr[data-episode="{first}"]').inner_text()

    # keyboard: j = next episode, a = accept it
    page.locator("#view").click()
    page.keyboard.press("j")
    page.wait_for_function(f"window.__episode.loaded === '{second}'", timeout=20000)
    page.keyboard.press("a")
    page.wait_for_function("window.__episode.data.verdict === 'accepted'", timeout=20000)
    # filter by verdict
    page.select_option("#f-verdict", "rejected")
    page.wait_for_function("window.__episode.list.length === 1", timeout=20000)
    assert page.evaluate("window.__episode.list[0].id") == first
    assert errors == [] and page.evaluate("window.__episode.errors") == []

    meta = ds.load(first).meta
    assert meta.verdict == "rejected" and meta.verdict_reason == "the block slipped out of the gripper" and meta.verdict_by == "console"
    assert ds.load(second).meta.verdict == "accepted"
    env = {**os.environ, "COLUMNS": "250"}
    r = subprocess.run([sys.executable, "-m", "ardemo", "info", ds.path, "--verdict", "rejected"], capture_output=True, text=True, env=env, timeout=120)
    assert r.returncode == 0 and first in r.stdout and second not in r.stdout
