"""The live-capture session protocol (version 1) spoken over the server's WebSocket.

Every message is one JSON object in one WebSocket text message, at most
:data:`MAX_MESSAGE_BYTES` (64 KiB) of UTF-8. ``docs/protocol.md`` is the human-readable spec;
this module is the executable one: it parses and validates every client message into a typed
value, or raises :class:`~ardemo.errors.ProtocolError` with one sentence naming the problem and
the WebSocket close code the server must use (1008 policy violation / 1009 too big), or None
where an error reply is enough and the connection stays open.

Conventions on the wire: positions in metres; quaternions **x, y, z, w** (WebXR and ROS order,
converted to ardemo's w-first order here, at the boundary); hand joints in the WebXR 25-joint
order, in the headset's WebXR reference space (y up); EE poses and scene positions in the robot
base frame (``base_link``, z up).
"""

from __future__ import annotations

import json
import math
from itertools import chain
from dataclasses import dataclass
from typing import Any

import numpy as np
import orjson
from numpy.typing import NDArray

from ..errors import ProtocolError as _BaseProtocolError
from ..hands.frame import HandFrame
from ..hands.joints import INDEX_TIP, THUMB_TIP, WEBXR_JOINTS
from ..transforms import quat_from_xyzw, quat_normalize, quat_to_xyzw

PROTOCOL_VERSION = 1
"""Version of the session protocol; a hello with another version is refused (close 1008)."""
MAX_MESSAGE_BYTES = 64 * 1024
"""Largest message accepted (UTF-8 bytes); a larger one is answered ``too_large`` and closed 1009."""
MAX_POSITION_M = 100.0
"""Positions beyond ±100 m in any axis are rejected (no headset tracks that far)."""
N_JOINTS = len(WEBXR_JOINTS)

CLOSE_POLICY = 1008
CLOSE_TOO_BIG = 1009
CLOSE_NORMAL = 1000
CLOSE_GOING_AWAY = 1001

CLIENT_KINDS = ("headset", "console")
RECORD_ACTIONS = ("start", "stop", "discard")
CALIBRATION_ACTIONS = ("begin", "capture", "solve", "cancel", "set")


class ProtocolError(_BaseProtocolError):
    """A client message broke the protocol.

    Attributes:
        code: short machine-readable error code sent in the ``error`` reply.
        close: WebSocket close code to end the connection with, or None to keep it open.
        field: the offending field's path (e.g. ``hand.joints[3][1]``), when there is one.
    """

    def __init__(self, message: str, code: str = "bad_message", close: int | None = None, field: str | None = None) -> None:
        super().__init__(message)
        self.code = code
        self.close = close
        self.field = field


# -- typed messages ---------------------------------------------------------------------------
@dataclass(frozen=True)
class Hello:
    client: str
    protocol: int
    device: str = ""
    app: str = ""


@dataclass(frozen=True)
class HeadPose:
    """The headset's pose in its reference space (m, w-first quaternion)."""

    position: NDArray[np.float64]
    orientation: NDArray[np.float64]


@dataclass(frozen=True)
class FrameMsg:
    seq: int
    frame: HandFrame
    head: HeadPose | None = None
    rtt_ms: float | None = None


@dataclass(frozen=True)
class RecordMsg:
    action: str
    session: str | None = None


@dataclass(frozen=True)
class CalibrationMsg:
    action: str
    index: int | None = None
    matrix: NDArray[np.float64] | None = None
    """``set``: a 4x4 T_base_headset (e.g. the page re-applying its calibration after a reconnect)."""


@dataclass(frozen=True)
class PingMsg:
    t: float | None = None


Message = Hello | FrameMsg | RecordMsg | CalibrationMsg | PingMsg


# -- validation helpers -----------------------------------------------------------------------
_NUMBER_TYPES = {int, float}


def _is_number(v: Any) -> bool:
    return type(v) in (int, float)  # bool is an int subclass: excluded on purpose


def _number(obj: dict, key: str, path: str, close: int | None, required: bool = True) -> float | None:
    if key not in obj or obj[key] is None:
        if required:
            raise ProtocolError(f"{path}{key} is missing.", close=close, field=path + key)
        return None
    v = obj[key]
    if not _is_number(v):
        raise ProtocolError(f"{path}{key} must be a number, not {type(v).__name__}.", close=close, field=path + key)
    if not math.isfinite(v):
        raise ProtocolError(f"{path}{key} is not a finite number.", close=close, field=path + key)
    return float(v)


def _str(obj: dict, key: str, path: str, close: int | None, required: bool = True, max_len: int = 200) -> str | None:
    if key not in obj or obj[key] is None:
        if required:
            raise ProtocolError(f"{path}{key} is missing.", close=close, field=path + key)
        return None
    v = obj[key]
    if not isinstance(v, str):
        raise ProtocolError(f"{path}{key} must be a string, not {type(v).__name__}.", close=close, field=path + key)
    if len(v) > max_len:
        raise ProtocolError(f"{path}{key} is longer than {max_len} characters.", close=close, field=path + key)
    return v


def _vector(v: Any, n: int, path: str, close: int | None) -> NDArray[np.float64]:
    if not isinstance(v, list) or len(v) != n:
        got = f"a list of {len(v)}" if isinstance(v, list) else (type(v).__name__ if v is not None else "null")
        raise ProtocolError(f"{path} must be a list of {n} numbers, not {got}.", close=close, field=path)
    for i, x in enumerate(v):
        if not _is_number(x):
            raise ProtocolError(f"{path}[{i}] must be a number, not {type(x).__name__ if x is not None else 'null'}.", close=close, field=f"{path}[{i}]")
        if not math.isfinite(x):
            raise ProtocolError(f"{path}[{i}] is not a finite number.", close=close, field=f"{path}[{i}]")
    return np.asarray(v, dtype=np.float64)


def _position(v: Any, path: str, close: int | None) -> NDArray[np.float64]:
    p = _vector(v, 3, path, close)
    if np.any(np.abs(p) > MAX_POSITION_M):
        raise ProtocolError(f"{path} is more than {MAX_POSITION_M:g} m from the origin.", close=close, field=path)
    return p


def _quat_xyzw(v: Any, path: str, close: int | None) -> NDArray[np.float64]:
    q = _vector(v, 4, path, close)
    n = float(np.linalg.norm(q))
    if not 0.5 <= n <= 1.5:
        raise ProtocolError(f"{path} is not a unit quaternion (norm {n:.3g}).", close=close, field=path)
    # WebXR/ROS order x, y, z, w -> ardemo's w, x, y, z, converted here at the boundary.
    return quat_normalize(quat_from_xyzw(q))


_XYZW_TO_WXYZ = [6, 3, 4, 5]
"""Columns of a wire joint row (x, y, z, qx, qy, qz, qw) that give ardemo's w, x, y, z."""


def _joints(v: Any, path: str, close: int) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """(25, 7) rows x, y, z, qx, qy, qz, qw -> positions (25, 3) and w-first orientations (25, 4).

    The fast path checks all 175 numbers at once (types with one pass over the parsed lists, then
    finiteness, the position bound and the quaternion norms as array operations: ~20 us instead of
    ~90 us a frame); only a frame that fails goes through the slow path that names the element."""
    if not isinstance(v, list) or len(v) != N_JOINTS:
        got = f"{len(v)} rows" if isinstance(v, list) else type(v).__name__
        raise ProtocolError(f"{path} must hold {N_JOINTS} joints (x, y, z, qx, qy, qz, qw each), not {got}.", close=close, field=path)
    ok = all(type(row) is list and len(row) == 7 for row in v) and set(map(type, chain.from_iterable(v))) <= _NUMBER_TYPES
    if ok:
        a = np.array(v, dtype=np.float64)
        if np.isfinite(a).all():
            pos = a[:, :3]
            far = np.abs(pos) > MAX_POSITION_M
            if far.any():
                i = int(np.argmax(far.any(axis=1)))
                raise ProtocolError(f"{path}[{i}] is more than {MAX_POSITION_M:g} m from the origin.", close=close, field=f"{path}[{i}]")
            # x, y, z, w (WebXR) -> w, x, y, z (ardemo), converted here at the boundary
            q = a[:, _XYZW_TO_WXYZ]
            norms = np.sqrt(np.einsum("ij,ij->i", q, q))
            bad = (norms < 0.5) | (norms > 1.5)
            if bad.any():
                i = int(np.argmax(bad))
                raise ProtocolError(f"{path}[{i}] orientation is not a unit quaternion (norm {norms[i]:.3g}).", close=close, field=f"{path}[{i}]")
            # unit length with w >= 0, as transforms.quat_normalize makes them
            q /= np.where(q[:, 0] < 0.0, -norms, norms)[:, None]
            return pos.copy(), q
    # slow path: name the first offending element
    for i, row in enumerate(v):
        _vector(row, 7, f"{path}[{i}]", close)
    raise ProtocolError(f"{path} is malformed.", close=close, field=path)  # pragma: no cover


# -- parsing ----------------------------------------------------------------------------------
def decode(text: str | bytes | None) -> dict[str, Any]:
    """Size-check and JSON-decode one WebSocket message into a dict with a string ``type``."""
    if text is None:
        raise ProtocolError("binary or empty messages are not part of the protocol; send JSON text.", code="bad_json", close=CLOSE_POLICY)
    if isinstance(text, (bytes, bytearray)):
        raise ProtocolError("binary messages are not part of the protocol; send JSON text.", code="bad_json", close=CLOSE_POLICY)
    if len(text) > MAX_MESSAGE_BYTES // 4:
        size = len(text.encode("utf-8", errors="surrogatepass"))
        if size > MAX_MESSAGE_BYTES:
            raise ProtocolError(f"message is {size} bytes, over the {MAX_MESSAGE_BYTES // 1024} KiB limit.", code="too_large", close=CLOSE_TOO_BIG)
    try:
        obj = orjson.loads(text)
    except orjson.JSONDecodeError:
        # what orjson refuses but the standard library reads (NaN/Infinity literals, lone
        # surrogates) is parsed again there, so such a message gets the field-level error it
        # always got (e.g. "frame.hand.joints[2][0] is not a finite number"); only bad messages
        # pay for the second parse
        try:
            obj = json.loads(text)
        except (ValueError, RecursionError) as exc:
            raise ProtocolError(f"message is not valid JSON ({exc.__class__.__name__}).", code="bad_json", close=CLOSE_POLICY) from None
    if not isinstance(obj, dict):
        raise ProtocolError(f"message must be a JSON object, not {type(obj).__name__}.", code="bad_json", close=CLOSE_POLICY)
    kind = obj.get("type")
    if not isinstance(kind, str):
        raise ProtocolError("message has no string field 'type'.", code="bad_message", close=CLOSE_POLICY, field="type")
    return obj


def parse_hello(obj: dict[str, Any]) -> Hello:
    """Validate the first message of a connection (any problem closes it 1008)."""
    if obj.get("type") != "hello":
        raise ProtocolError(f"the first message must be 'hello', not {obj.get('type')!r}.", code="not_hello", close=CLOSE_POLICY, field="type")
    version = obj.get("protocol")
    if type(version) is not int:
        raise ProtocolError("hello.protocol must be an integer protocol version.", code="bad_version", close=CLOSE_POLICY, field="protocol")
    if version != PROTOCOL_VERSION:
        raise ProtocolError(f"protocol version {version} is not supported; this server speaks version {PROTOCOL_VERSION}.", code="bad_version", close=CLOSE_POLICY, field="protocol")
    client = _str(obj, "client", "hello.", CLOSE_POLICY)
    if client not in CLIENT_KINDS:
        raise ProtocolError(f"hello.client must be one of {', '.join(CLIENT_KINDS)}, not {client!r}.", close=CLOSE_POLICY, field="client")
    device = _str(obj, "device", "hello.", CLOSE_POLICY, required=False) or ""
    app = _str(obj, "app", "hello.", CLOSE_POLICY, required=False) or ""
    return Hello(client=client, protocol=version, device=device, app=app)


def parse_frame(obj: dict[str, Any]) -> FrameMsg:
    """Validate a ``frame`` message into a HandFrame (any problem closes the connection 1008)."""
    c = CLOSE_POLICY
    seq = obj.get("seq")
    if type(seq) is not int or not 0 <= seq < 2**53:
        raise ProtocolError("frame.seq must be an integer from 0 to 2^53 - 1.", code="bad_frame", close=c, field="seq")
    try:
        t = _number(obj, "t", "frame.", c)
        hand = obj.get("hand")
        if not isinstance(hand, dict):
            raise ProtocolError("frame.hand must be an object.", close=c, field="hand")
        handedness = _str(hand, "handedness", "frame.hand.", c, required=False) or "right"
        if handedness not in ("right", "left"):
            raise ProtocolError(f"frame.hand.handedness must be 'right' or 'left', not {handedness!r}.", close=c, field="hand.handedness")
        tracked = hand.get("tracked", True)
        if type(tracked) is not bool:
            raise ProtocolError("frame.hand.tracked must be true or false.", close=c, field="hand.tracked")
        if tracked:
            pos, ori = _joints(hand.get("joints"), "frame.hand.joints", c)
            radii = None
            if hand.get("radii") is not None:
                radii = _vector(hand["radii"], N_JOINTS, "frame.hand.radii", c)
            frame = HandFrame(t=t, handedness=handedness, positions=pos, orientations=ori, tracked=True, radii=radii)
        else:
            frame = HandFrame.untracked(t, handedness)
        head = None
        if obj.get("head") is not None:
            h = obj["head"]
            if not isinstance(h, dict):
                raise ProtocolError("frame.head must be an object.", close=c, field="head")
            head = HeadPose(_position(h.get("position"), "frame.head.position", c), _quat_xyzw(h.get("orientation"), "frame.head.orientation", c))
        rtt = _number(obj, "rtt_ms", "frame.", c, required=False)
    except ProtocolError as exc:
        exc.code = "bad_frame"
        raise
    return FrameMsg(seq=seq, frame=frame, head=head, rtt_ms=rtt)


def parse_message(obj: dict[str, Any]) -> Message:
    """Validate any message after the hello. Unknown types and bad control messages get an error
    reply (the connection stays open); malformed frames close it (1008)."""
    kind = obj["type"]
    if kind == "frame":
        return parse_frame(obj)
    if kind == "record":
        action = _str(obj, "action", "record.", None)
        if action not in RECORD_ACTIONS:
            raise ProtocolError(f"record.action must be one of {', '.join(RECORD_ACTIONS)}, not {action!r}.", field="action")
        return RecordMsg(action=action, session=_str(obj, "session", "record.", None, required=False))
    if kind == "calibration":
        action = _str(obj, "action", "calibration.", None)
        if action not in CALIBRATION_ACTIONS:
            raise ProtocolError(f"calibration.action must be one of {', '.join(CALIBRATION_ACTIONS)}, not {action!r}.", field="action")
        index = obj.get("index")
        if action == "capture" and (type(index) is not int or index < 0):
            raise ProtocolError("calibration.index must be a non-negative integer for 'capture'.", field="index")
        matrix = None
        if action == "set":
            rows = obj.get("matrix")
            if not isinstance(rows, list) or len(rows) != 4:
                raise ProtocolError("calibration.matrix must be 4 rows of 4 numbers for 'set'.", field="matrix")
            matrix = np.stack([_vector(r, 4, f"calibration.matrix[{i}]", None) for i, r in enumerate(rows)])
        return CalibrationMsg(action=action, index=index if action == "capture" else None, matrix=matrix)
    if kind == "ping":
        return PingMsg(t=_number(obj, "t", "ping.", None, required=False))
    if kind == "hello":
        raise ProtocolError("hello was already received on this connection.", code="bad_message")
    raise ProtocolError(f"unknown message type {kind!r}.", code="unknown_type", field="type")


# -- encoding (server -> client) --------------------------------------------------------------
def _list(a: Any) -> list:
    return np.asarray(a, dtype=np.float64).ravel().tolist()


def pose_json(pos: Any, quat_wxyz: Any) -> dict[str, list[float | None]]:
    """A base-frame pose for the wire: position (m) and orientation **x, y, z, w** (converted
    here from ardemo's w-first order); unknown (NaN) components are null."""
    return {"position": _finite_list(pos), "orientation": _finite_list(quat_to_xyzw(np.asarray(quat_wxyz, dtype=np.float64)))}


def _finite_list(a: Any) -> list[float | None]:
    """A flat list of floats with NaN/infinity as None (the fast path checks, the slow one fixes)."""
    out = np.asarray(a, dtype=np.float64).ravel().tolist()
    if all(map(math.isfinite, out)):
        return out
    return [x if math.isfinite(x) else None for x in out]


def matrix_json(T: Any) -> list[list[float]]:
    """A 4x4 matrix as 4 rows (row-major)."""
    T = np.asarray(T, dtype=np.float64).reshape(4, 4)
    return [[float(x) for x in row] for row in T]


def finite_or_none(x: float | None) -> float | None:
    """JSON has no NaN: unknown values travel as null."""
    return float(x) if x is not None and math.isfinite(x) else None


def error_json(exc: ProtocolError | str, code: str = "bad_message", seq: int | None = None) -> dict[str, Any]:
    """An ``error`` reply."""
    if isinstance(exc, ProtocolError):
        out: dict[str, Any] = {"type": "error", "code": exc.code, "message": str(exc)}
        if exc.field:
            out["field"] = exc.field
    else:
        out = {"type": "error", "code": code, "message": str(exc)}
    if seq is not None:
        out["seq"] = seq
    return out


def pinch_midpoint(frame: HandFrame) -> NDArray[np.float64] | None:
    """Midpoint of thumb tip and index tip (headset frame, m): where a pinch 'touches'."""
    if not frame.tracked:
        return None
    p = 0.5 * (frame.positions[THUMB_TIP] + frame.positions[INDEX_TIP])
    return p if np.all(np.isfinite(p)) else None


def jsonable(obj: Any) -> Any:
    """``obj`` with numpy values as plain numbers/lists and every NaN or infinity as ``None``
    (JSON has no NaN: an unknown value travels as null, everywhere)."""
    if isinstance(obj, dict):
        return {str(k): jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return jsonable(obj.tolist())
    if isinstance(obj, (bool, np.bool_)):
        return bool(obj)
    if isinstance(obj, (int, np.integer)):
        return int(obj)
    if isinstance(obj, (float, np.floating)):
        return float(obj) if math.isfinite(obj) else None
    return obj


def dumps(obj: dict[str, Any]) -> str:
    """Compact JSON text (orjson: ~10x faster than the standard library for a feedback reply);
    NaN and infinity are written as null, numpy arrays and scalars as numbers."""
    try:
        return orjson.dumps(obj, option=orjson.OPT_SERIALIZE_NUMPY).decode()
    except TypeError:  # something orjson does not know (a non-string key, a numpy array of objects)
        return json.dumps(jsonable(obj), separators=(",", ":"), allow_nan=False)


def scene_json(scene: dict[str, Any] | None) -> dict[str, Any]:
    """Scene arrays (base frame, m) as JSON lists; ``*_quat`` entries are converted from ardemo's
    w-first order to x, y, z, w like every quaternion on the wire."""
    out: dict[str, Any] = {}
    for k, v in (scene or {}).items():
        a = np.asarray(v, dtype=np.float64)
        if k.endswith("quat") and a.shape == (4,):
            a = quat_to_xyzw(a)
        out[k] = jsonable(a)
    return out


def feedback_json(fb: Any, seq: int | None = None, episode: str | None = None, server_ms: float | None = None) -> dict[str, Any]:
    """The one encoding of a :class:`~ardemo.capture.session.Feedback` (headset replies, the
    console's live view, ROS-TCP client summaries): poses in the robot base frame with x, y, z, w
    quaternions, unknown numbers as null."""
    out = {
        "type": "feedback",
        "seq": seq,
        "t": finite_or_none(fb.t),
        "joints": [float(x) for x in fb.joints],
        "target": pose_json(fb.target_pos, fb.target_quat),
        "achieved": pose_json(fb.achieved_pos, fb.achieved_quat),
        "gripper": int(fb.gripper),
        "pinch": finite_or_none(fb.pinch),
        "tracked": bool(fb.tracked),
        "reachable": bool(fb.reachable),
        "warning": bool(fb.reason),
        "reason": fb.reason,
        "pos_error": finite_or_none(fb.pos_error),
        "rot_error": finite_or_none(fb.rot_error),
        "at_limit": bool(fb.at_limit),
        "recording": bool(fb.recording),
        "sample": fb.sample_index,
        "episode": episode,
    }
    if server_ms is not None:
        out["server_ms"] = round(server_ms, 3)
    return out
