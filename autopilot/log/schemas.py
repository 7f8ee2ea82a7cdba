"""JSON Schemas of the log channels, Foxglove's well-known ``foxglove.Log``, and ``tandem.Event``."""
from __future__ import annotations

import json


def obj(title: str, props: dict, required: tuple | None = None) -> dict:
    """An object schema; every property is required unless ``required`` names the ones that are."""
    return {"title": title, "type": "object", "properties": props,
            "required": list(props if required is None else required)}


_TIME = obj("time", {"sec": {"type": "integer", "minimum": 0}, "nsec": {"type": "integer", "minimum": 0}})

# foxglove.Log (https://docs.foxglove.dev/docs/visualization/message-schemas/log): level 1-5
FOXGLOVE_LOG = obj("foxglove.Log", {"timestamp": _TIME, "level": {"type": "integer", "minimum": 0, "maximum": 5},
                                    "message": {"type": "string"}, "name": {"type": "string"},
                                    "file": {"type": "string"}, "line": {"type": "integer", "minimum": 0}})

# tandem.Event: one autopilot event typed (kind: messages.EventKind; fields: a small flat object)
EVENT = obj("tandem.Event", {"t_s": {"type": "number"}, "kind": {"type": "string"}, "text": {"type": "string"},
                             "fields": {"type": "object"}})


def schema_bytes(schema: dict) -> bytes:
    return json.dumps(schema).encode()
