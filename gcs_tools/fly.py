"""``tandem fly``: start the simulator and the autopilot over UDP, fly a scenario, summarise.

Both programs run as processes of their own (``python -m simulator.app``, ``python -m
autopilot.app``, the same as ``tandem-sim`` and ``tandem-autopilot``), the simulator on a free
port. Each writes its MCAP log into the run's folder (``./runs/<time>-<scenario>-<controller>-s<seed>``
unless ``--out`` says otherwise); the summary is computed from those logs.
"""
from __future__ import annotations

import json
import os
import subprocess
import sys
import threading
import time
from pathlib import Path

from . import analysis
from .logs import Log
from .progress import Progress


class FlyError(RuntimeError):
    pass


def run_dir(base: str | None, scenario: str, controller: str | None, seed: int) -> Path:
    if base:
        d = Path(base)
    else:
        name = "-".join([time.strftime("%Y%m%d-%H%M%S"), Path(scenario).stem] + ([controller] if controller else [])
                        + [f"s{seed}"])
        d = Path("runs") / name
        n = 1
        while d.exists():
            n += 1
            d = Path("runs") / f"{name}-{n}"
    d.mkdir(parents=True, exist_ok=True)
    return d


def _follow(stream, lines: list, bar: Progress) -> None:
    """Read the simulator's stderr: progress lines move the bar, the rest is kept."""
    for line in stream:
        if line.startswith("progress "):
            try:
                t, total = map(float, line.split()[1:3])
            except ValueError:
                continue
            bar.total = total or bar.total
            bar.update(t)
        else:
            lines.append(line)


def fly(scenario: str, controller: str | None = None, seed: int = 0, feedback: str = "estimate",
        out: str | None = None, sets: list[str] = (), params: list[str] = (), log_rate_hz: float = 50.0,
        timeout_s: float = 3600.0, plots: bool = True) -> dict:
    """Fly once; returns the summary (raises FlyError when a process could not start)."""
    d = run_dir(out, scenario, controller, seed)
    sim_log, ap_log = d / "sim.mcap", d / "autopilot.mcap"
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    set_args = [a for s in sets for a in ("--set", s)]
    sim = subprocess.Popen([sys.executable, "-m", "simulator.app", "--scenario", scenario, "--seed", str(seed),
                            "--port", "0", "--json", "--progress", "--log", str(sim_log),
                            "--log-rate-hz", str(log_rate_hz), *set_args],
                           stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
    line = sim.stdout.readline()
    if "listening on udp" not in line:
        sim.wait(10)
        raise FlyError(f"the simulator did not start: {(line + sim.stderr.read()).strip()}")
    port = int(line.split()[4].rsplit(":", 1)[1])
    cmd = [sys.executable, "-m", "autopilot.app", "--sim", f"127.0.0.1:{port}", "--scenario", scenario, "--seed", str(seed),
           "--gcs", "none",
           "--feedback", feedback, "--json", "--log", str(ap_log), "--log-rate-hz", str(log_rate_hz), *set_args]
    if controller:
        cmd += ["--controller", controller]
    for p in params:
        cmd += ["--param", p]
    wall0 = time.perf_counter()
    ap = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
    bar = Progress(f"flying {Path(scenario).stem}", 1.0, " s")
    sim_err_lines: list[str] = []
    reader = threading.Thread(target=_follow, args=(sim.stderr, sim_err_lines, bar), daemon=True)
    reader.start()
    try:
        sim_out = sim.stdout.read()
        sim.wait(timeout=timeout_s)
        ap_out, ap_err = ap.communicate(timeout=30)
    except subprocess.TimeoutExpired:
        sim.kill()
        ap.kill()
        raise FlyError(f"the flight did not end within {timeout_s:g} s") from None
    finally:
        reader.join(timeout=5)
        bar.close()
    sim_err = "".join(sim_err_lines)
    wall = time.perf_counter() - wall0
    sim_sum = _last_json(sim_out)
    ap_sum = _last_json(ap_out)
    problems = []
    if sim.returncode != 0:
        problems.append(f"tandem-sim exited {sim.returncode}: {_last_line(sim_err)}")
    if ap.returncode != 0:
        problems.append(f"tandem-autopilot exited {ap.returncode}: {_last_line(ap_err)}")
    summary = {"scenario": (sim_sum or {}).get("scenario", Path(scenario).stem),
               "controller": (ap_sum or {}).get("controller", controller), "seed": seed, "feedback": feedback,
               "sim_time_s": (sim_sum or {}).get("sim_time_s"), "wall_time_s": wall,
               "real_time_factor": ((sim_sum or {}).get("sim_time_s") or 0.0) / wall if wall > 0 else None}
    summary["plots"] = []
    if sim_log.exists() and ap_log.exists():
        run = analysis.Run(Log(str(ap_log)), Log(str(sim_log)), str(d))
        summary.update(analysis.summarize(run.ap, run.sim))
        if plots and run.ap.get("/autopilot/truth"):
            from .plots import plot_run
            summary["plots"] = plot_run(run, str(d))
    summary["crashed"] = bool((sim_sum or {}).get("crashed", summary.get("crashed", False)))
    summary["logs"] = {"autopilot": str(ap_log), "simulator": str(sim_log)}
    summary["exit_codes"] = {"simulator": sim.returncode, "autopilot": ap.returncode}
    summary["problems"] = problems
    summary["link"] = {k: (sim_sum or {}).get(k) for k in ("resends", "late_replies", "duplicate_replies", "bad_packets")}
    summary["faults"] = (ap_sum or {}).get("faults")
    with open(d / "summary.json", "w") as fh:
        json.dump(summary, fh, indent=1)
    return summary


def _last_json(text: str) -> dict | None:
    for line in reversed(text.splitlines()):
        if line.startswith("{"):
            try:
                return json.loads(line)
            except json.JSONDecodeError:
                return None
    return None


def _last_line(text: str) -> str:
    lines = [l for l in text.splitlines() if l.strip()]
    return lines[-1] if lines else ""
