"""The simulator's truth log: one MCAP file per run, JSON messages with JSON Schemas, zstd chunks.

``log_time`` is simulated time. Channels: ``/sim/truth`` (state at full precision, actual rotor
thrusts, rotor commands, wind force and moment) at ``rate_hz``; ``/sim/plant`` (every plant
parameter, at the start and after each change); ``/sim/events`` (plant changes, touch-downs,
crashes); ``/sim/log`` (the same events as ``foxglove.Log``).
"""
from __future__ import annotations

import json
import time
from dataclasses import asdict

from mcap.writer import CompressionType, Writer

_NUM = {"type": "number"}
_SCHEMAS = {
    "/sim/truth": ("tandem.SimTruth", {k: _NUM for k in (
        "t_s", "x_m", "z_m", "th_rad", "xd_mps", "zd_mps", "thd_radps", "T_L_N", "T_R_N", "u_L", "u_R",
        "F_W_N", "M_W_Nm")} | {"armed": {"type": "boolean"}}),
    "/sim/plant": ("tandem.PlantParams", {k: _NUM for k in (
        "t_s", "l_m", "m_kg", "m_p_kg", "l_p_m", "c_t", "c_d_kg_per_m", "tau_s", "T_max_N", "g_mps2", "I_yy_kgm2")}),
    "/sim/events": ("tandem.SimEvent", {"event": {"type": "string"}, "t_s": _NUM}),
    "/sim/log": ("foxglove.Log", {"timestamp": {"type": "object", "properties": {
        "sec": {"type": "integer"}, "nsec": {"type": "integer"}}}, "level": {"type": "integer"},
        "message": {"type": "string"}, "name": {"type": "string"}, "file": {"type": "string"}, "line": {"type": "integer"}}),
}


class TruthLog:
    def __init__(self, path: str, sim, seed: int, rate_hz: float):
        self._fh = open(path, "wb")
        self._w = Writer(self._fh, chunk_size=256 * 1024, compression=CompressionType.ZSTD)
        self._w.start(profile="", library="tandem-sim")
        self._ch = {}
        for topic, (title, props) in _SCHEMAS.items():
            sid = self._w.register_schema(title, "jsonschema",
                                          json.dumps({"title": title, "type": "object", "properties": props}).encode())
            self._ch[topic] = self._w.register_channel(topic, "json", sid)
        sc = sim.scenario
        self._w.add_metadata("run", {"wall_clock_start": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
                                     "scenario": sc.name, "scenario_path": sc.path, "seed": str(seed),
                                     "program": "tandem-sim"})
        self._w.add_metadata("scenario", {f"{s}.{k}": json.dumps(v) for s, d in sc.values.items() for k, v in d.items()})
        self._sim = sim
        self._every = max(1, int(round(sim.frame_rate_hz / rate_hz))) if rate_hz > 0 else 0
        self._k = 0
        self._events = 0
        self.plant(0)

    def _put(self, topic: str, t_us: int, obj: dict) -> None:
        t_ns = t_us * 1000
        self._w.add_message(self._ch[topic], t_ns, json.dumps(obj, separators=(",", ":")).encode(), t_ns)

    def plant(self, t_us: int) -> None:
        p = self._sim.params
        self._put("/sim/plant", t_us, {"t_s": t_us / 1e6, **asdict(p), "I_yy_kgm2": p.I_yy_kgm2})

    def frame(self, frame, cmd) -> None:
        sim = self._sim
        if len(sim.events) != self._events:
            for e in sim.events[self._events:]:
                t_us = int(round(e["t_s"] * 1e6))
                self._put("/sim/events", t_us, e)
                ns = t_us * 1000
                text = ", ".join(f"{k}={v:.4g}" if isinstance(v, float) else f"{k}={v}" for k, v in e.items() if k not in ("event", "t_s"))
                self._put("/sim/log", t_us, {"timestamp": {"sec": ns // 10**9, "nsec": ns % 10**9},
                                             "level": 4 if e["event"] == "crash" else 2,
                                             "message": f"{e['event']}: {text}", "name": "sim", "file": "", "line": 0})
                if e["event"] == "plant_change":
                    self.plant(t_us)
            self._events = len(sim.events)
        if not self._every:
            return
        self._k += 1
        if (self._k - 1) % self._every:
            return
        s = frame.state
        uL, uR = cmd.fractions()
        self._put("/sim/truth", frame.t_us, {
            "t_s": frame.t_us / 1e6, "x_m": s[0], "z_m": s[1], "th_rad": s[2], "xd_mps": s[3], "zd_mps": s[4],
            "thd_radps": s[5], "T_L_N": s[6], "T_R_N": s[7], "u_L": uL, "u_R": uR, "armed": cmd.armed,
            "F_W_N": frame.F_W_N, "M_W_Nm": frame.M_W_Nm})

    def close(self, summary: dict) -> None:
        self._w.add_metadata("summary", {k: json.dumps(v) for k, v in summary.items()})
        self._w.finish()
        self._fh.close()
