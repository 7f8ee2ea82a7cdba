"""The logs' quicker MCAP paths give what mcap's own give: the writer's ``add_message`` the same
file bytes, the linear scan (``gcs_tools.logs.Log``) the same records of whole and cut-short logs."""
from __future__ import annotations

import io
import json
import random

from mcap.stream_reader import StreamReader
from mcap.writer import CompressionType, Writer

from gcs_tools.logs import Log
from tandem_common.mcap_log import _Writer, obj, open_json_log, schema_bytes


def _write(cls, out, rng_seed: int, chunk_size: int) -> None:
    rng = random.Random(rng_seed)
    w = cls(out, chunk_size=chunk_size, compression=CompressionType.ZSTD)
    w.start(profile="", library="test")
    sid = w.register_schema("t", "jsonschema", schema_bytes(obj("t", {"v": {"type": "number"}})))
    chans = [w.register_channel(f"/t{k}", "json", sid) for k in range(3)]
    for i in range(3000):
        t = 100 + i * 4_000_000 + (rng.randrange(-10, 10) if i % 17 == 0 else 0)   # now and then out of order
        w.add_message(rng.choice(chans), t, json.dumps({"v": rng.random()}).encode(), t, i % 5)
        if i % 1000 == 999:
            w.add_metadata(f"m{i}", {"k": str(i)})
    w.finish()


def test_the_writers_add_message_writes_mcaps_bytes():
    for seed, chunk in ((0, 1024), (1, 64 * 1024), (2, 1 << 20)):
        a, b = io.BytesIO(), io.BytesIO()
        _write(Writer, a, seed, chunk)
        _write(_Writer, b, seed, chunk)
        assert a.getvalue() == b.getvalue(), (seed, chunk)


def _mcap_scan(path):
    """The records as mcap's own reader breaks the chunks up (the scan before the quick path)."""
    topics, times = {}, {}
    channels = {}
    with open(path, "rb") as fh:
        try:
            for rec in StreamReader(fh, skip_magic=False, emit_chunks=False).records:
                name = type(rec).__name__
                if name == "Channel":
                    channels[rec.id] = rec.topic
                elif name == "Message":
                    topics.setdefault(channels[rec.channel_id], []).append(json.loads(rec.data))
                    times.setdefault(channels[rec.channel_id], []).append(rec.log_time)
            complete = True
        except Exception:
            complete = False
    return topics, times, complete


def test_the_linear_scan_reads_what_mcaps_reader_reads_whole_and_cut_short(tmp_path):
    path = tmp_path / "whole.mcap"
    fh, w, ch = open_json_log(str(path), "test", {"/a": obj("a", {"v": {"type": "number"}}),
                                                  "/b": obj("b", {"v": {"type": "number"}})})
    for i in range(20000):
        w.add_message(ch["/a" if i % 3 else "/b"], i * 1000, json.dumps({"v": i * 0.5}).encode(), i * 1000)
        if i % 2000 == 0:
            w.flush()
    w.finish()
    fh.close()
    data = path.read_bytes()
    cuts = [len(data)] + [int(len(data) * f) for f in (0.1, 0.33, 0.5, 0.77, 0.9, 0.999)] + [len(data) - 1]
    for n in cuts:
        p = tmp_path / f"cut{n}.mcap"
        p.write_bytes(data[:n])
        log = Log(str(p))
        topics, times, complete = _mcap_scan(p)
        assert log.complete == complete == (n == len(data)), n
        assert dict(log.topics) == topics and dict(log.times_ns) == times, n
