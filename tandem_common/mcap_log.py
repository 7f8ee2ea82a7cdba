"""MCAP logs as the simulator and the autopilot write them: JSON messages described by JSON
Schemas, zstd-compressed chunks of 1 MiB, one channel per topic.

``open_json_log(path, library, schemas)`` opens the file, starts the writer and registers a
schema and a channel for each topic; the schema helpers (``obj`` and Foxglove's well-known
types) describe the messages.
"""
from __future__ import annotations

import json
from typing import BinaryIO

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


def open_json_log(path: str, library: str, schemas: dict[str, dict]) -> tuple[BinaryIO, Writer, dict[str, int]]:
    """(file, started writer, channel id by topic): a JSON-schema channel for each topic of ``schemas``
    (topic -> schema with its ``title``), in that order."""
    fh = open(path, "wb")
    w = Writer(fh, chunk_size=CHUNK_SIZE, compression=CompressionType.ZSTD)
    w.start(profile="", library=library)
    channels = {}
    for topic, sch in schemas.items():
        sid = w.register_schema(sch["title"], "jsonschema", schema_bytes(sch))
        channels[topic] = w.register_channel(topic, "json", sid)
    return fh, w, channels
