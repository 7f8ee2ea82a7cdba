"""Flight metrics from a run's two logs (autopilot and simulator MCAP files).

Position error is ground truth against the reference the autopilot flew, both as the autopilot
logged them at the same tick. Phases split the flight at each plant change the simulator
logged; ``skip_s`` leaves out the first seconds of each phase (the adaptation transient).

The tracking metric covers the flight only, as PX4's flight review computes tracking only while
the land detector says "in air" (``in_flight``): a sample counts when the vehicle is armed and in
a flying mode (not ``STANDBY`` or ``LANDED``), unless both the reference and the vehicle (truth)
are on the ground (within ``ON_GROUND_Z_M`` of z = 0, in a scenario with a ground): a mission that
waits on the skids for its first leg, or a landing between touch-down and detection, is no
tracking. A vehicle on the ground while its reference is in the air (a slow lift-off, a fall) and
a vehicle in the air while its reference is on the ground (a late landing) both count, in full.
"""
from __future__ import annotations

import json
import math
from bisect import bisect_left
from dataclasses import dataclass
from pathlib import Path

from tandem_common.events import EventKind
from tandem_common.modes import Mode
from tandem_common.obstacles import read_fence
from tandem_common.scenario import ScenarioError

from .logs import Log

# chi-square 2.5 % and 97.5 % quantiles for 1 and 4 degrees of freedom (GPS: x, z, xd, zd)
CHI2_95 = {1: (0.000982, 5.0239), 4: (0.4844, 11.1433)}
RECONVERGED_M = 0.25     # error below this ...
RECONVERGED_HOLD_S = 5.0  # ... for this long counts as re-converged after a plant change


class RunError(ValueError):
    pass


@dataclass(frozen=True)
class Run:
    ap: Log
    sim: Log
    path: str

    @property
    def name(self) -> str:
        return Path(self.path).name


FAILED_FILE = "FAILED"      # tandem fly / tandem sitl leave the reason a run failed in this file
GROUND_MODES = ("STANDBY", "LANDED")     # legs on the ground: no flight to measure
ON_GROUND_Z_M = 0.3      # below this height (the vehicle's "airborne" threshold) a sample is on the ground


def failure(path: str) -> str | None:
    """Why the run in this folder failed (its ``FAILED`` file), or None."""
    f = Path(path) / FAILED_FILE
    try:
        return f.read_text().strip() or "(no reason given)"
    except OSError:
        return None


def open_run(paths: list[str]) -> Run:
    """A run folder (``autopilot.mcap`` and ``sim.mcap``), or the two log files in any order."""
    files = []
    for p in paths:
        q = Path(p)
        if q.is_dir():
            files += [q / "autopilot.mcap", q / "sim.mcap"]
        else:
            files.append(q)
    for f in files:
        if not f.is_file():
            why = failure(str(f.parent))
            if why is not None:
                raise RunError(f"{f.parent}: this run failed, it has no flight to analyze: {why}")
            raise RunError(f"{f}: no such log file")
    logs = [Log(str(f)) for f in files]
    ap = [l for l in logs if l.metadata.get("run", {}).get("program") == "tandem-autopilot"]
    sim = [l for l in logs if l.metadata.get("run", {}).get("program") == "tandem-sim"]
    if len(ap) != 1 or len(sim) != 1:
        raise RunError(f"{', '.join(paths)}: need one autopilot log and one simulator log "
                       f"(found {len(ap)} and {len(sim)})")
    return Run(ap[0], sim[0], paths[0] if len(paths) == 1 else str(files[0].parent))


@dataclass(frozen=True)
class Series:
    t_s: list
    err_m: list


def has_ground(sim: Log | None) -> bool:
    """Whether the simulator's scenario has a ground at z = 0 (``simulation.ground``; default yes)."""
    raw = (sim.metadata.get("scenario", {}) if sim is not None else {}).get("simulation.ground")
    try:
        return bool(json.loads(raw)) if raw is not None else True
    except (TypeError, json.JSONDecodeError):
        return True


def in_flight(mode: str, armed: bool, z_m: float, z_d_m: float, ground: bool = True) -> bool:
    """Whether a sample counts in the tracking metric (module docstring): armed, a flying mode, and
    not both the vehicle and its reference on the ground."""
    if not armed or mode in GROUND_MODES:
        return False
    return not (ground and z_m < ON_GROUND_Z_M and z_d_m < ON_GROUND_Z_M)


def position_errors(ap: Log, ground: bool = True) -> Series:
    """Position error (truth against the reference) of each sample in flight (``in_flight``)."""
    truth = {r["t_s"]: r for r in ap.get("/autopilot/truth")}
    t, e = [], []
    for r in ap.get("/autopilot/reference"):
        if "x_d_m" not in r:
            continue
        tr = truth.get(r["t_s"])
        if tr is None:
            continue
        if not in_flight(r["mode"], r["armed"], tr["z_m"], r["z_d_m"], ground):
            continue
        t.append(r["t_s"])
        e.append(math.hypot(tr["x_m"] - r["x_d_m"], tr["z_m"] - r["z_d_m"]))
    return Series(t, e)


def _stats(errs: list) -> tuple[float | None, float | None]:
    if not errs:
        return None, None
    return math.sqrt(sum(v * v for v in errs) / len(errs)), max(errs)


def _rms(vals: list) -> float | None:
    return math.sqrt(sum(v * v for v in vals) / len(vals)) if vals else None


def true_parameters(plant: dict) -> dict:
    """a_out = [(m+m_p)/c_t, c_d/c_t], a_in = [I_yy/c_t, -m_p l_p g/c_t] of a /sim/plant record."""
    ct = plant["c_t"]
    return {"a_out": [(plant["m_kg"] + plant["m_p_kg"]) / ct, plant["c_d_kg_per_m"] / ct],
            "a_in": [plant["I_yy_kgm2"] / ct, -plant["m_p_kg"] * plant["l_p_m"] * plant["g_mps2"] / ct]}


def change_times(sim: Log) -> list[float]:
    return [e["t_s"] for e in sim.get("/sim/events") if e["event"] == "plant_change"]


def _bounds(changes: list[float], end_s: float) -> list[float]:
    return [0.0] + [c for c in changes if 0.0 < c < end_s] + [end_s]


def phases(series: Series, changes: list[float], end_s: float, skip_s: float = 0.0) -> list[dict]:
    bounds = _bounds(changes, end_s)
    out = []
    for i in range(len(bounds) - 1):
        a, b = bounds[i], bounds[i + 1]
        name = "before change" if i == 0 and len(bounds) > 2 else ("whole flight" if len(bounds) == 2 else f"after change {i}")
        lo = a + skip_s
        errs = [e for t, e in zip(series.t_s, series.err_m) if lo <= t < b or (b == end_s and t == b)]
        rms, peak = _stats(errs)
        out.append({"name": name, "t_start_s": lo, "t_end_s": b, "rms_position_error_m": rms, "max_position_error_m": peak})
    return out


def _last_before(records: list[dict], t_s: float) -> dict | None:
    ts = [r["t_s"] for r in records]
    i = bisect_left(ts, t_s)
    return records[i - 1] if i > 0 else None


def parameter_estimates(ap: Log, sim: Log) -> dict:
    ctl = [r for r in ap.get("/autopilot/control") if r.get("a_hat_out")]
    plants = sim.get("/sim/plant")
    out = {"a_out_hat": ctl[-1]["a_hat_out"] if ctl else None, "a_in_hat": ctl[-1]["a_hat_in"] if ctl else None}
    if ctl and ctl[-1].get("w_hat"):   # the wind estimate [x force, z force, moment], before c_t
        out["w_hat"] = ctl[-1]["w_hat"]
    if plants:
        tp = true_parameters(plants[-1])
        out.update(a_out_true=tp["a_out"], a_in_true=tp["a_in"])
    return out


def estimates_per_phase(ap: Log, sim: Log, bounds: list[float]) -> list[dict]:
    """Estimates at the end of each phase against the truth of that phase."""
    ctl = [r for r in ap.get("/autopilot/control") if r.get("a_hat_out")]
    plants = sim.get("/sim/plant")
    out = []
    for a, b in zip(bounds, bounds[1:]):
        c = _last_before(ctl, b + 1e-9)
        p = _last_before(plants, a + 1e-9) or (plants[0] if plants else None)
        if c is None or p is None:
            continue
        tp = true_parameters(p)
        out.append({"t_s": c["t_s"], "a_out_hat": c["a_hat_out"], "a_in_hat": c["a_hat_in"],
                    "a_out_true": tp["a_out"], "a_in_true": tp["a_in"],
                    "a_out_rel_error": [(h - t) / t for h, t in zip(c["a_hat_out"], tp["a_out"])],
                    "a_in_rel_error": [(h - t) / t for h, t in zip(c["a_hat_in"], tp["a_in"])],
                    **({"w_hat": c["w_hat"]} if c.get("w_hat") else {})})
    return out


def reconvergence(series: Series, changes: list[float]) -> list[dict]:
    """Time after each change until the error stays below RECONVERGED_M for RECONVERGED_HOLD_S."""
    out = []
    for c in changes:
        t_ok = None
        start = None
        for t, e in zip(series.t_s, series.err_m):
            if t < c:
                continue
            if e < RECONVERGED_M:
                start = t if start is None else start
                if t - start >= RECONVERGED_HOLD_S:
                    t_ok = start
                    break
            else:
                start = None
        out.append({"t_change_s": c, "reconverged_after_s": None if t_ok is None else t_ok - c})
    return out


def pitch_tracking(ap: Log) -> dict:
    truth = {r["t_s"]: r for r in ap.get("/autopilot/truth")}
    errs = [truth[r["t_s"]]["th_rad"] - r["th_d_rad"] for r in ap.get("/autopilot/control")
            if r.get("th_d_rad") is not None and r["t_s"] in truth]
    return {"rms_pitch_error_rad": _rms(errs), "max_pitch_error_rad": max(map(abs, errs)) if errs else None}


def saturation(ap: Log, sim: Log) -> dict:
    ctl = [r for r in ap.get("/autopilot/control") if "saturated" in r]
    tr = sim.get("/sim/truth")
    tmax = (sim.get("/sim/plant") or [{"T_max_N": 80.0}])[0]["T_max_N"]
    at_limit = [r for r in tr if r["armed"] and (min(r["u_L"], r["u_R"]) <= 0.0 or max(r["u_L"], r["u_R"]) >= 1.0)]
    return {"commanded_saturation_fraction": sum(r["saturated"] for r in ctl) / len(ctl) if ctl else None,
            "rotor_at_limit_fraction": len(at_limit) / len(tr) if tr else None, "T_max_N": tmax}


def ekf_quality(ap: Log) -> dict:
    truth = {r["t_s"]: r for r in ap.get("/autopilot/truth")}
    names = ("x_m", "z_m", "th_rad", "xd_mps", "zd_mps")
    errs = {n: [] for n in names}
    for r in ap.get("/autopilot/estimate"):
        t = truth.get(r["t_s"])
        if t is None or not r["initialised"]:
            continue
        for i, n in enumerate(names):
            errs[n].append(r["x"][i] - t[n])
    out = {"rms_error": {n: _rms(v) for n, v in errs.items()}}
    nis = {}
    for sensor in ("gps", "baro"):
        rows = [r for r in ap.get("/autopilot/innovation") if r["sensor"] == sensor]
        if not rows:
            continue
        dof = len(rows[0]["y"])
        lo, hi = CHI2_95.get(dof, (None, None))
        vals = [r["nis"] for r in rows]
        nis[sensor] = {"count": len(rows), "dof": dof, "mean_nis": sum(vals) / len(vals),
                       "rejected": sum(1 for r in rows if not r["accepted"]),
                       "fraction_inside_95": (sum(1 for v in vals if lo <= v <= hi) / len(vals)) if lo is not None else None}
    out["nis"] = nis
    return out


def mode_segments(ap: Log, series: Series) -> list[dict]:
    """Consecutive spans of one mode, with their position error (the legs of a flight)."""
    refs = ap.get("/autopilot/reference")
    segs = []
    for r in refs:
        if segs and segs[-1]["mode"] == r["mode"]:
            segs[-1]["t_end_s"] = r["t_s"]
        else:
            segs.append({"mode": r["mode"], "t_start_s": r["t_s"], "t_end_s": r["t_s"]})
    for s in segs:
        e = [v for t, v in zip(series.t_s, series.err_m) if s["t_start_s"] <= t <= s["t_end_s"]]
        s["rms_position_error_m"], s["max_position_error_m"] = _stats(e)
    return segs


def _events(ap: Log) -> list[dict]:
    """The autopilot's events, typed (``/autopilot/events``: t_s, kind, text, fields)."""
    return ap.get("/autopilot/events")


def mission_timings(ap: Log, series: Series) -> list[dict]:
    """Each mission item reached (from the autopilot's events), with the leg that led to it: its
    duration and position error since the previous item (or since the mission started)."""
    out = []
    start = None
    for e in _events(ap):
        t, kind, fields = e["t_s"], e["kind"], e.get("fields", {})
        if kind == EventKind.MODE_CHANGE and fields.get("to") == Mode.MISSION and start is None:
            start = t
        if kind == EventKind.ITEM_REACHED:
            seq = int(fields["seq"])
            t0 = start if start is not None else (out[-1]["t_s"] if out else 0.0)
            errs = [e for ts, e in zip(series.t_s, series.err_m) if t0 <= ts <= t]
            rms, peak = _stats(errs)
            out.append({"seq": seq, "t_s": t, "leg_s": t - t0, "rms_position_error_m": rms, "max_position_error_m": peak})
            start = t
    return out


def _summary_meta(log: Log) -> dict:
    raw = log.metadata.get("summary", {})
    out = {}
    for k, v in raw.items():
        try:
            out[k] = json.loads(v)
        except (TypeError, json.JSONDecodeError):
            out[k] = v
    return out


def flown_controller(ap: Log) -> str | None:
    """The controller in force when the vehicle first armed (a ground station may set CTL_TYPE after
    the log opened, never while armed): the last /autopilot/params record before that, else the
    start-up metadata."""
    from tandem_common.controllers import CONTROLLERS
    recs = ap.get("/autopilot/params")
    if recs:
        armed_t = next((r["t_s"] for r in ap.get("/autopilot/reference") if r.get("armed")), math.inf)
        rec = ([r for r in recs if r["t_s"] <= armed_t] or recs[:1])[-1]
        try:
            return CONTROLLERS[int(rec["params"]["CTL_TYPE"])]
        except (KeyError, ValueError, IndexError, TypeError):
            pass
    return ap.metadata.get("run", {}).get("controller")


def fence_obstacles(sim: Log):
    """The exclusion shapes of the scenario's fence as the simulator's log recorded the scenario
    (``tandem_common.obstacles.Obstacles``), or None without a fence or with one it cannot read."""
    raw = sim.metadata.get("scenario_foreign", {}).get("fence")
    if raw is None:
        return None
    try:
        obstacles, _ = read_fence(json.loads(raw), "the simulator's log")
    except (ScenarioError, TypeError, json.JSONDecodeError):
        return None
    return obstacles


def obstacle_clearance(sim: Log) -> float | None:
    """Closest approach of the true path's centre (``/sim/truth``, joined by straight lines) to any
    exclusion shape of the scenario's fence (as the simulator's log recorded the scenario), in
    metres, negative inside one; None when the scenario has no exclusion shape."""
    obstacles = fence_obstacles(sim)
    if obstacles is None:
        return None
    return obstacles.clearance_m((r["x_m"], r["z_m"]) for r in sim.get("/sim/truth")
                                 if r.get("x_m") is not None and r.get("z_m") is not None)


def mission_completed(events: list[dict], n_items: int) -> bool:
    """Whether the mission's last item was reached and the vehicle then landed and disarmed, from
    the autopilot's events (``kind``, ``t_s``, ``fields``): False without a mission."""
    if n_items <= 0:
        return False
    last = [e["t_s"] for e in events if e.get("kind") == EventKind.ITEM_REACHED
            and str((e.get("fields") or {}).get("seq")) == str(n_items - 1)]
    if not last:
        return False
    t = min(last)
    after = {e.get("kind") for e in events if e.get("t_s", -math.inf) >= t}
    return EventKind.LANDED in after and EventKind.DISARMED in after


def summarize(ap: Log, sim: Log, skip_s: float = 0.0) -> dict:
    """What ``tandem fly --json`` reports from the logs (position error in flight: ``in_flight``)."""
    s = position_errors(ap, has_ground(sim))
    end = s.t_s[-1] if s.t_s else 0.0
    rms, peak = _stats([e for t, e in zip(s.t_s, s.err_m) if t >= skip_s])
    return {"rms_position_error_m": rms, "max_position_error_m": peak,
            "phases": phases(s, change_times(sim), end, skip_s),
            "parameter_estimates": parameter_estimates(ap, sim),
            "crashed": any(e["event"] == "crash" for e in sim.get("/sim/events")),
            "min_obstacle_clearance_m": obstacle_clearance(sim)}


def analyze(run: Run, skip_s: float = 0.0) -> dict:
    """The fly summary and more: per-mode legs, mission item timings, re-convergence, pitch,
    saturation, EKF, NIS."""
    ap, sim = run.ap, run.sim
    out = summarize(ap, sim, skip_s)
    s = position_errors(ap, has_ground(sim))
    changes = change_times(sim)
    end = s.t_s[-1] if s.t_s else 0.0
    sim_sum, ap_meta = _summary_meta(sim), ap.metadata.get("run", {})
    out.update({
        "scenario": sim.metadata.get("run", {}).get("scenario"), "controller": flown_controller(ap),
        "seed": _int(sim.metadata.get("run", {}).get("seed")), "feedback": ap_meta.get("feedback"),
        # a killed simulator wrote no summary: the span its records cover
        "sim_time_s": sim_sum.get("sim_time_s", sim.last_time_s), "wall_time_s": sim_sum.get("wall_time_s"),
        "real_time_factor": sim_sum.get("real_time_factor"),
        "legs": [_ground_leg(leg) for leg in mode_segments(ap, s)], "mission_items": mission_timings(ap, s),
        "reconvergence": reconvergence(s, changes),
        "estimates_per_phase": estimates_per_phase(ap, sim, _bounds(changes, end)),
        "pitch": pitch_tracking(ap), "saturation": saturation(ap, sim), "ekf": ekf_quality(ap),
        "logs_complete": {"autopilot": ap.complete, "simulator": sim.complete},
        "failed": failure(run.path) if Path(run.path).is_dir() else None,
        "events": [e for e in sim.get("/sim/events")] + [{"t_s": e["t_s"], "event": e["text"], "kind": e["kind"],
                                                          "fields": e.get("fields", {})} for e in _events(ap)],
    })
    return out


def _ground_leg(leg: dict) -> dict:
    """A leg in STANDBY or LANDED is on the ground: marked, and no position error reported for it
    (the reference is where the vehicle sits, not a flight)."""
    on_ground = leg["mode"] in GROUND_MODES
    out = dict(leg, on_ground=on_ground)
    if on_ground:
        out["rms_position_error_m"] = out["max_position_error_m"] = None
    return out


def _int(v):
    try:
        return int(v)
    except (TypeError, ValueError):
        return v
