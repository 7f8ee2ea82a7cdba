"""MCAP logs as the simulator and the autopilot write them: JSON messages described by JSON
Schemas, zstd-compressed chunks of 1 MiB, one channel per topic.

``open_json_log(path, library, schemas)`` opens the file, starts the writer and registers a
schema and a channel for each topic; the schema helpers (``obj`` and Foxglove's well-known
types) describe the messages.
"""
from __future__ import annotations

import json
import struct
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


class _Writer(Writer):
    """mcap's writer with a quicker ``add_message`` for chunked files: the same bookkeeping (the
    statistics, the chunk's time span and message index) and the same bytes (one record written
    whole instead of field by field; tests/unit/test_mcap_fast_paths.py compares the files), a third of
    the cost of the 250-messages-a-second logs. Falls back to mcap's own when its internals are not
    the ones this was written against (mcap 1.x)."""

    def add_message(self, channel_id: int, log_time: int, data: bytes, publish_time: int, sequence: int = 0):
        cb = getattr(self, "_Writer__chunk_builder", None)
        st = getattr(self, "_Writer__statistics", None)
        finalize = getattr(self, "_Writer__maybe_finalize_chunk", None)
        if cb is None or st is None or finalize is None or not hasattr(cb, "message_indices"):
            return super().add_message(channel_id, log_time, data, publish_time, sequence)
        if st.message_count == 0:
            st.message_start_time = log_time
        else:
            st.message_start_time = min(log_time, st.message_start_time)
        st.message_end_time = max(log_time, st.message_end_time)
        st.channel_message_counts[channel_id] += 1
        st.message_count += 1
        if cb.num_messages == 0:
            cb.message_start_time = log_time
        else:
            cb.message_start_time = min(cb.message_start_time, log_time)
        cb.message_end_time = max(cb.message_end_time, log_time)
        index = cb.message_indices.get(channel_id)
        if index is None:
            index = cb.message_indices[channel_id] = MessageIndex(channel_id=channel_id, records=[])
        rw = cb.record_writer
        index.records.append((log_time, rw.count))
        cb.num_messages += 1
        rw.write(_MESSAGE_HEAD.pack(Opcode.MESSAGE, 22 + len(data), channel_id, sequence, log_time, publish_time))
        rw.write(data)
        finalize()


def open_json_log(path: str, library: str, schemas: dict[str, dict]) -> tuple[BinaryIO, Writer, dict[str, int]]:
    """(file, started writer, channel id by topic): a JSON-schema channel for each topic of ``schemas``
    (topic -> schema with its ``title``), in that order."""
    fh = open(path, "wb")
    w = _Writer(fh, chunk_size=CHUNK_SIZE, compression=CompressionType.ZSTD)
    w.start(profile="", library=library)
    channels = {}
    for topic, sch in schemas.items():
        sid = w.register_schema(sch["title"], "jsonschema", schema_bytes(sch))
        channels[topic] = w.register_channel(topic, "json", sid)
    return fh, w, channels
