"""ROS1 MCAP files (profile ``ros1``) written with ``mcap-ros1-support``: one file per episode.

The messages are the same ROS1 bytes as in the ``.bag`` export (:mod:`.ros`); each schema is the
full ``ros1msg`` definition of ROS Noetic's type, so Foxglove, ``mcap`` CLI and
``mcap_ros1.reader`` decode them. The episode's attributes are also an MCAP metadata record
``ardemo.episode`` (one key ``json``). Chunks are zstd-compressed with CRCs.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

from ..dataset import Episode
from .common import atomic_target
from .errors import ExportError
from .ros import RosMessage, episode_info, episode_messages, message_definition


class _Serialized:
    """What ``mcap_ros1.writer.Writer`` asks of a message: ``_type``, ``_full_text``, ``serialize``."""

    __slots__ = ("_data",)
    _type = ""
    _full_text = ""

    def __init__(self, data: bytes) -> None:
        self._data = data

    def serialize(self, buffer) -> None:  # noqa: ANN001 - a BytesIO from the writer
        buffer.write(self._data)


def _message_class(msgtype: str) -> type[_Serialized]:
    msgdef, _ = message_definition(msgtype)
    return type(msgtype.replace("/", "_"), (_Serialized,), {"_type": msgtype, "_full_text": msgdef, "__slots__": ()})


def write_mcap(ep: Episode, path: Path) -> int:
    """Write one episode to the ROS1 MCAP file ``path`` (atomically); the number of messages."""
    from mcap_ros1.writer import Writer

    messages: list[RosMessage] = episode_messages(ep)
    classes: dict[str, type[_Serialized]] = {}
    tmp = atomic_target(path)
    try:
        with open(tmp, "wb") as f:
            w = Writer(f)
            w.add_metadata("ardemo.episode", {"json": json.dumps(episode_info(ep))})
            seq: dict[str, int] = {}
            for m in messages:
                if m.msgtype not in classes:
                    classes[m.msgtype] = _message_class(m.msgtype)
                cls = classes[m.msgtype]
                seq[m.topic] = seq.get(m.topic, -1) + 1
                w.write_message(m.topic, cls(m.data), log_time=m.time_ns, publish_time=m.time_ns, sequence=seq[m.topic])
            w.finish()
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except OSError as e:
        tmp.unlink(missing_ok=True)
        raise ExportError(f"could not write {path}: {e.strerror or e}") from None
    return len(messages)
