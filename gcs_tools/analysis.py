"""Flight metrics from a run's two logs (autopilot and simulator MCAP files).

Position error is ground truth against the reference the autopilot flew, both as the autopilot
logged them at the same tick. Phases split the flight at each plant change the simulator
logged; ``skip_s`` leaves out the first seconds (the paper's initial adaptation transient).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from .logs import Log


@dataclass(frozen=True)
class Series:
    t_s: list
    err_m: list


def position_errors(ap: Log) -> Series:
    truth = {r["t_s"]: r for r in ap.get("/autopilot/truth")}
    t, e = [], []
    for r in ap.get("/autopilot/reference"):
        if "x_d_m" not in r:
            continue
        tr = truth.get(r["t_s"])
        if tr is None:
            continue
        t.append(r["t_s"])
        e.append(math.hypot(tr["x_m"] - r["x_d_m"], tr["z_m"] - r["z_d_m"]))
    return Series(t, e)


def _stats(errs: list) -> tuple[float | None, float | None]:
    if not errs:
        return None, None
    return math.sqrt(sum(v * v for v in errs) / len(errs)), max(errs)


def true_parameters(plant: dict) -> dict:
    """a_out = [(m+m_p)/c_t, c_d/c_t], a_in = [I_yy/c_t, -m_p l_p g/c_t] of a /sim/plant record."""
    ct = plant["c_t"]
    return {"a_out": [(plant["m_kg"] + plant["m_p_kg"]) / ct, plant["c_d_kg_per_m"] / ct],
            "a_in": [plant["I_yy_kgm2"] / ct, -plant["m_p_kg"] * plant["l_p_m"] * plant["g_mps2"] / ct]}


def change_times(sim: Log) -> list[float]:
    return [e["t_s"] for e in sim.get("/sim/events") if e["event"] == "plant_change"]


def phases(series: Series, changes: list[float], end_s: float, skip_s: float = 0.0) -> list[dict]:
    bounds = [0.0] + [c for c in changes if 0.0 < c < end_s] + [end_s]
    out = []
    for i in range(len(bounds) - 1):
        a, b = bounds[i], bounds[i + 1]
        name = "before change" if i == 0 and len(bounds) > 2 else ("whole flight" if len(bounds) == 2 else f"after change {i}")
        lo = a + skip_s
        errs = [e for t, e in zip(series.t_s, series.err_m) if lo <= t < b or (b == end_s and t == b)]
        rms, peak = _stats(errs)
        out.append({"name": name, "t_start_s": lo, "t_end_s": b, "rms_position_error_m": rms, "max_position_error_m": peak})
    return out


def parameter_estimates(ap: Log, sim: Log) -> dict:
    ctl = [r for r in ap.get("/autopilot/control") if r.get("a_hat_out")]
    plants = sim.get("/sim/plant")
    out = {"a_out_hat": ctl[-1]["a_hat_out"] if ctl else None, "a_in_hat": ctl[-1]["a_hat_in"] if ctl else None}
    if plants:
        tp = true_parameters(plants[-1])
        out.update(a_out_true=tp["a_out"], a_in_true=tp["a_in"])
    return out


def summarize(ap: Log, sim: Log, skip_s: float = 0.0) -> dict:
    s = position_errors(ap)
    end = s.t_s[-1] if s.t_s else 0.0
    rms, peak = _stats([e for t, e in zip(s.t_s, s.err_m) if t >= skip_s])
    return {"rms_position_error_m": rms, "max_position_error_m": peak,
            "phases": phases(s, change_times(sim), end, skip_s),
            "parameter_estimates": parameter_estimates(ap, sim),
            "crashed": any(e["event"] == "crash" for e in sim.get("/sim/events"))}
