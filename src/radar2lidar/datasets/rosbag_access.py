"""A ROS bag opened for random access by topic and message number, the part of the bag reader
that knows rosbags; `datasets.rosbag` gives the messages their meaning.

Each topic is indexed once, in one pass that keeps 12 header bytes a message (payloads unread):
receive times, and header stamps, which must increase in bag order. A message is then read when
asked for: a cursor per topic serves consecutive messages without seeking, and any other one
restarts at its receive time (an indexed query in ROS 2 bags, an index walk that reads no data
in ROS 1 bags). Every failure is one DatasetError naming the bag and, when known, the topic.
"""

from __future__ import annotations

import threading
import weakref
from contextlib import closing, suppress
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path
from typing import Any

import numpy as np

from radar2lidar.datasets.ros_messages import header_stamps_ns
from radar2lidar.errors import DatasetError

INSTALL = "pip install 'radar2lidar[ros]'"


def _why(e: BaseException) -> str:
    text = str(e).strip()
    return text.splitlines()[0] if text else type(e).__name__


@dataclass(frozen=True)
class TopicIndex:
    """One topic's messages in bag order: receive time, rank among equal receive times, header
    stamp (ns), and the messages themselves when the pass decoded them."""

    bag_ns: np.ndarray
    rank: np.ndarray
    stamp_ns: np.ndarray
    decoded: list


class BagFile:
    """One bag (a ROS 1 .bag, a ROS 2 .db3 / .mcap or rosbag2 folder), opened on first use."""

    def __init__(self, path: Path):
        self.path = path
        self.cdr = path.suffix != ".bag"  # ROS 2 messages are CDR-serialized
        self._lock = threading.RLock()
        self._reader: Any = None
        self._cursors: dict[str, list] = {}
        self._indexes: dict[str, TopicIndex] = {}

    def __getstate__(self) -> dict:
        """Picklable for worker processes: the open bag, its cursors and its decoded messages
        stay behind (they are reopened and re-read there)."""
        dropped = ("_reader", "_lock", "_cursors", "_indexes")
        return {k: v for k, v in self.__dict__.items() if k not in dropped}

    def __setstate__(self, state: dict) -> None:
        self.__dict__.update(state)
        self.__dict__.update(_lock=threading.RLock(), _reader=None, _cursors={}, _indexes={})

    def error(self, topic: str | None, problem: str) -> DatasetError:
        return DatasetError(self.path, f"{topic}: {problem}" if topic else problem)

    @property
    def reader(self) -> Any:
        """The open rosbags AnyReader (opened on first use, closed with this object)."""
        if self._reader is None:
            try:
                from rosbags.highlevel import AnyReader
                from rosbags.typesys import Stores, get_typestore
            except ImportError as e:
                raise self.error(None, f"reading ROS bags needs rosbags: {INSTALL}") from e
            try:
                # a ROS 2 bag need not embed its message definitions: Humble's then apply
                reader = AnyReader([self.path], default_typestore=get_typestore(Stores.ROS2_HUMBLE))
                reader.open()
            except Exception as e:  # noqa: BLE001 - rosbags raises many kinds on a bad file
                hint = "" if self.cdr else "; `rosbag reindex` recovers a ROS 1 bag cut short"
                problem = f"truncated or corrupt bag, no topic readable ({_why(e)}){hint}"
                raise self.error(None, problem) from e
            weakref.finalize(self, _close, reader, self._cursors)
            self._reader = reader
        return self._reader

    @cached_property
    def topic_types(self) -> dict[str, str]:
        """Every topic of the bag and its message type."""
        return {c.topic: c.msgtype for c in self.reader.connections}

    def connections(self, topic: str) -> list:
        return [c for c in self.reader.connections if c.topic == topic]

    def choose(
        self, role: str, types: tuple[str, ...], option: str | None, required: bool = False
    ) -> str | None:
        """The topic of `types` for `role`: the one named by the option, or the only one."""
        found = sorted(t for t, ty in self.topic_types.items() if ty in types)
        wanted = " or ".join(types)
        if option is not None:
            if self.topic_types.get(option) not in types:
                have = self.topic_types.get(option, "no such topic")
                problem = f"not a {wanted} topic ({have}); found: {', '.join(found) or 'none'}"
                raise self.error(option, problem)
            return option
        if len(found) > 1:
            problem = f"several {role} topics ({wanted}): {', '.join(found)}; choose one with "
            raise self.error(None, problem + f"{role.lower()}_topic=")
        if not found and required:
            listed = ", ".join(f"{t} ({ty})" for t, ty in sorted(self.topic_types.items()))
            raise self.error(None, f"no {role} topic ({wanted}); topics: {listed or 'none'}")
        return found[0] if found else None

    def _deserialize(self, topic: str, raw: bytes, msgtype: str, i: int) -> Any:
        try:
            return self.reader.deserialize(raw, msgtype)
        except Exception as e:  # noqa: BLE001
            raise self.error(topic, f"message {i}: undecodable {msgtype} ({_why(e)})") from e

    def index(self, topic: str, decode: bool = False, stamped: bool = True) -> TopicIndex:
        """One pass over a topic: receive times, header stamps (and the messages, if small).
        `stamped`: its messages start with a Header whose stamps must increase."""
        if topic in self._indexes:
            return self._indexes[topic]
        bag_ns, heads, decoded = [], [], []
        try:
            with self._lock, closing(self.reader.messages(self.connections(topic))) as messages:
                for conn, t, raw in messages:
                    if stamped and len(raw) < 12:
                        raise self.error(topic, f"message {len(bag_ns)}: {len(raw)} bytes")
                    if decode:
                        decoded.append(self._deserialize(topic, raw, conn.msgtype, len(bag_ns)))
                    bag_ns.append(t)
                    heads.append(bytes(raw[:12]).ljust(12, b"\0"))
        except DatasetError:
            raise
        except Exception as e:  # noqa: BLE001
            raise self.error(topic, f"truncated or corrupt bag ({_why(e)})") from e
        if not bag_ns:
            raise self.error(topic, "no messages")
        stamps = header_stamps_ns(heads, cdr=self.cdr)
        bad = np.nonzero(np.diff(stamps // 1000) <= 0)[0] if stamped else []
        if len(bad):
            k = int(bad[0]) + 1
            problem = f"header stamps not increasing: message {k} is stamped {stamps[k]} ns, "
            raise self.error(topic, problem + f"after {stamps[k - 1]} ns")
        t = np.asarray(bag_ns, np.int64)
        rank = np.arange(len(t)) - np.searchsorted(t, t, side="left")
        self._indexes[topic] = TopicIndex(t, rank, stamps, decoded)
        return self._indexes[topic]

    def message(self, topic: str, i: int) -> Any:
        """Message i of a topic, deserialized; consecutive calls continue one cursor."""
        idx = self.index(topic)
        if not 0 <= i < len(idx.bag_ns):
            raise IndexError(f"{self.path}: {topic} has {len(idx.bag_ns)} messages, not {i}")
        try:
            with self._lock:
                cursor = self._cursors.get(topic)
                if cursor is None or cursor[1] != i:
                    if cursor is not None:
                        cursor[0].close()
                    conns = self.connections(topic)
                    messages = self.reader.messages(conns, start=int(idx.bag_ns[i]))
                    for _ in range(int(idx.rank[i])):
                        next(messages)
                    cursor = self._cursors[topic] = [messages, i]
                conn, _, raw = next(cursor[0])
                cursor[1] = i + 1
        except Exception as e:  # noqa: BLE001
            if topic in self._cursors:
                self._cursors.pop(topic)[0].close()
            raise self.error(topic, f"message {i}: truncated or corrupt bag ({_why(e)})") from e
        stamp = header_stamps_ns([bytes(raw[:12]).ljust(12, b"\0")], cdr=self.cdr)[0]
        if stamp != idx.stamp_ns[i]:
            raise self.error(topic, f"message {i}: the bag changed since it was indexed")
        return self._deserialize(topic, raw, conn.msgtype, i)


def _close(reader: Any, cursors: dict[str, list]) -> None:
    """Close the cursors, then the bag (SQLite refuses to close under a live query)."""
    for cursor in cursors.values():
        cursor[0].close()
    cursors.clear()
    with suppress(Exception):
        reader.close()
