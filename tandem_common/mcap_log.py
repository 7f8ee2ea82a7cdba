"""MCAP logs as the simulator and the autopilot write them: JSON messages described by JSON
Schemas, zstd-compressed chunks of 1 MiB, one channel per topic.

``open_json_log(path, library, schemas)`` opens the file, starts the writer and registers a
schema and a channel for each topic; the schema helpers (``obj`` and Foxglove's well-known
types) describe the messages.
"""
from __future__ import annotations

import json
import struct
from collections import Counter
from itertools import chain
from typing import BinaryIO

from mcap.opcode import Opcode
from mcap.records import MessageIndex
from mcap.writer import CompressionType, Writer

CHUNK_SIZE = 1024 * 1024


def obj(title: str, props: dict, required: tuple | list | None = None) -> dict:
    """An object schema; every property is required unless ``required`` names the ones that are."""
    return {"title": title, "type": "object", "properties": props,
            "required": list(props if required is None else required)}


def schema_bytes(schema: dict) -> bytes:
    return json.dumps(schema).encode()


NUMBER = {"type": "number"}
TIME = obj("time", {"sec": {"type": "integer", "minimum": 0}, "nsec": {"type": "integer", "minimum": 0}})
VECTOR3 = obj("foxglove.Vector3", {"x": NUMBER, "y": NUMBER, "z": NUMBER})
QUATERNION = obj("foxglove.Quaternion", {"x": NUMBER, "y": NUMBER, "z": NUMBER, "w": NUMBER})
# foxglove.Log (https://docs.foxglove.dev/docs/visualization/message-schemas/log): level 1-5
FOXGLOVE_LOG = obj("foxglove.Log", {"timestamp": TIME, "level": {"type": "integer", "minimum": 0, "maximum": 5},
                                    "message": {"type": "string"}, "name": {"type": "string"},
                                    "file": {"type": "string"}, "line": {"type": "integer", "minimum": 0}})
_COLOR = obj("foxglove.Color", {"r": NUMBER, "g": NUMBER, "b": NUMBER, "a": NUMBER})
_POSE = obj("foxglove.Pose", {"position": VECTOR3, "orientation": QUATERNION})
# foxglove.SceneUpdate with the primitives the logs use (cylinders for circles, line strips)
SCENE_UPDATE = obj("foxglove.SceneUpdate", {
    "deletions": {"type": "array"},
    "entities": {"type": "array", "items": obj("foxglove.SceneEntity", {
        "timestamp": TIME, "frame_id": {"type": "string"}, "id": {"type": "string"},
        "lifetime": TIME, "frame_locked": {"type": "boolean"},
        "cylinders": {"type": "array", "items": obj("foxglove.CylinderPrimitive", {
            "pose": _POSE, "size": VECTOR3, "bottom_scale": NUMBER, "top_scale": NUMBER, "color": _COLOR})},
        "lines": {"type": "array", "items": obj("foxglove.LinePrimitive", {
            "type": {"type": "integer", "enum": [0, 1, 2]}, "pose": _POSE,
            "thickness": NUMBER, "scale_invariant": {"type": "boolean"},
            "points": {"type": "array", "items": VECTOR3}, "color": _COLOR,
            "colors": {"type": "array"}, "indices": {"type": "array"}})}})}})


def line_strip(points_xz, color: dict, thickness_m: float = 0.1) -> dict:
    """A ``foxglove.LinePrimitive`` line strip through ``(x, z)`` points of the flight plane (world y = 0)."""
    return {"type": 0, "pose": {"position": {"x": 0.0, "y": 0.0, "z": 0.0},
                                "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}},
            "thickness": thickness_m, "scale_invariant": False,
            "points": [{"x": float(x), "y": 0.0, "z": float(z)} for x, z in points_xz], "color": color,
            "colors": [], "indices": []}


_MESSAGE_HEAD = struct.Struct("<BQHIQQ")   # opcode, record length, channel, sequence, log time, publish time
_MESSAGE_HEAD_LEN = 31                      # the record's opcode and length, then its 22 bytes of fields
BATCH = 1024                                # messages held before they are written into the chunk


class _MessageIndex(MessageIndex):
    """mcap's message index record, written with one struct pack instead of two calls a message
    (the same bytes: tests/unit/test_mcap_fast_paths.py compares the files)."""

    def write(self, stream):
        n = len(self.records)
        stream.start_record(Opcode.MESSAGE_INDEX)
        stream.write(struct.pack(f"<HI{2 * n}Q", self.channel_id, 16 * n, *chain.from_iterable(self.records)))
        stream.finish_record()


class Kept:
    """What a writer wrote, kept in memory (``open_json_log(..., keep=True)``): the channels'
    topics by id, every message as ``(channel id, log time, data, publish time, sequence)`` in
    the order written, and the metadata records by name; ``gcs_tools.logs.MemoryLog`` reads it as
    ``Log`` reads the file."""

    def __init__(self):
        self.topics: dict[int, str] = {}
        self.messages: list[tuple] = []
        self.metadata: dict[str, dict] = {}


class _Writer(Writer):
    """mcap's writer with a quicker ``add_message`` for chunked files, the same bytes
    (tests/unit/test_mcap_fast_paths.py compares the files): messages are held (up to ``BATCH``)
    and written into the chunk in one go before anything else is written (a schema, a channel,
    metadata, an attachment, a flush, the end), with the same bookkeeping one by one (the
    statistics, the chunk's time span and message index, a chunk finished where mcap finishes
    it), each record written whole instead of field by field. Falls back to mcap's own when its
    internals are not the ones this was written against (mcap 1.x). ``kept``: a ``Kept`` that
    also holds everything written, or None."""

    def __init__(self, *args, keep: bool = False, **kwargs):
        super().__init__(*args, **kwargs)
        self._held: list = []
        self.kept = Kept() if keep else None

    def add_message(self, channel_id: int, log_time: int, data: bytes, publish_time: int, sequence: int = 0):
        held = self._held
        held.append((channel_id, log_time, data, publish_time, sequence))
        if len(held) >= BATCH:
            self._write_held()

    def _write_held(self) -> None:
        held = self._held
        if not held:
            return
        self._held = []
        if self.kept is not None:
            self.kept.messages.extend(held)
        cb = getattr(self, "_Writer__chunk_builder", None)
        st = getattr(self, "_Writer__statistics", None)
        finalize = getattr(self, "_Writer__maybe_finalize_chunk", None)
        size = getattr(self, "_Writer__chunk_size", None)
        if (cb is None or st is None or finalize is None or not isinstance(size, int)
                or not hasattr(cb, "message_indices") or not hasattr(cb, "record_writer")):
            for m in held:
                Writer.add_message(self, *m)
            return
        head, op, head_len = _MESSAGE_HEAD.pack, Opcode.MESSAGE, _MESSAGE_HEAD_LEN
        counts, indices = st.channel_message_counts, cb.message_indices
        rw = cb.record_writer
        n, i = len(held), 0
        while i < n:        # one pass a chunk: the messages up to the one that fills it, or the last
            offset = rw.count
            parts: list = []
            for k in range(i, n):
                channel_id, log_time, data, publish_time, sequence = held[k]
                index = indices.get(channel_id)
                if index is None:
                    index = indices[channel_id] = _MessageIndex(channel_id=channel_id, records=[])
                index.records.append((log_time, offset))
                parts.append(head(op, 22 + len(data), channel_id, sequence, log_time, publish_time))
                parts.append(data)
                offset += head_len + len(data)
                if offset > size:      # where mcap finishes a chunk (after the message that fills it)
                    break
            seg = held[i:k + 1]
            i = k + 1
            rw.write(b"".join(parts))
            # the bookkeeping mcap does message by message, for the pass at once (the same values:
            # the first message's time, then the least and the greatest; counts in first-seen order)
            times = [m[1] for m in seg]
            lo, hi = min(times), max(times)
            st.message_start_time = lo if st.message_count == 0 else min(lo, st.message_start_time)
            st.message_end_time = max(hi, st.message_end_time)
            st.message_count += len(seg)
            for channel_id, c in Counter([m[0] for m in seg]).items():
                counts[channel_id] += c
            cb.message_start_time = lo if cb.num_messages == 0 else min(cb.message_start_time, lo)
            cb.message_end_time = max(cb.message_end_time, hi)
            cb.num_messages += len(seg)
            finalize()

    # everything else is written after the messages held
    def add_attachment(self, *args, **kwargs):
        self._write_held()
        return super().add_attachment(*args, **kwargs)

    def add_metadata(self, name: str, data: dict):
        self._write_held()
        if self.kept is not None:
            self.kept.metadata[name] = dict(data)
        return super().add_metadata(name, data)

    def register_schema(self, *args, **kwargs):
        self._write_held()
        return super().register_schema(*args, **kwargs)

    def register_channel(self, topic: str, *args, **kwargs):
        self._write_held()
        cid = super().register_channel(topic, *args, **kwargs)
        if self.kept is not None:
            self.kept.topics[cid] = topic
        return cid

    def flush(self):
        self._write_held()
        return super().flush()

    def finish(self):
        self._write_held()
        return super().finish()


def open_json_log(path: str, library: str, schemas: dict[str, dict],
                  keep: bool = False) -> tuple[BinaryIO, Writer, dict[str, int]]:
    """(file, started writer, channel id by topic): a JSON-schema channel for each topic of ``schemas``
    (topic -> schema with its ``title``), in that order. ``keep``: the writer's ``kept`` holds
    everything written (``Kept``)."""
    fh = open(path, "wb")
    w = _Writer(fh, chunk_size=CHUNK_SIZE, compression=CompressionType.ZSTD, keep=keep)
    w.start(profile="", library=library)
    channels = {}
    for topic, sch in schemas.items():
        sid = w.register_schema(sch["title"], "jsonschema", schema_bytes(sch))
        channels[topic] = w.register_channel(topic, "json", sid)
    return fh, w, channels
