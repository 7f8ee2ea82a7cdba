"""The logs' quicker MCAP paths give what mcap's own give: the writer's ``add_message`` (messages
held and written in batches) the same file bytes, the linear scan (``gcs_tools.logs.Log``) the same
records of whole and cut-short logs, and the records a writer kept in memory
(``gcs_tools.logs.MemoryLog``) the records read back from its file."""
from __future__ import annotations

import io
import json
import random

from mcap.stream_reader import StreamReader
from mcap.writer import CompressionType, Writer

from gcs_tools.logs import Log, MemoryLog
from tandem_common.mcap_log import _Writer, obj, open_json_log, schema_bytes


def _write(cls, out, rng_seed: int, chunk_size: int, messages: int = 3000, **kw):
    rng = random.Random(rng_seed)
    w = cls(out, chunk_size=chunk_size, compression=CompressionType.ZSTD, **kw)
    w.start(profile="", library="test")
    sid = w.register_schema("t", "jsonschema", schema_bytes(obj("t", {"v": {"type": "number"}})))
    chans = [w.register_channel(f"/t{k}", "json", sid) for k in range(3)]
    for i in range(messages):
        t = 100 + i * 4_000_000 + (rng.randrange(-10, 10) if i % 17 == 0 else 0)   # now and then out of order
        w.add_message(rng.choice(chans), t, json.dumps({"v": rng.random()}).encode(), t, i % 5)
        if i % 1000 == 999:
            w.add_metadata(f"m{i}", {"k": str(i)})
        if i % 1500 == 700:
            w.flush()
        if i == 2100:
            chans.append(w.register_channel("/late", "json", sid))   # a channel opened mid-chunk
    w.finish()
    return w


def test_the_writers_add_message_writes_mcaps_bytes():
    for seed, chunk, n in ((0, 1024, 3000), (1, 64 * 1024, 3000), (2, 1 << 20, 3000), (3, 50_000, 5000)):
        a, b = io.BytesIO(), io.BytesIO()
        _write(Writer, a, seed, chunk, n)
        _write(_Writer, b, seed, chunk, n)
        assert a.getvalue() == b.getvalue(), (seed, chunk)


def test_the_records_kept_in_memory_are_the_records_read_back(tmp_path):
    path = tmp_path / "kept.mcap"
    with open(path, "wb") as fh:
        w = _write(_Writer, fh, 4, 16 * 1024, 4000, keep=True)
    back, kept = Log(str(path)), MemoryLog(w.kept)
    assert kept.metadata == back.metadata and set(back.metadata) == {"m999", "m1999", "m2999", "m3999"}
    assert dict(kept.topics) == dict(back.topics) and dict(kept.times_ns) == dict(back.times_ns)
    assert sum(map(len, back.topics.values())) == 4000 and len(back.get("/late")) > 100
    assert kept.get("/t1") == back.get("/t1") and kept.get("/none") == back.get("/none") == []
    assert kept.last_time_s == back.last_time_s and kept.complete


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


def test_the_innovation_records_are_json_dumps_bytes():
    """The autopilot log's innovation records, formatted directly, are what ``json.dumps`` wrote
    (odd values included: zeros of both signs, tiny and huge numbers, NaN and infinities)."""
    import math

    import numpy as np

    from autopilot.estimation.ekf import Innovation
    from autopilot.log.flight_log import innovation_json
    rng = random.Random(5)
    odd = [0.0, -0.0, 1e-300, -5e-324, 1e300, 123456789.125, math.nan, math.inf, -math.inf, 1e16, 0.1]
    def value():
        return rng.choice(odd) if rng.random() < 0.1 else rng.uniform(-10, 10) * 10 ** rng.randint(-8, 8)
    for k in range(3000):
        n = rng.choice((1, 4))
        S = np.array([[value() for _ in range(n)] for _ in range(n)])
        inn = Innovation("gps" if n == 4 else "baro", 0.0, np.array([value() for _ in range(n)]), S, value(),
                         value(), np.bool_(rng.random() < 0.8))
        t_s = rng.randrange(0, 10**9) / 1e6
        want = json.dumps({"t_s": t_s, "sensor": inn.sensor, "y": [float(v) for v in inn.y],
                           "S_diag": [float(v) for v in inn.S.diagonal()], "nis": float(inn.nis),
                           "gate": float(inn.gate), "accepted": bool(inn.accepted)}, separators=(",", ":")).encode()
        assert innovation_json(t_s, inn.sensor, inn) == want, k
