"""Browser and network safety (issue 8 §4) against the real server on 127.0.0.1: Origin and Host
checks on WebSocket upgrades and API calls, non-simple requests for state changes, the token
failure rate limit, the exact ROS-TCP allow-list, LAN addresses in the URLs and the certificate."""

from __future__ import annotations

import asyncio
import json
import socket

import httpx
import pytest
import websockets

from ardemo.server.config import ServeConfig
from ardemo.server.guard import MAX_FAILURES
from ardemo.server.runner import LiveServer, ServerInfo, describe
from ardemo.server.tls import ensure_certificate, local_addresses
from test_server_protocol import hello

pytestmark = pytest.mark.timeout(120)


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    ds = tmp_path_factory.mktemp("safety") / "ds"
    srv = LiveServer(ServeConfig(dataset=ds, task="reach3", port=0, ros_tcp_port=0))
    srv.start()
    yield srv
    srv.stop()


def test_websocket_from_a_foreign_origin_is_refused_and_our_own_page_is_not(server):
    url = server.info.ws_url

    async def main():
        with pytest.raises(websockets.InvalidStatus) as exc:
            async with websockets.connect(url, origin="https://evil.example"):
                pass
        assert exc.value.response.status_code == 403
        async with websockets.connect(url, origin=f"http://127.0.0.1:{server.port}") as ws:
            assert (await hello(ws))["type"] == "welcome"
        async with websockets.connect(url, origin=f"http://localhost:{server.port}") as ws:
            assert (await hello(ws))["type"] == "welcome"

    asyncio.run(main())


def test_cross_site_posts_and_foreign_hosts_are_refused(server):
    base = f"http://127.0.0.1:{server.port}"
    with httpx.Client(base_url=base) as http:
        body = json.dumps({"action": "start"})
        # a cross-site form/fetch without preflight: text/plain from a foreign page
        r = http.post("/api/record", content=body, headers={"Content-Type": "text/plain", "Origin": "https://evil.example"})
        assert r.status_code == 403 and "origin" in r.json()["error"]
        r = http.post("/api/record", content=body, headers={"Content-Type": "text/plain"})
        assert r.status_code == 415 and "application/json" in r.json()["error"]
        r = http.post("/api/record", content=body, headers={"Content-Type": "application/json"})
        assert r.status_code == 400 and "no headset" in r.json()["error"]  # passed the guard
        # DNS rebinding: the attacker's name resolving to 127.0.0.1
        for path in ("/api/state", "/api/episodes", "/headset", "/js/headset.js"):
            r = http.get(path, headers={"Host": f"evil.example:{server.port}"})
            assert r.status_code == 421, (path, r.status_code)
        assert http.get("/api/state", headers={"Host": f"localhost:{server.port}"}).status_code == 200
        assert http.get("/api/state").status_code == 200


def test_wrong_tokens_are_rate_limited(tmp_path):
    srv = LiveServer(ServeConfig(dataset=tmp_path / "ds", task="reach3", port=0, ros_tcp_port=None, token="right-token"))
    srv.start()
    try:
        codes = []
        with httpx.Client(base_url=f"http://127.0.0.1:{srv.port}") as http:
            for i in range(300):
                codes.append(http.get("/api/state", params={"token": f"guess-{i}"}).status_code)
        assert codes.count(403) == MAX_FAILURES and codes.count(429) == 300 - MAX_FAILURES
    finally:
        srv.stop()


def _refused(port: int) -> bool:
    """True when the ROS-TCP endpoint closes a loopback connection without a handshake."""
    s = socket.create_connection(("127.0.0.1", port), timeout=5)
    try:
        data = s.recv(64)
    except ConnectionResetError:
        data = b""
    finally:
        s.close()
    return data == b""


def test_ros_allow_list_is_exact(tmp_path):
    for allow, refused in [(("192.0.2.99",), True), (("localhost", "192.0.2.99"), False), ((), False)]:
        srv = LiveServer(ServeConfig(dataset=tmp_path / "ds", task="reach3", port=0, ros_tcp_port=0, ros_allow=allow))
        info = srv.start()
        try:
            assert _refused(info.ros_port) is refused, allow
        finally:
            srv.stop()


def test_lan_addresses_are_in_the_urls_and_the_certificate(tmp_path):
    addrs = local_addresses()
    cert = ensure_certificate("0.0.0.0", tmp_path / "tls")
    assert set(addrs) <= set(cert.addresses) and "127.0.0.1" in cert.addresses
    if not addrs:
        pytest.skip("this machine has no LAN address")
    info = ServerInfo(scheme="https", host="0.0.0.0", port=8443, url_host=addrs[0], token="tok", certificate=cert, ros_port=10000, other_hosts=tuple(addrs[1:]))
    text = "\n".join(describe(info))
    assert f"https://{addrs[0]}:8443/headset?token=tok" in text and "open on the headset" in text
    assert "127.0.0.1" not in info.headset_url
