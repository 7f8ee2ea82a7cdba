"""The autopilot's flight log: one MCAP file per run, JSON messages with JSON Schemas, zstd chunks.

``log_time`` is simulated time (the frame's ``time_usec`` in nanoseconds). Channels:

- ``/autopilot/estimate``: EKF state, covariance diagonal, bias estimates, pitch rate;
- ``/autopilot/reference``: the reference the controller flies, mode and armed state;
- ``/autopilot/truth``: ground truth as received in ``HIL_STATE_QUATERNION`` (analysis only);
- ``/autopilot/control``: controller internals (``s``, ``s_delta``, ``a_hat_out``, ``a_hat_in``,
  ``u1``, ``u2``, ``th_d``, ``F_T,d``, ``M_T,d``) and the rotor commands;
- ``/autopilot/log``: events as ``foxglove.Log``.

Per-tick channels are written at ``rate_hz`` (every n-th frame); events always.
"""
from __future__ import annotations

import json
import math
import time

from mcap.writer import CompressionType, Writer

from .. import params as P

_NUM = {"type": "number"}
_ARR = {"type": "array", "items": {"type": ["number", "null"]}}


def _schema(title: str, props: dict) -> bytes:
    return json.dumps({"title": title, "type": "object", "properties": props}).encode()


SCHEMAS = {
    "/autopilot/estimate": ("tandem.Estimate", {"t_s": _NUM, "x": _ARR, "P_diag": _ARR, "thd_radps": _NUM,
                                                "initialised": {"type": "boolean"}}),
    "/autopilot/reference": ("tandem.Reference", {"t_s": _NUM, "mode": {"type": "string"}, "armed": {"type": "boolean"},
                                                  "x_d_m": _NUM, "z_d_m": _NUM, "xd_d_mps": _NUM, "zd_d_mps": _NUM,
                                                  "xdd_d_mps2": _NUM, "zdd_d_mps2": _NUM}),
    "/autopilot/truth": ("tandem.Truth", {"t_s": _NUM, "x_m": _NUM, "z_m": _NUM, "th_rad": _NUM, "xd_mps": _NUM,
                                          "zd_mps": _NUM, "thd_radps": _NUM}),
    "/autopilot/control": ("tandem.Control", {"t_s": _NUM, "s": _ARR, "s_delta": _ARR, "a_hat_out": _ARR,
                                              "a_hat_in": _ARR, "u1": _NUM, "u2": _NUM, "th_d_rad": _NUM,
                                              "thd_d_radps": _NUM, "F_T_d_N": _NUM, "M_T_d_Nm": _NUM,
                                              "T_L_d_N": _NUM, "T_R_d_N": _NUM, "saturated": {"type": "boolean"},
                                              "u_L": _NUM, "u_R": _NUM}),
}
LOG_SCHEMA = {"title": "foxglove.Log", "type": "object", "properties": {
    "timestamp": {"type": "object", "properties": {"sec": {"type": "integer"}, "nsec": {"type": "integer"}}},
    "level": {"type": "integer"}, "message": {"type": "string"}, "name": {"type": "string"},
    "file": {"type": "string"}, "line": {"type": "integer"}}}


def _f(v):
    return v if v is None or math.isfinite(v) else None


class FlightLog:
    def __init__(self, path: str, ap, meta: dict, rate_hz: float = 50.0):
        self._fh = open(path, "wb")
        self._w = Writer(self._fh, chunk_size=256 * 1024, compression=CompressionType.ZSTD)
        self._w.start(profile="", library="tandem-autopilot")
        self._ch = {}
        for topic, (title, props) in SCHEMAS.items():
            sid = self._w.register_schema(title, "jsonschema", _schema(title, props))
            self._ch[topic] = self._w.register_channel(topic, "json", sid)
        sid = self._w.register_schema("foxglove.Log", "jsonschema", json.dumps(LOG_SCHEMA).encode())
        self._ch["/autopilot/log"] = self._w.register_channel("/autopilot/log", "json", sid)
        self._w.add_metadata("run", {"wall_clock_start": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
                                     "scenario": str(meta.get("scenario")), "controller": ap.controller_name,
                                     "feedback": ap.feedback, "program": "tandem-autopilot"})
        self._w.add_metadata("params", {k: repr(v) for k, v in ap.store.as_dict().items()})
        self._ap = ap
        self._every = max(1, int(round(250.0 / rate_hz))) if rate_hz > 0 else 0
        self._k = 0
        self._events_done = 0

    def _put(self, topic: str, t_ns: int, obj: dict) -> None:
        self._w.add_message(self._ch[topic], t_ns, json.dumps(obj, separators=(",", ":")).encode(), t_ns)

    def tick(self, frame, out) -> None:
        ap = self._ap
        t_ns = frame.t_us * 1000
        t_s = frame.t_us / 1e6
        evs = ap.commander.events + ap.events
        if len(evs) != self._events_done:     # new events (rare): both lists only grow
            for et, text in sorted(evs)[self._events_done:]:
                ens = int(round(et * 1e9))
                self._put("/autopilot/log", ens, {"timestamp": {"sec": ens // 10**9, "nsec": ens % 10**9},
                                                  "level": 2, "message": text, "name": "autopilot", "file": "", "line": 0})
            self._events_done = len(evs)
        if not self._every:
            return
        self._k += 1
        if (self._k - 1) % self._every:
            return
        ekf = ap.ekf
        self._put("/autopilot/estimate", t_ns, {"t_s": t_s, "x": [float(v) for v in ekf.x],
                                                "P_diag": [float(v) for v in ekf.P_diag],
                                                "thd_radps": ekf.pitch_rate_radps, "initialised": ekf.initialised})
        r = out.reference
        rec = {"t_s": t_s, "mode": ap.commander.mode, "armed": out.armed}
        if r is not None:
            rec.update(x_d_m=r.x_d_m, z_d_m=r.z_d_m, xd_d_mps=r.xd_d_mps, zd_d_mps=r.zd_d_mps,
                       xdd_d_mps2=r.xdd_d_mps2, zdd_d_mps2=r.zdd_d_mps2)
        self._put("/autopilot/reference", t_ns, rec)
        tr = frame.truth
        if tr is not None:
            self._put("/autopilot/truth", t_ns, {"t_s": t_s, "x_m": tr.x_m, "z_m": tr.z_m, "th_rad": tr.th_rad,
                                                 "xd_mps": tr.xd_mps, "zd_mps": tr.zd_mps, "thd_radps": tr.thd_radps})
        c = out.control
        rec = {"t_s": t_s, "u_L": out.left, "u_R": out.right}
        if c is not None:
            rec.update(s=[_f(v) for v in c.s], s_delta=[_f(v) for v in c.s_delta],
                       a_hat_out=[_f(v) for v in c.a_hat_out] if c.a_hat_out else None,
                       a_hat_in=[_f(v) for v in c.a_hat_in] if c.a_hat_in else None,
                       u1=_f(c.u1), u2=_f(c.u2), th_d_rad=_f(c.th_d_rad), thd_d_radps=_f(c.thd_d_radps),
                       F_T_d_N=_f(c.F_T_d_N), M_T_d_Nm=_f(c.M_T_d_Nm), T_L_d_N=_f(c.T_L_d_N), T_R_d_N=_f(c.T_R_d_N),
                       saturated=c.saturated)
        self._put("/autopilot/control", t_ns, rec)

    def close(self) -> None:
        self._w.finish()
        self._fh.close()
