"""ROS1 ``.bag`` files (format 2.0) written with ``rosbags``: one bag per episode.

Connections carry the real message definitions and MD5 sums of ROS Noetic's types (rosbags'
type store), so ``rosbag info`` / ``rosbag play`` and rospy read them; ``/ardemo/episode`` is
latched. Chunks are uncompressed (every ROS1 reader handles those).
"""

from __future__ import annotations

import os
from pathlib import Path

from ..dataset import Episode
from .common import atomic_target
from .errors import ExportError
from .ros import LATCHED, TOPIC_TYPES, episode_messages, message_definition, rosbags_type, typestore


def write_bag(ep: Episode, path: Path) -> int:
    """Write one episode to the ROS1 bag ``path`` (atomically); the number of messages written."""
    from rosbags.rosbag1 import Writer

    messages = episode_messages(ep)
    tmp = atomic_target(path)
    tmp.unlink(missing_ok=True)
    try:
        with Writer(tmp) as w:
            conns = {}
            present = {m.topic for m in messages}
            for topic, msgtype in TOPIC_TYPES.items():
                if topic not in present:
                    continue
                msgdef, md5 = message_definition(msgtype)
                conns[topic] = w.add_connection(
                    topic, rosbags_type(msgtype), typestore=typestore(), msgdef=msgdef, md5sum=md5,
                    callerid="/ardemo_export", latching=1 if topic in LATCHED else None,
                )
            for m in messages:
                w.write(conns[m.topic], m.time_ns, m.data)
        os.replace(tmp, path)
    except OSError as e:
        tmp.unlink(missing_ok=True)
        raise ExportError(f"could not write {path}: {e.strerror or e}") from None
    return len(messages)
