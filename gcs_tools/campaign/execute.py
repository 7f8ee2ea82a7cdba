"""One run of a campaign: one flight, through the two-process SITL (``gcs_tools.fly``: its own
processes and free ports) or in this process (``gcs_tools.lockstep.fly_summary``), summarised as
one flat row. Whatever happens (a crash, a timeout, a process that failed, an exception) the run
gives a row with its status and reason; nothing is dropped."""
from __future__ import annotations

import os
import resource
import shutil
import socket
import time
from pathlib import Path

from .runs import Run

STATUSES = ("ok", "crashed", "failed", "timeout")
ROW_FIELDS = ("run_id", "index", "scenario", "controller", "feedback", "seed", "draw", "condition", "status", "reason",
              "crashed", "rms_m", "peak_m", "rms_flight_m", "peak_flight_m", "items_reached", "mission_items",
              "mission_completed", "sim_time_s", "wall_time_s", "cpu_time_s", "real_time_factor", "phases",
              "phases_skip", "estimates", "executor", "worker", "log_dir", "sets", "params")


class RunTimeout(Exception):
    """An in-process flight that took longer than its run's ``timeout_s`` of wall time."""


def _watchdog(timeout_s: float):
    end = time.monotonic() + timeout_s

    def script(t_s, vehicle):
        if time.monotonic() > end:
            raise RunTimeout(f"the flight did not end within {timeout_s:g} s (at {t_s:.1f} s simulated)")
    return script


def base_row(run: Run, index: int) -> dict:
    row = {k: None for k in ROW_FIELDS}
    row.update(run_id=run.run_id, index=index, scenario=run.label, controller=run.controller, feedback=run.feedback,
               seed=run.seed,
               draw=run.draw, condition=run.condition_text, sets=" ".join(run.sets), params=" ".join(run.params))
    for k, v in run.values:
        row[k] = v
    return row


def _phases(phases) -> list[dict] | None:
    """A summary's phases as the row keeps them: name, start and end (s), RMS and peak error (m)."""
    if phases is None:
        return None
    return [{"name": p["name"], "t_start_s": p["t_start_s"], "t_end_s": p["t_end_s"],
             "rms_m": p["rms_position_error_m"], "peak_m": p["max_position_error_m"]} for p in phases]


def _figures(row: dict, s: dict, skip: dict | None) -> None:
    """The row's figures from a ``tandem fly --json`` summary (``skip``: the figures after skip_s)."""
    g = s.get("ground_station") or {}
    row.update(rms_flight_m=s.get("rms_position_error_m"), peak_flight_m=s.get("max_position_error_m"),
               crashed=bool(s.get("crashed")), items_reached=len(g.get("reached") or ()),
               mission_items=g.get("mission_items"), mission_completed=bool(s.get("mission_completed")),
               sim_time_s=s.get("sim_time_s"), real_time_factor=s.get("real_time_factor"),
               phases=_phases(s.get("phases")), estimates=s.get("parameter_estimates"))
    src = skip if skip is not None else s
    row.update(rms_m=src.get("rms_position_error_m"), peak_m=src.get("max_position_error_m"))
    if skip is not None:
        row["phases_skip"] = _phases(skip.get("phases"))


def _in_process(run: Run, d: Path, row: dict) -> None:
    from ..lockstep import fly_summary
    s = fly_summary(run.scenario, run.seed, run.controller, run.feedback, sets=run.sets, params=run.params,
                    skip_s=run.skip_s, keep_logs=str(d), script=_watchdog(run.timeout_s))
    _figures(row, s, s.get("skip"))


def _two_process(run: Run, d: Path, row: dict) -> None:
    from .. import analysis
    from ..fly import FlyError, fly
    from ..logs import Log
    try:
        s = fly(run.scenario, run.controller, run.seed, run.feedback, out=str(d), sets=list(run.sets),
                params=list(run.params), timeout_s=run.timeout_s, plots=False)
    except FlyError as e:
        row.update(status="failed", reason=str(e))
        return
    skip = None
    if run.skip_s > 0.0 and (d / "autopilot.mcap").exists():
        skip = analysis.summarize(Log(str(d / "autopilot.mcap")), Log(str(d / "sim.mcap")), run.skip_s)
    _figures(row, s, skip)
    if s.get("problems"):
        why = "; ".join(s["problems"])
        row.update(status="timeout" if "did not end within" in why else "failed", reason=why)


def execute(run: Run, index: int, out_dir: str, in_process: bool = False, keep_logs: str = "failed") -> dict:
    """Fly ``run`` with its logs in ``out_dir/runs/<run_id>``; the row (``keep_logs`` "failed": the
    logs of runs that flew without a crash or failure are removed, "all": every run's are kept)."""
    row = base_row(run, index)
    d = Path(out_dir) / "runs" / run.run_id
    if d.exists():
        shutil.rmtree(d)             # an earlier attempt (a resumed campaign): start clean
    d.mkdir(parents=True)
    row.update(executor="in-process" if in_process else "sitl", worker=f"{socket.gethostname()}:{os.getpid()}")
    wall0, cpu0 = time.perf_counter(), time.thread_time()
    kids0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    try:
        (_in_process if in_process else _two_process)(run, d, row)
    except RunTimeout as e:
        row.update(status="timeout", reason=str(e))
    except ValueError as e:             # a bad scenario, override or parameter (LockstepError)
        row.update(status="failed", reason=str(e))
    except Exception as e:              # noqa: BLE001 - the row says what it was, the campaign goes on
        row.update(status="failed", reason=f"{type(e).__name__}: {e}")
    row["wall_time_s"] = time.perf_counter() - wall0
    kids = resource.getrusage(resource.RUSAGE_CHILDREN)
    row["cpu_time_s"] = (time.thread_time() - cpu0 + (kids.ru_utime - kids0.ru_utime)
                         + (kids.ru_stime - kids0.ru_stime))
    if row["status"] is None:
        row["status"] = "crashed" if row["crashed"] else "ok"
    if row["status"] == "crashed" and not row["reason"]:
        row["reason"] = "the vehicle crashed"
    if row["status"] == "ok" and keep_logs != "all":
        shutil.rmtree(d, ignore_errors=True)
    else:
        row["log_dir"] = str(d)
        if row["status"] in ("failed", "timeout"):
            (d / "FAILED").write_text(f"{row['reason']}\n")
    return row
