"""The paper's figures for one run (and overlays of several), as PNG files, headless.

- ``path.png``: the x-z path against the reference, with the scenario's obstacles (Fig. 3);
- ``errors.png``: position error in x, z and its norm over time;
- ``pitch.png``: ``th`` against ``th_d``;
- ``thrust.png``: the rotor thrusts (actual, from the simulator) and their commands;
- ``estimates.png``: the four parameter estimates against their true values (Fig. 4), and, when the
  law has one, the wind estimate ``w_hat`` against the simulator's wind force (along the thrust
  axis, in x and z) and moment over ``c_t`` (the z row also takes up any error of ``a_hat_out1 g``).
Time plots have their background shaded by flight mode and a line at each plant change.
"""
from __future__ import annotations

import math
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from tandem_common.obstacles import Circle  # noqa: E402

from . import analysis  # noqa: E402

_MODE_COLOURS = {"TAKEOFF": "#e3f2fd", "HOLD": "#f1f8e9", "REFERENCE": "#ffffff", "LAND": "#fff3e0",
                 "LANDED": "#eeeeee", "STANDBY": "#eeeeee"}


def _shade(ax, legs, changes):
    for leg in legs:
        ax.axvspan(leg["t_start_s"], leg["t_end_s"], color=_MODE_COLOURS.get(leg["mode"], "#fafafa"), zorder=0, lw=0)
    for c in changes:
        ax.axvline(c, color="k", ls="--", lw=0.8)


def planned_legs(ap) -> list[list]:
    """The mission planner's legs as ``[[x, z], ...]`` point lists (its ``plan`` events); a leg
    replanned with the estimates (``PLN_REPLAN_EST``, state ``replanned``) shows its new plan only."""
    legs: list[tuple] = []
    for e in ap.get("/autopilot/events"):
        f = e.get("fields", {})
        if e.get("kind") != "plan" or not f.get("path_xz"):
            continue
        old = [i for i, (n, _) in enumerate(legs) if n == f.get("leg")] if f.get("state") == "replanned" else []
        if old:
            legs[old[-1]] = (f.get("leg"), f["path_xz"])
        else:
            legs.append((f.get("leg"), f["path_xz"]))
    return [p for _, p in legs]


def _col(rows, key):
    return [r.get(key) for r in rows]


def plot_run(run: analysis.Run, out_dir: str) -> list[str]:
    ap, sim = run.ap, run.sim
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    refs = [r for r in ap.get("/autopilot/reference") if "x_d_m" in r]
    truth = ap.get("/autopilot/truth")
    ctl = ap.get("/autopilot/control")
    series = analysis.position_errors(ap)
    legs = analysis.mode_segments(ap, series)
    changes = analysis.change_times(sim)
    title = f"{sim.metadata.get('run', {}).get('scenario', '')} / {analysis.flown_controller(ap) or ''}"
    files = []

    fig, ax = plt.subplots(figsize=(7, 5))
    ax.plot(_col(truth, "x_m"), _col(truth, "z_m"), "C0", lw=1, label="vehicle")
    ax.plot(_col(refs, "x_d_m"), _col(refs, "z_d_m"), "k--", lw=1, label="reference", zorder=3)
    for i, leg in enumerate(planned_legs(ap)):
        ax.plot([p[0] for p in leg], [p[1] for p in leg], "C2", lw=2.5, alpha=0.5, zorder=2,
                label="planned" if i == 0 else None)
    obstacles = analysis.fence_obstacles(sim)
    for shape in obstacles.shapes if obstacles else ():
        if isinstance(shape, Circle):
            ax.add_patch(plt.Circle((shape.x_m, shape.z_m), shape.radius_m, color="C3", alpha=0.3))
        else:
            ax.add_patch(plt.Polygon(shape.vertices, closed=True, color="C3", alpha=0.3))
    ax.axhline(0.0, color="saddlebrown", lw=2)
    ax.set(xlabel="x (m)", ylabel="z (m)", title=f"path, {title}", aspect="equal")
    ax.legend(loc="best")
    files.append(_save(fig, out / "path.png"))

    tr = {r["t_s"]: r for r in truth}
    t = [r["t_s"] for r in refs if r["t_s"] in tr]
    ex = [tr[r["t_s"]]["x_m"] - r["x_d_m"] for r in refs if r["t_s"] in tr]
    ez = [tr[r["t_s"]]["z_m"] - r["z_d_m"] for r in refs if r["t_s"] in tr]
    fig, ax = plt.subplots(figsize=(9, 4))
    _shade(ax, legs, changes)
    ax.plot(t, ex, lw=0.8, label="x - x_d")
    ax.plot(t, ez, lw=0.8, label="z - z_d")
    ax.plot(series.t_s, series.err_m, "k", lw=0.8, label="|error|")
    ax.set(xlabel="t (s)", ylabel="m", title=f"position error, {title}")
    ax.legend(loc="upper right")
    files.append(_save(fig, out / "errors.png"))

    fig, ax = plt.subplots(figsize=(9, 4))
    _shade(ax, legs, changes)
    ax.plot(_col(truth, "t_s"), _col(truth, "th_rad"), lw=0.8, label="th")
    c2 = [r for r in ctl if r.get("th_d_rad") is not None]
    ax.plot(_col(c2, "t_s"), _col(c2, "th_d_rad"), "--", lw=0.8, label="th_d")
    ax.set(xlabel="t (s)", ylabel="rad", title=f"pitch, {title}")
    ax.legend(loc="upper right")
    files.append(_save(fig, out / "pitch.png"))

    st = sim.get("/sim/truth")
    tmax = (sim.get("/sim/plant") or [{"T_max_N": 80.0}])[0]["T_max_N"]
    fig, ax = plt.subplots(figsize=(9, 4))
    _shade(ax, legs, changes)
    ts = _col(st, "t_s")
    ax.plot(ts, _col(st, "T_L_N"), lw=0.8, label="T_L (actual)")
    ax.plot(ts, _col(st, "T_R_N"), lw=0.8, label="T_R (actual)")
    ax.plot(ts, [u * tmax for u in _col(st, "u_L")], lw=0.5, alpha=0.6, label="T_L,d")
    ax.plot(ts, [u * tmax for u in _col(st, "u_R")], lw=0.5, alpha=0.6, label="T_R,d")
    ax.set(xlabel="t (s)", ylabel="N", title=f"rotor thrusts, {title}")
    ax.legend(loc="upper right")
    files.append(_save(fig, out / "thrust.png"))

    c3 = [r for r in ctl if r.get("a_hat_out")]
    plants = sim.get("/sim/plant")
    cw = [r for r in c3 if r.get("w_hat")]
    fig, axes = plt.subplots(3 if cw else 2, 2, figsize=(10, 9 if cw else 6), sharex=True)
    labels = [("a_hat_out", 0, "(m+m_p)/c_t"), ("a_hat_out", 1, "c_d/c_t"), ("a_hat_in", 0, "I_yy/c_t"),
              ("a_hat_in", 1, "-m_p l_p g/c_t")]
    end = ts[-1] if ts else (c3[-1]["t_s"] if c3 else 1.0)
    for ax, (key, i, lab) in zip(axes.flat, labels):
        _shade(ax, legs, changes)
        ax.plot(_col(c3, "t_s"), [r[key][i] for r in c3], lw=0.9, label="estimate")
        tk = "a_out" if key == "a_hat_out" else "a_in"
        tt, tv = [], []
        for j, p in enumerate(plants):
            v = analysis.true_parameters(p)[tk][i]
            t1 = plants[j + 1]["t_s"] if j + 1 < len(plants) else end
            tt += [p["t_s"], t1]
            tv += [v, v]
        ax.plot(tt, tv, "k--", lw=1, label="true")
        ax.set(title=lab)
    if cw:
        ct = [(p["t_s"], p["c_t"]) for p in plants] or [(0.0, 1.0)]

        def c_t_at(t):
            return [c for t0, c in ct if t0 <= t][-1] if t >= ct[0][0] else ct[0][1]
        wt = [(r["t_s"], -r["F_W_N"] * math.sin(r["th_rad"]) / c_t_at(r["t_s"]),
               r["F_W_N"] * math.cos(r["th_rad"]) / c_t_at(r["t_s"]), r["M_W_Nm"] / c_t_at(r["t_s"]))
              for r in st if r.get("F_W_N") is not None]
        ax = axes[2, 0]
        _shade(ax, legs, changes)
        for i, lab in ((0, "x"), (1, "z")):
            ax.plot(_col(cw, "t_s"), [r["w_hat"][i] for r in cw], lw=0.9, label=f"w_hat_{lab}")
            ax.plot([w[0] for w in wt], [w[1 + i] for w in wt], "--", lw=0.6, label=f"wind {lab} / c_t")
        ax.set(title="wind force (N)")
        ax.legend(loc="best", fontsize="small")
        ax = axes[2, 1]
        _shade(ax, legs, changes)
        ax.plot(_col(cw, "t_s"), [r["w_hat"][2] for r in cw], lw=0.9, label="w_hat_th")
        ax.plot([w[0] for w in wt], [w[3] for w in wt], "k--", lw=0.6, label="M_W / c_t")
        ax.set(title="wind moment (N m)")
        ax.legend(loc="best", fontsize="small")
    axes[-1, 0].set_xlabel("t (s)")
    axes[-1, 1].set_xlabel("t (s)")
    axes[0, 0].legend(loc="best")
    fig.suptitle(f"parameter estimates, {title}")
    files.append(_save(fig, out / "estimates.png"))
    return files


def plot_compare(runs: list[analysis.Run], out_dir: str) -> list[str]:
    """Overlay of several runs (Fig. 9): paths and position errors."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(13, 5))
    for k, run in enumerate(runs):
        refs = [r for r in run.ap.get("/autopilot/reference") if "x_d_m" in r]
        truth = run.ap.get("/autopilot/truth")
        if k == 0:
            a1.plot(_col(refs, "x_d_m"), _col(refs, "z_d_m"), "k--", lw=1, label="reference")
        label = f"{run.name} ({analysis.flown_controller(run.ap) or ''})"   # the controller that flew
        a1.plot(_col(truth, "x_m"), _col(truth, "z_m"), lw=0.9, label=label)
        s = analysis.position_errors(run.ap)
        a2.plot(s.t_s, s.err_m, lw=0.8, label=label)
    for c in analysis.change_times(runs[0].sim):
        a2.axvline(c, color="k", ls="--", lw=0.8)
    a1.axhline(0.0, color="saddlebrown", lw=2)
    a1.set(xlabel="x (m)", ylabel="z (m)", title="paths", aspect="equal")
    a2.set(xlabel="t (s)", ylabel="m", title="position error")
    a1.legend(loc="best", fontsize=8)
    return [_save(fig, out / "compare.png")]


def _save(fig, path: Path) -> str:
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return str(path)
