"""Reading flight logs (MCAP, JSON messages) by a linear scan.

A linear scan reads every complete chunk, so a log whose writer was killed (no summary, a
truncated last chunk) is read up to its last complete chunk; a cleanly closed log reads whole.
Other tools read MCAP through its index, which a killed log lacks: ``recover`` rewrites one as a
valid, indexed MCAP (``tandem logs recover``), as the mcap CLI's ``recover`` does.
"""
from __future__ import annotations

import io as _io
import json
import struct
from collections import defaultdict

from mcap.exceptions import McapError
from mcap.data_stream import ReadDataStream
from mcap.opcode import Opcode
from mcap.records import Channel, Chunk, Message, Metadata, Schema
from mcap.stream_reader import StreamReader, get_chunk_data_stream

_MSG_HEAD = struct.Struct("<HIQQ")       # a message record: channel, sequence, log time, publish time
_REC_HEAD = struct.Struct("<BQ")         # any record: opcode, length


class _Msg(tuple):
    """A message read out of a chunk: (channel_id, log_time, data), lighter than mcap's Message."""
    __slots__ = ()
    channel_id = property(lambda self: self[0])
    log_time = property(lambda self: self[1])
    data = property(lambda self: self[2])


def _chunk_records(chunk: Chunk) -> list:
    """A chunk's records, as mcap's ``breakup_chunk`` gives them (the whole chunk or an error),
    its messages read with one struct unpack each (the linear scan's cost was mcap's per-field
    reads)."""
    stream, n = get_chunk_data_stream(chunk)
    data = stream.read(n)
    out: list = []
    i = 0
    msg = Opcode.MESSAGE
    while i < n:
        op, length = _REC_HEAD.unpack_from(data, i)
        i += 9
        end = i + length
        if end > n:
            raise EOFError("a record runs past the end of its chunk")
        if op == msg:
            ch, _, log_time, _ = _MSG_HEAD.unpack_from(data, i)
            out.append(_Msg((ch, log_time, data[i + 22:end])))
        elif op == Opcode.CHANNEL:
            out.append(Channel.read(ReadDataStream(_io.BytesIO(data[i:end]))))
        elif op == Opcode.SCHEMA:
            out.append(Schema.read(ReadDataStream(_io.BytesIO(data[i:end]))))
        i = end
    return out


class _Scan(StreamReader):
    """mcap's stream reader, skipping the message indexes (a linear scan does not use them; reading
    them field by field was a quarter of the scan). A cut-short index ends the scan where it did."""

    def _read_record(self, opcode: int, length: int):
        if opcode == Opcode.MESSAGE_INDEX:
            self._stream.read(length)
            return None
        return super()._read_record(opcode, length)


def _records(records):
    """A stream reader's records with chunks (``emit_chunks=True``) broken up as above."""
    for rec in records:
        if isinstance(rec, Chunk):
            yield from _chunk_records(rec)
        else:
            yield rec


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
                for rec in _records(_Scan(fh, skip_magic=False, emit_chunks=True).records):
                    if isinstance(rec, _Msg):
                        ch = self.channels[rec.channel_id]
                        self.topics[ch.topic].append(json.loads(rec.data))
                        self.times_ns[ch.topic].append(rec.log_time)
                    elif isinstance(rec, Message):
                        ch = self.channels[rec.channel_id]
                        self.topics[ch.topic].append(json.loads(rec.data))
                        self.times_ns[ch.topic].append(rec.log_time)
                    elif isinstance(rec, Channel):
                        self.channels[rec.id] = rec
                    elif isinstance(rec, Schema):
                        self.schemas[rec.id] = rec
                    elif isinstance(rec, Metadata):
                        self.metadata[rec.name] = dict(rec.metadata)
            except (McapError, EOFError, ValueError, KeyError, json.JSONDecodeError, OSError, struct.error):
                self.complete = False

    def get(self, topic: str) -> list[dict]:
        return self.topics.get(topic, [])

    @property
    def last_time_s(self) -> float | None:
        """The latest record's log time (s): how far a log whose summary is missing got."""
        last = [t[-1] for t in self.times_ns.values() if t]
        return max(last) / 1e9 if last else None


class MemoryLog(Log):
    """A log as ``Log`` reads it, from what its writer kept in memory (``tandem_common.mcap_log.Kept``:
    the same message bytes, decoded by the same JSON parser, so the same records) instead of from
    the file: a flight's summary without reading back the logs it has just written. A topic's
    records are decoded when first asked for (``get``); ``topics`` and ``times_ns`` decode them all."""

    def __init__(self, kept, path: str = ""):
        self.path = path
        self.metadata = {k: dict(v) for k, v in kept.metadata.items()}
        self.schemas, self.channels = {}, {}
        self.complete = True
        names = kept.topics
        self._raw: dict[str, list] = defaultdict(list)
        self._times: dict[str, list[int]] = defaultdict(list)
        for channel_id, log_time, data, _, _ in kept.messages:
            topic = names[channel_id]
            self._raw[topic].append(data)
            self._times[topic].append(log_time)
        self._decoded: dict[str, list[dict]] = {}

    def get(self, topic: str) -> list[dict]:
        got = self._decoded.get(topic)
        if got is None:
            loads = json.loads
            got = self._decoded[topic] = [loads(d) for d in self._raw.get(topic, ())]
        return got

    @property
    def topics(self) -> dict[str, list[dict]]:
        return defaultdict(list, {t: self.get(t) for t in self._raw})

    @property
    def times_ns(self) -> dict[str, list[int]]:
        return self._times


# -- recovering a killed log ---------------------------------------------------------------------
def recover(path: str, out: str | None = None) -> dict:
    """Rewrite the MCAP log at ``path`` (one whose writer was killed: no summary, a truncated last
    chunk) as a valid, indexed MCAP with every whole record up to the first broken one, as the mcap
    CLI's ``recover`` does: its schemas, channels, messages, metadata and attachments. Written to
    ``out`` (default: in place, through a temporary file). Returns counts and whether the input was
    already whole."""
    import os
    from mcap.records import Attachment, Header
    from mcap.writer import CompressionType, Writer

    dest = out or path
    tmp = dest + ".recovering"
    counts = {"messages": 0, "channels": 0, "schemas": 0, "metadata": 0, "attachments": 0}
    whole = True
    profile, library = "", "tandem logs recover"
    schema_ids: dict[int, int] = {}
    channel_ids: dict[int, int] = {}
    pending: dict[int, Channel] = {}
    last_ns = None
    with open(path, "rb") as fh, open(tmp, "wb") as oh:
        w = None

        def writer():
            nonlocal w
            if w is None:
                w = Writer(oh, compression=CompressionType.ZSTD)
                w.start(profile=profile, library=library)
            return w
        try:
            for rec in StreamReader(fh, skip_magic=False, emit_chunks=False).records:
                if isinstance(rec, Header):
                    profile, library = rec.profile, rec.library or library
                elif isinstance(rec, Schema):
                    if rec.id not in schema_ids:
                        schema_ids[rec.id] = writer().register_schema(rec.name, rec.encoding, rec.data)
                        counts["schemas"] += 1
                elif isinstance(rec, Channel):
                    pending[rec.id] = rec
                elif isinstance(rec, Message):
                    if rec.channel_id not in channel_ids:
                        ch = pending[rec.channel_id]
                        channel_ids[rec.channel_id] = writer().register_channel(
                            ch.topic, ch.message_encoding, schema_ids.get(ch.schema_id, 0), dict(ch.metadata))
                        counts["channels"] += 1
                    writer().add_message(channel_ids[rec.channel_id], rec.log_time, rec.data, rec.publish_time,
                                         rec.sequence)
                    counts["messages"] += 1
                    last_ns = rec.log_time if last_ns is None else max(last_ns, rec.log_time)
                elif isinstance(rec, Metadata):
                    writer().add_metadata(rec.name, dict(rec.metadata))
                    counts["metadata"] += 1
                elif isinstance(rec, Attachment):
                    writer().add_attachment(rec.create_time, rec.log_time, rec.name, rec.media_type, rec.data)
                    counts["attachments"] += 1
        except (McapError, EOFError, ValueError, KeyError, OSError, struct.error):   # a record cut short
            whole = False
        for cid, ch in pending.items():          # channels that carried no message yet
            if cid not in channel_ids:
                channel_ids[cid] = writer().register_channel(ch.topic, ch.message_encoding,
                                                             schema_ids.get(ch.schema_id, 0), dict(ch.metadata))
                counts["channels"] += 1
        writer().finish()
    os.replace(tmp, dest)
    return {"path": dest, "was_whole": whole, "last_time_s": None if last_ns is None else last_ns / 1e9, **counts}
