"""Reading the exported ROS 2 bags back in the tests (rosbags' AnyReader), shared by the rosbag tests."""
from __future__ import annotations

from pathlib import Path

EPOCH = 1_650_000_000_123_456_789
"""The ``--epoch-ns`` the rosbag tests export with, ns since the Unix epoch."""


def read_rosbags(bag: Path) -> dict:
    """``{topic: [(t_ns, message), ...]}`` of every message in ``bag``."""
    from rosbags.highlevel import AnyReader

    out = {}
    with AnyReader([bag]) as r:
        for con, t, raw in r.messages():
            out.setdefault(con.topic, []).append((t, r.deserialize(raw, con.msgtype)))
    return out
