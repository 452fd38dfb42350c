"""docs/protocol.md and the server agree (issue 8 §6): every JSON example of the doc, verbatim,
is accepted (client messages) or has exactly the fields the real server sends (server messages),
and each decided corner case behaves as the doc says."""

from __future__ import annotations

import asyncio
import json
import re
from pathlib import Path

import httpx
import numpy as np
import pytest
import websockets

from ardemo.server import protocol as P
from ardemo.server.config import ServeConfig
from ardemo.server.runner import LiveServer
from test_server_protocol import expect_close, frame_msg, hello, recv_type

pytestmark = pytest.mark.timeout(120)

DOC = Path(__file__).resolve().parents[1] / "docs" / "protocol.md"
CLIENT_TYPES = ("hello", "frame", "record", "calibration", "ping")


def doc_examples() -> list[dict]:
    blocks = re.findall(r"```json\n(.*?)```", DOC.read_text(), flags=re.S)
    return [json.loads(b) for b in blocks]  # verbatim: every block must be JSON


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    srv = LiveServer(ServeConfig(dataset=tmp_path_factory.mktemp("spec") / "ds", task="reach3", port=0, ros_tcp_port=None))
    srv.start()
    yield srv
    srv.stop()


def test_every_doc_example_is_json_and_matches_what_the_server_does(server):
    examples = doc_examples()
    kinds = {e["type"] for e in examples}
    assert {"hello", "frame", "record", "welcome", "feedback", "record_state", "error"} <= kinds, kinds
    by_type = {}
    for e in examples:
        by_type.setdefault(e["type"], e)

    async def main():
        async with websockets.connect(server.info.ws_url) as ws:
            await ws.send(json.dumps(by_type["hello"]))  # the doc's hello, verbatim
            welcome = json.loads(await ws.recv())
            assert welcome.keys() == by_type["welcome"].keys()
            assert welcome["robot"].keys() == by_type["welcome"]["robot"].keys()
            assert welcome["robot"]["joint_names"] == by_type["welcome"]["robot"]["joint_names"]
            assert np.allclose(welcome["calibration_points"], by_type["welcome"]["calibration_points"])
            await ws.send(json.dumps(by_type["record"]))  # {"type": "record", "action": "start"}
            started = await recv_type(ws, "record_state")
            assert started.keys() == by_type["record_state"].keys(), (started.keys(), by_type["record_state"].keys())
            await ws.send(json.dumps(by_type["frame"]))  # the doc's frame, verbatim
            fb = await recv_type(ws, "feedback")
            assert fb.keys() == by_type["feedback"].keys() and fb["seq"] == by_type["frame"]["seq"] and fb["sample"] == 0
            assert fb["target"].keys() == by_type["feedback"]["target"].keys() and len(fb["target"]["orientation"]) == 4
            await ws.send(json.dumps({"type": "record", "action": "stop"}))
            stopped = await recv_type(ws, "record_state")
            assert stopped.keys() == by_type["record_state"].keys() and stopped["saved"] and stopped["complete"]
            await ws.send(json.dumps({"type": "frame", "seq": 1, "t": 1.0, "hand": {"tracked": True, "joints": [[0, 0, 0, 0, 0, 0, 1]] * 3}}))
            err = await recv_type(ws, "error")
            assert set(err) <= set(by_type["error"]) and {"type", "code", "message"} <= set(err)

    asyncio.run(main())
    for e in examples:  # the other client examples parse as the doc says
        if e["type"] in CLIENT_TYPES and e["type"] != "hello":
            P.parse_message(e)
    with httpx.Client(base_url=f"http://127.0.0.1:{server.port}") as http:
        health = http.get("/api/health").json()
    assert set(health) == {"ok", "protocol", "task"} and health["protocol"] == P.PROTOCOL_VERSION


def test_decided_limits_seq_and_quaternion_norms():
    P.parse_frame(frame_msg(2**53 - 1, 0.0))
    with pytest.raises(P.ProtocolError, match="2\\^53"):
        P.parse_frame(frame_msg(2**53, 0.0))
    for norm, ok in ((0.5, True), (1.5, True), (0.49, False), (1.51, False)):
        m = frame_msg(0, 0.0)
        m["hand"]["joints"][3][3:] = [0.0, 0.0, 0.0, norm]
        m["head"] = {"position": [0, 1.6, 0], "orientation": [0, 0, 0, norm]}
        if ok:
            P.parse_frame(m)
        else:
            with pytest.raises(P.ProtocolError, match="unit quaternion"):
                P.parse_frame(m)


def test_non_increasing_time_is_answered_but_not_recorded_and_an_empty_take_leaves_nothing(server):
    ds = server.state.dataset

    async def main():
        async with websockets.connect(server.info.ws_url) as ws:
            await hello(ws)
            n0 = len(ds.catalog(recording=None))
            await ws.send(json.dumps({"type": "record", "action": "start"}))
            await recv_type(ws, "record_state")
            await ws.send(json.dumps({"type": "record", "action": "stop"}))
            st = await recv_type(ws, "record_state")
            assert st["saved"] is False and st["complete"] is False and st["last_episode"] is None
            assert len(ds.catalog(recording=None)) == n0  # no 0-sample episode left behind
            await ws.send(json.dumps({"type": "record", "action": "start"}))
            await recv_type(ws, "record_state")
            samples = []
            for seq, t in enumerate([1.0, 1.1, 1.1, 1.05, 1.2]):
                await ws.send(json.dumps(frame_msg(seq, t)))
                fb = await recv_type(ws, "feedback")
                assert fb["recording"] and fb["seq"] == seq
                samples.append(fb["sample"])
            assert samples == [0, 1, None, None, 2]
            await ws.send(json.dumps({"type": "record", "action": "stop"}))
            st = await recv_type(ws, "record_state")
            assert st["saved"] and len(ds.load(st["last_episode"])) == 3

    asyncio.run(main())


def test_far_targets_say_out_of_reach(server):
    async def main():
        async with websockets.connect(server.info.ws_url) as ws:
            await hello(ws)
            reasons = []
            for seq in range(20):  # 5 m in front of the headset: far beyond the arm
                await ws.send(json.dumps(frame_msg(seq, seq / 60, pinch_point=[0.0, 1.0, -5.0])))
                reasons.append((await recv_type(ws, "feedback"))["reason"])
            assert reasons.count("out of reach") >= 18, reasons

    asyncio.run(main())


def test_invalid_utf8_closes_1007_without_a_traceback(server, caplog):
    async def main():
        reader, writer = await asyncio.open_connection("127.0.0.1", server.port)
        key = "dGhlIHNhbXBsZSBub25jZQ=="
        writer.write(
            f"GET /ws HTTP/1.1\r\nHost: 127.0.0.1:{server.port}\r\nUpgrade: websocket\r\nConnection: Upgrade\r\n"
            f"Sec-WebSocket-Key: {key}\r\nSec-WebSocket-Version: 13\r\n\r\n".encode()
        )
        head = await reader.readuntil(b"\r\n\r\n")
        assert b" 101 " in head
        payload = b'{"type": "hello", "x": "\xff\xfe"}'  # not UTF-8
        mask = b"\x01\x02\x03\x04"
        masked = bytes(b ^ mask[i % 4] for i, b in enumerate(payload))
        writer.write(bytes([0x81, 0x80 | len(payload)]) + mask + masked)
        await writer.drain()
        data = await asyncio.wait_for(reader.read(64), 10)
        writer.close()
        return data

    with caplog.at_level("INFO", logger="uvicorn.error"):
        data = asyncio.run(main())
    assert data[0] & 0x0F == 0x8 and int.from_bytes(data[2:4], "big") == 1007, data
    assert not [r for r in caplog.records if r.exc_info or r.levelname == "ERROR"], [r.getMessage() for r in caplog.records]
