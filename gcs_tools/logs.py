"""Reading flight logs (MCAP, JSON messages) by a linear scan.

A linear scan reads every complete chunk, so a log whose writer was killed (no summary, a
truncated last chunk) is read up to its last complete chunk; a cleanly closed log reads whole.
"""
from __future__ import annotations

import json
from collections import defaultdict

from mcap.exceptions import McapError
from mcap.records import Channel, Message, Metadata, Schema
from mcap.stream_reader import StreamReader


class Log:
    def __init__(self, path: str):
        self.path = path
        self.topics: dict[str, list[dict]] = defaultdict(list)
        self.times_ns: dict[str, list[int]] = defaultdict(list)
        self.metadata: dict[str, dict] = {}
        self.schemas: dict[int, Schema] = {}
        self.channels: dict[int, Channel] = {}
        self.complete = True
        with open(path, "rb") as fh:
            try:
                for rec in StreamReader(fh, skip_magic=False, emit_chunks=False).records:
                    if isinstance(rec, Message):
                        ch = self.channels[rec.channel_id]
                        self.topics[ch.topic].append(json.loads(rec.data))
                        self.times_ns[ch.topic].append(rec.log_time)
                    elif isinstance(rec, Channel):
                        self.channels[rec.id] = rec
                    elif isinstance(rec, Schema):
                        self.schemas[rec.id] = rec
                    elif isinstance(rec, Metadata):
                        self.metadata[rec.name] = dict(rec.metadata)
            except (McapError, EOFError, ValueError, KeyError, json.JSONDecodeError, OSError):
                self.complete = False

    def get(self, topic: str) -> list[dict]:
        return self.topics.get(topic, [])
