"""The autopilot's flight log: one MCAP file per run, JSON messages with JSON Schemas, zstd chunks.

``log_time`` is simulated time (the frame's ``time_usec``, in nanoseconds). Channels:

- ``/autopilot/estimate``: EKF state, covariance diagonal, pitch rate (``rate_hz``);
- ``/autopilot/reference``: the reference flown, with mode and armed state (``rate_hz``);
- ``/autopilot/truth``: ground truth as received in ``HIL_STATE_QUATERNION``, for analysis only;
- ``/autopilot/control``: controller internals (``s``, ``s_delta``, ``a_hat_out``, ``a_hat_in``,
  ``u1``, ``u2``, ``th_d``, ``F_T,d``, ``M_T,d``; ``w_hat``, the wind estimate ``[x force N, z force
  N, moment N m]`` before ``c_t``, when the law has one) and the rotor commands (``rate_hz``);
- ``/autopilot/innovation``: every gated EKF measurement (innovation, ``S`` diagonal, NIS, gate,
  accepted);
- ``/autopilot/params``: every parameter, when the flight starts and after each change (a ground
  station's ``PARAM_SET``); the ``params`` metadata holds the values at start-up;
- ``/autopilot/status``: once a simulated second: mode, armed, faults, EKF and link counters;
- ``/autopilot/log``: events as ``foxglove.Log`` (their text, as sent in ``STATUSTEXT``);
- ``/autopilot/plan``: the mission planner's legs as a ``foxglove.SceneUpdate`` (a line strip per
  leg, beside the simulator's ``/sim/scene``), each time a leg is planned;
- ``/autopilot/events``: the same events typed: ``kind`` (``messages.EventKind``), ``text``,
  ``fields`` (e.g. ``{"seq": 3}``, ``{"from": "HOLD", "to": "MISSION"}``); tools read these.

The log reads what a tick returns (``TickResult``: output, ``VehicleStatus``, events), the
parameter store, and the estimator's internals (state, covariance, innovations, counters), which
it records read-only.

The writer flushes a chunk every simulated second, so a process killed with SIGKILL leaves a
file that a linear scan reads up to the last flushed second.
"""
from __future__ import annotations

import json
import math
import time
from dataclasses import asdict

from tandem_common.mcap_log import FOXGLOVE_LOG, SCENE_UPDATE, line_strip, obj, open_json_log

_N = {"type": "number"}
# tandem.Event: one autopilot event, typed (kind: messages.EventKind; fields: a small flat object)
EVENT = obj("tandem.Event", {"t_s": _N, "kind": {"type": "string"}, "text": {"type": "string"},
                             "fields": {"type": "object"}})
_NN = {"type": ["number", "null"]}
_B = {"type": "boolean"}
_S = {"type": "string"}
_ARR = {"type": "array", "items": _NN}
_OPT_ARR = {"type": ["array", "null"], "items": _NN}

SCHEMAS = {
    "/autopilot/estimate": obj("tandem.Estimate", {"t_s": _N, "x": _ARR, "P_diag": _ARR, "thd_radps": _N,
                                                   "initialised": _B}),
    "/autopilot/reference": obj("tandem.Reference", {"t_s": _N, "mode": _S, "armed": _B, "x_d_m": _N, "z_d_m": _N,
                                                     "xd_d_mps": _N, "zd_d_mps": _N, "xdd_d_mps2": _N,
                                                     "zdd_d_mps2": _N}, required=("t_s", "mode", "armed")),
    "/autopilot/truth": obj("tandem.Truth", {k: _N for k in ("t_s", "x_m", "z_m", "th_rad", "xd_mps", "zd_mps",
                                                             "thd_radps")}),
    "/autopilot/control": obj("tandem.Control", {
        "t_s": _N, "u_L": _N, "u_R": _N, "s": _ARR, "s_delta": _ARR, "a_hat_out": _OPT_ARR, "a_hat_in": _OPT_ARR,
        "u1": _NN, "u2": _NN, "th_d_rad": _NN, "thd_d_radps": _NN, "F_T_d_N": _NN, "M_T_d_Nm": _NN,
        "T_L_d_N": _NN, "T_R_d_N": _NN, "saturated": _B, "w_hat": _OPT_ARR}, required=("t_s", "u_L", "u_R")),
    "/autopilot/innovation": obj("tandem.Innovation", {"t_s": _N, "sensor": _S, "y": _ARR, "S_diag": _ARR,
                                                       "nis": _N, "gate": _N, "accepted": _B}),
    "/autopilot/status": obj("tandem.AutopilotStatus", {"t_s": _N, "mode": _S, "armed": _B, "faults": {"type": "integer"},
                                                        "ekf": {"type": "object"}, "link": {"type": "object"}}),
    "/autopilot/params": obj("tandem.Params", {"t_s": _N, "params": {"type": "object",
                                                                     "additionalProperties": _N}}),
    "/autopilot/log": FOXGLOVE_LOG,
    "/autopilot/events": EVENT,
    "/autopilot/plan": SCENE_UPDATE,
}
_PLAN_COLOR = {"r": 0.2, "g": 0.5, "b": 1.0, "a": 0.9}


def _f(v):
    return v if v is None or math.isfinite(v) else None


# Per-tick records formatted directly (about 3x cheaper than json.dumps; fixed precision
# compresses better); anything non-finite falls back to json.dumps with null.
_EST_FMT = ('{"t_s":%.6f,"x":[%.6f,%.6f,%.7f,%.6f,%.6f,%.8f,%.6f,%.6f],'
            '"P_diag":[%.4e,%.4e,%.4e,%.4e,%.4e,%.4e,%.4e,%.4e],"thd_radps":%.7f,"initialised":%s}')
_REF_FMT = ('{"t_s":%.6f,"mode":"%s","armed":%s,"x_d_m":%.6f,"z_d_m":%.6f,"xd_d_mps":%.6f,"zd_d_mps":%.6f,'
            '"xdd_d_mps2":%.6f,"zdd_d_mps2":%.6f}')
_TRUTH_FMT = '{"t_s":%.6f,"x_m":%.6f,"z_m":%.6f,"th_rad":%.7f,"xd_mps":%.6f,"zd_mps":%.6f,"thd_radps":%.7f}'
_CTL_FMT = ('{"t_s":%.6f,"u_L":%.6f,"u_R":%.6f,"s":[%.6f,%.6f,%.6f],"s_delta":[%.6f,%.6f,%.6f],'
            '"a_hat_out":[%.6f,%.6f],"a_hat_in":[%.6f,%.6f],"u1":%.5f,"u2":%.5f,"th_d_rad":%.7f,'
            '"thd_d_radps":%.7f,"F_T_d_N":%.5f,"M_T_d_Nm":%.5f,"T_L_d_N":%.5f,"T_R_d_N":%.5f,"saturated":%s}')
_CTL_W_FMT = _CTL_FMT[:-1] + ',"w_hat":[%.5f,%.5f,%.5f]}'   # with a wind estimate



_INNOV_FMT = '{"t_s":%r,"sensor":%s,"y":[%s],"S_diag":[%s],"nis":%r,"gate":%r,"accepted":%s}'
_SENSOR_JSON: dict = {}


def innovation_json(t_s: float, sensor: str, inn) -> bytes:
    """An ``/autopilot/innovation`` record: ``json.dumps`` of it (compact separators) byte for byte,
    formatted directly when every number is finite (``repr`` of a float is what ``json`` writes;
    tests/unit/test_mcap_fast_paths.py compares the two); otherwise ``json.dumps`` itself (``NaN``)."""
    ys, ss = inn.y.tolist(), inn.S.diagonal().tolist()
    nis, gate = float(inn.nis), float(inn.gate)
    quoted = _SENSOR_JSON.get(sensor)
    if quoted is None:
        quoted = _SENSOR_JSON.setdefault(sensor, json.dumps(sensor))
    if type(t_s) is float and math.isfinite(t_s + sum(ys) + sum(ss) + nis + gate):
        return (_INNOV_FMT % (t_s, quoted, ",".join(map(repr, ys)), ",".join(map(repr, ss)), nis, gate,
                              "true" if inn.accepted else "false")).encode()
    return json.dumps({"t_s": t_s, "sensor": sensor, "y": ys, "S_diag": ss, "nis": nis, "gate": gate,
                       "accepted": bool(inn.accepted)}, separators=(",", ":")).encode()


class FlightLog:
    def __init__(self, path: str, meta: dict, store, ekf, rate_hz: float = 50.0, link_stats=None, keep: bool = False):
        """``keep``: also keep everything written in memory (``kept``: ``tandem_common.mcap_log.Kept``)."""
        self._fh, self._w, self._ch = open_json_log(path, "tandem-autopilot", SCHEMAS, keep)
        self.kept = self._w.kept
        self._w.add_metadata("run", {"wall_clock_start": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
                                     "program": "tandem-autopilot", **{k: str(v) for k, v in meta.items()}})
        self._w.add_metadata("params", {k: repr(v) for k, v in store.as_dict().items()})
        self._w.flush()   # the file says what it is from the start, even if the process dies
        self._store, self._ekf = store, ekf
        self._link = link_stats
        self._period_us = int(round(1e6 / rate_hz)) if rate_hz > 0 else 0
        self._next_us = 0
        self._next_status_us = 0
        self._innov_seen = {}
        self._innov_n = 0        # the estimator's innovation count when last looked at
        self._params_version = None

    def _put(self, topic: str, t_ns: int, rec: dict) -> None:
        self._w.add_message(self._ch[topic], t_ns, json.dumps(rec, separators=(",", ":")).encode(), t_ns)

    def event(self, ev) -> None:
        """One event, on ``/autopilot/log`` and ``/autopilot/events`` (a tick's, or the composition
        root's own: the simulator's frames stopping or jumping)."""
        ens = int(round(ev.t_s * 1e9))
        self._put("/autopilot/log", ens, {"timestamp": {"sec": ens // 10**9, "nsec": ens % 10**9},
                                          "level": 2, "message": ev.text, "name": "autopilot", "file": "", "line": 0})
        self._put("/autopilot/events", ens, ev.as_dict())
        if ev.kind == "plan" and ev.fields.get("path_xz"):
            zero = {"sec": 0, "nsec": 0}
            self._put("/autopilot/plan", ens, {"deletions": [], "entities": [{
                "timestamp": {"sec": ens // 10**9, "nsec": ens % 10**9}, "frame_id": "world",
                "id": f"plan-leg-{ev.fields.get('leg')}", "lifetime": zero, "frame_locked": True,
                "cylinders": [], "lines": [line_strip(ev.fields["path_xz"], _PLAN_COLOR)]}]})

    def samples_at(self, t_us: int) -> bool:
        """Whether ``tick`` at a frame of time ``t_us`` writes the rate-limited records (the first
        frame at or after the next sample time; the next is then that frame's time plus the
        period). The in-process lockstep asks it to hand the truth message across only then."""
        return bool(self._period_us) and t_us >= self._next_us

    def tick(self, frame, result) -> None:
        out, store, ekf = result.output, self._store, self._ekf
        t_us = frame.t_us
        if (t_us < self._next_us and t_us < self._next_status_us and store.version == self._params_version
                and not result.events and ekf.innovations == self._innov_n):
            return        # (four frames in five: nothing to write)
        t_ns = t_us * 1000
        t_s = t_us / 1e6
        if store.version != self._params_version:   # the first tick, and after every accepted set
            self._params_version = store.version
            self._put("/autopilot/params", t_ns, {"t_s": t_s, "params": store.as_dict()})
        for ev in result.events:     # this tick's events (rare)
            self.event(ev)
        self._innov_n = ekf.innovations
        for sensor, inn in ekf.last_innovation.items():
            if self._innov_seen.get(sensor) is not inn:
                self._innov_seen[sensor] = inn
                self._w.add_message(self._ch["/autopilot/innovation"], t_ns, innovation_json(t_s, sensor, inn), t_ns)
        if t_us >= self._next_status_us:
            self._next_status_us = t_us + 1_000_000
            status = result.status
            self._put("/autopilot/status", t_ns, {"t_s": t_s, "mode": status.mode, "armed": out.armed,
                                                  "faults": status.faults, "ekf": asdict(ekf.counters),
                                                  "link": self._link.as_dict() if self._link else {}})
            self._w.flush()   # a chunk a simulated second: what a SIGKILL can cost
        if not self.samples_at(t_us):
            return
        self._next_us = t_us + self._period_us
        w, ch = self._w, self._ch
        xs, ps = ekf.x_list(), ekf.P_diag_list()
        if math.isfinite(sum(xs) + sum(ps) + ekf.pitch_rate_radps):
            w.add_message(ch["/autopilot/estimate"], t_ns, (_EST_FMT % (
                t_s, *xs, *ps, ekf.pitch_rate_radps, "true" if ekf.initialised else "false")).encode(), t_ns)
        else:
            self._put("/autopilot/estimate", t_ns, {"t_s": t_s, "x": [_f(v) for v in xs], "P_diag": [_f(v) for v in ps],
                                                    "thd_radps": _f(ekf.pitch_rate_radps), "initialised": ekf.initialised})
        r = out.reference
        armed = "true" if out.armed else "false"
        vals = None if r is None else (r.x_d_m, r.z_d_m, r.xd_d_mps, r.zd_d_mps, r.xdd_d_mps2, r.zdd_d_mps2)
        if vals is not None and math.isfinite(sum(vals)):
            w.add_message(ch["/autopilot/reference"], t_ns, (_REF_FMT % (t_s, out.mode, armed, *vals)).encode(),
                          t_ns)
        else:
            self._put("/autopilot/reference", t_ns, {"t_s": t_s, "mode": out.mode, "armed": out.armed})
        tr = frame.truth
        if tr is not None:
            tv = (tr.x_m, tr.z_m, tr.th_rad, tr.xd_mps, tr.zd_mps, tr.thd_radps)
            if math.isfinite(sum(tv)):
                w.add_message(ch["/autopilot/truth"], t_ns, (_TRUTH_FMT % (t_s, *tv)).encode(), t_ns)
        c = out.control
        if c is not None and c.a_hat_out and c.a_hat_in:       # the sliding laws: every field a number
            cv = (t_s, out.left, out.right, *c.s, *c.s_delta, *c.a_hat_out, *c.a_hat_in, c.u1, c.u2, c.th_d_rad,
                  c.thd_d_radps, c.F_T_d_N, c.M_T_d_Nm, c.T_L_d_N, c.T_R_d_N)
            wh = c.w_hat
            if len(cv) == 21 and math.isfinite(sum(cv)) and (wh is None or (len(wh) == 3 and math.isfinite(sum(wh)))):
                satd = "true" if c.saturated else "false"
                w.add_message(ch["/autopilot/control"], t_ns,
                              (_CTL_FMT % (*cv, satd) if wh is None else _CTL_W_FMT % (*cv, satd, *wh)).encode(), t_ns)
                return
        rec = {"t_s": t_s, "u_L": out.left, "u_R": out.right}
        if c is not None:
            rec.update(s=[_f(v) for v in c.s], s_delta=[_f(v) for v in c.s_delta],
                       a_hat_out=[_f(v) for v in c.a_hat_out] if c.a_hat_out else None,
                       a_hat_in=[_f(v) for v in c.a_hat_in] if c.a_hat_in else None,
                       u1=_f(c.u1), u2=_f(c.u2), th_d_rad=_f(c.th_d_rad), thd_d_radps=_f(c.thd_d_radps),
                       F_T_d_N=_f(c.F_T_d_N), M_T_d_Nm=_f(c.M_T_d_Nm), T_L_d_N=_f(c.T_L_d_N), T_R_d_N=_f(c.T_R_d_N),
                       saturated=c.saturated)
            if c.w_hat:
                rec["w_hat"] = [_f(v) for v in c.w_hat]
        self._put("/autopilot/control", t_ns, rec)

    def close(self, summary: dict | None = None) -> None:
        if summary:
            self._w.add_metadata("summary", {k: json.dumps(v, default=str) for k, v in summary.items()})
        self._w.finish()
        self._fh.close()
