"""The simulator's truth log: one MCAP file per run, JSON messages with JSON Schemas, zstd chunks.

``log_time`` is simulated time. Channels:

- ``/sim/truth``: state at full precision, actual rotor thrusts, rotor commands, armed, wind force
  and moment (``rate_hz``);
- ``/sim/pose``: the vehicle as ``foxglove.FrameTransform`` (``world`` -> ``vehicle``; world x
  forward, y left, z up, so Foxglove's 3D panel shows the flight in the x-z plane) (``rate_hz``,
  at most 50 Hz);
- ``/sim/plant``: every plant parameter, at the start and after each change;
- ``/sim/events``: plant changes, touch-downs, crashes; ``/sim/log``: the same as ``foxglove.Log``,
  and in real time the link's pacing resets and ESC timeouts;
- ``/sim/link``: once a simulated second, the link counters;
- ``/sim/scene``: the scenario's obstacles (``[fence]``) as ``foxglove.SceneUpdate``, at the start.

A chunk is flushed every simulated second, so a killed simulator leaves a readable file.
"""
from __future__ import annotations

import json
import math
import time
from dataclasses import asdict

from tandem_common.mcap_log import FOXGLOVE_LOG, NUMBER as _N, QUATERNION as _QUAT, TIME as _TIME, VECTOR3 as _VEC3
from tandem_common.mcap_log import SCENE_UPDATE, obj as _obj, open_json_log

from . import __version__

SCHEMAS = {
    "/sim/truth": _obj("tandem.SimTruth", {**{k: _N for k in (
        "t_s", "x_m", "z_m", "th_rad", "xd_mps", "zd_mps", "thd_radps", "T_L_N", "T_R_N", "u_L", "u_R",
        "F_W_N", "M_W_Nm")}, "armed": {"type": "boolean"}}),
    "/sim/pose": _obj("foxglove.FrameTransform", {"timestamp": _TIME, "parent_frame_id": {"type": "string"},
                                                  "child_frame_id": {"type": "string"}, "translation": _VEC3,
                                                  "rotation": _QUAT}),
    "/sim/plant": _obj("tandem.PlantParams", {k: _N for k in (
        "t_s", "l_m", "m_kg", "m_p_kg", "l_p_m", "c_t", "c_d_kg_per_m", "tau_s", "T_max_N", "g_mps2", "I_yy_kgm2")}),
    "/sim/events": _obj("tandem.SimEvent", {"event": {"type": "string", "enum": ["plant_change", "touchdown", "crash"]},
                                            "t_s": _N}),
    "/sim/log": FOXGLOVE_LOG,
    "/sim/link": _obj("tandem.SimLink", {"t_s": _N, "counters": {"type": "object"}}),
    "/sim/scene": SCENE_UPDATE,
}


# The per-frame records, formatted directly (about 3x cheaper than json.dumps, and fixed
# precision compresses better): micrometres, microradians, 10 uN. Values are finite by
# construction; a non-finite one falls back to json.dumps with null.
_TRUTH_FMT = ('{"t_s":%.6f,"x_m":%.6f,"z_m":%.6f,"th_rad":%.7f,"xd_mps":%.6f,"zd_mps":%.6f,"thd_radps":%.7f,'
              '"T_L_N":%.5f,"T_R_N":%.5f,"u_L":%.6f,"u_R":%.6f,"armed":%s,"F_W_N":%.5f,"M_W_Nm":%.5f}')
_POSE_FMT = ('{"timestamp":{"sec":%d,"nsec":%d},"parent_frame_id":"world","child_frame_id":"vehicle",'
             '"translation":{"x":%.6f,"y":0.0,"z":%.6f},"rotation":{"x":0.0,"y":%.8f,"z":0.0,"w":%.8f}}')
POSE_MAX_HZ = 50.0   # the 3D view needs no more, whatever the truth rate
_isfinite, _sin, _cos = math.isfinite, math.sin, math.cos


class TruthLog:
    def __init__(self, path: str, sim, seed: int, rate_hz: float, keep: bool = False):
        """``keep``: also keep everything written in memory (``kept``: ``tandem_common.mcap_log.Kept``)."""
        self._fh, self._w, self._ch = open_json_log(path, "tandem-sim", SCHEMAS, keep)
        self.kept = self._w.kept
        sc = sim.scenario
        self._w.add_metadata("run", {"wall_clock_start": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
                                     "scenario": sc.name, "scenario_path": sc.path, "seed": str(seed),
                                     "program": "tandem-sim", "version": __version__})
        self._w.add_metadata("scenario", {f"{s}.{k}": json.dumps(v) for s, d in sc.values.items() for k, v in d.items()})
        self._w.add_metadata("scenario_foreign", {k: json.dumps(v) for k, v in sc.foreign.items()})
        self._w.flush()   # the file says what it is from the start, even if the process dies
        self._sim = sim
        self._period_us = int(round(1e6 / rate_hz)) if rate_hz > 0 else 0
        self._next_us = 0
        self._next_pose_us = 0
        self._pose_period_us = max(self._period_us, int(round(1e6 / POSE_MAX_HZ)))
        self._next_link_us = 0
        self._events = 0
        self._add = self._w.add_message
        self._ch_truth, self._ch_pose = self._ch["/sim/truth"], self._ch["/sim/pose"]
        self.plant(0)
        self._scene(sc.foreign.get("fence", {}))

    def _scene(self, fence: dict) -> None:
        """The scenario's obstacles (its [fence] circles and polygons in the x-z plane) for Foxglove's
        3D panel: a circle is a thin cylinder whose axis is the plane's normal (world y)."""
        if not isinstance(fence, dict):
            return
        zero = {"sec": 0, "nsec": 0}
        red = {"r": 0.9, "g": 0.2, "b": 0.2, "a": 0.5}
        axis_y = {"x": math.sin(math.pi / 4), "y": 0.0, "z": 0.0, "w": math.cos(math.pi / 4)}   # z axis -> world y
        cyl, lines = [], []
        for c in fence.get("circles", []) if isinstance(fence.get("circles"), list) else []:
            try:
                x, z, r = float(c["x_m"]), float(c["z_m"]), float(c["radius_m"])
            except (KeyError, TypeError, ValueError):
                continue
            cyl.append({"pose": {"position": {"x": x, "y": 0.0, "z": z}, "orientation": axis_y},
                        "size": {"x": 2 * r, "y": 2 * r, "z": 0.2}, "bottom_scale": 1.0, "top_scale": 1.0,
                        "color": red if not c.get("inclusion") else {"r": 0.2, "g": 0.8, "b": 0.2, "a": 0.2}})
        for poly in fence.get("polygons", []) if isinstance(fence.get("polygons"), list) else []:
            try:
                pts = [{"x": float(v[0]), "y": 0.0, "z": float(v[1])} for v in poly["vertices"]]
            except (KeyError, TypeError, ValueError, IndexError):
                continue
            lines.append({"type": 1, "pose": {"position": {"x": 0.0, "y": 0.0, "z": 0.0},
                                              "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}},
                          "thickness": 0.1, "scale_invariant": False, "points": pts, "color": red,
                          "colors": [], "indices": []})
        if not cyl and not lines:
            return
        self._put("/sim/scene", 0, {"deletions": [], "entities": [{
            "timestamp": zero, "frame_id": "world", "id": "obstacles", "lifetime": zero, "frame_locked": True,
            "cylinders": cyl, "lines": lines}]})

    def _put(self, topic: str, t_us: int, rec: dict) -> None:
        t_ns = t_us * 1000
        self._w.add_message(self._ch[topic], t_ns, json.dumps(rec, separators=(",", ":")).encode(), t_ns)

    def plant(self, t_us: int) -> None:
        p = self._sim.params
        self._put("/sim/plant", t_us, {"t_s": t_us / 1e6, **asdict(p), "I_yy_kgm2": p.I_yy_kgm2})

    def note(self, t_us: int, text: str, level: int = 3) -> None:
        """A line in ``/sim/log`` (3: warning): what the real-time link did (a pacing reset, an ESC
        timeout)."""
        ns = t_us * 1000
        self._put("/sim/log", t_us, {"timestamp": {"sec": ns // 10**9, "nsec": ns % 10**9}, "level": level,
                                     "message": text, "name": "sim", "file": "", "line": 0})

    def frame(self, frame, cmd, counters: dict | None = None) -> None:
        """After each frame: events when there are new ones, the per-frame channels at the log rate."""
        sim = self._sim
        t_us = frame.t_us
        if len(sim.events) != self._events:
            for e in sim.events[self._events:]:
                et = int(round(e["t_s"] * 1e6))
                self._put("/sim/events", et, e)
                ns = et * 1000
                text = ", ".join(f"{k}={v:.4g}" if isinstance(v, float) else f"{k}={v}"
                                 for k, v in e.items() if k not in ("event", "t_s"))
                self._put("/sim/log", et, {"timestamp": {"sec": ns // 10**9, "nsec": ns % 10**9},
                                           "level": 4 if e["event"] == "crash" else 2,
                                           "message": f"{e['event']}: {text}", "name": "sim", "file": "", "line": 0})
                if e["event"] == "plant_change":
                    self.plant(et)
            self._events = len(sim.events)
        if t_us >= self._next_link_us:
            self._next_link_us = t_us + 1_000_000
            self._put("/sim/link", t_us, {"t_s": t_us / 1e6, "counters": dict(counters or {})})
            self._w.flush()   # a chunk a simulated second: what a SIGKILL can cost
        if not self._period_us or t_us < self._next_us:
            return
        self._next_us = t_us + self._period_us
        s = frame.state
        uL, uR = cmd.fractions()
        t_s = t_us / 1e6
        vals = (t_s, *s, uL, uR, frame.F_W_N, frame.M_W_Nm)
        t_ns = t_us * 1000
        if _isfinite(sum(vals)):
            self._add(self._ch_truth, t_ns, (_TRUTH_FMT % (
                t_s, s[0], s[1], s[2], s[3], s[4], s[5], s[6], s[7], uL, uR, "true" if cmd.armed else "false",
                frame.F_W_N, frame.M_W_Nm)).encode(), t_ns)
        else:
            self._put("/sim/truth", t_us, {k: (v if math.isfinite(v) else None) for k, v in zip(
                ("t_s", "x_m", "z_m", "th_rad", "xd_mps", "zd_mps", "thd_radps", "T_L_N", "T_R_N", "u_L", "u_R",
                 "F_W_N", "M_W_Nm"), vals)} | {"armed": cmd.armed})
            return
        if t_us < self._next_pose_us:
            return
        self._next_pose_us = t_us + self._pose_period_us
        h = -0.5 * s[2]   # nose-up pitch is a negative rotation about the left-pointing y axis
        self._add(self._ch_pose, t_ns, (_POSE_FMT % (
            t_ns // 10**9, t_ns % 10**9, s[0], s[1], _sin(h), _cos(h))).encode(), t_ns)

    def close(self, summary: dict) -> None:
        self._w.add_metadata("summary", {k: json.dumps(v) for k, v in summary.items()})
        self._w.finish()
        self._fh.close()
