"""What ``tandem campaign`` costs and how fast it flies.

    python bench/campaign.py [--only throughput,overhead,rtf,profile,split,big] [--flights 1000]
                             [--duration-s 60] [--throughput-flights 24] [--throughput-duration-s 60]
                             [--rtf-flights 3] [--sitl]

- ``throughput``: the same flights (``paper-appendix-robust``, Monte Carlo draws of wind intensity
  and payload) on a LocalCluster of 1 worker, then of 2 workers, in one run: flights per hour of
  each and their ratio (target on a 2-core machine: 2 workers >= 1.7x one). ``--sitl``: through
  the two-process SITL instead of in-process.
- ``overhead``: what the scheduler adds to a run: the campaign's wall time times its workers less
  the runs' own wall time, per run, against a 300 s flight's run time (target: under 5 %); and a
  Dask round trip of an empty task.
- ``rtf``: the in-process real-time factor of ``paper-appendix-robust`` (300 s) on one core
  (target 60x or better), wall and CPU: ``--rtf-flights`` (3) flights after the process's
  start-up (the compiled kernels' load, printed on its own), as a campaign's worker flies; the
  target is judged on their median per CPU second, logs and summary included.
- ``profile``: where the time of an in-process frame goes (cProfile of a 60 s flight on the
  process's CPU clock, its own time per function summed by part of the code, microseconds per
  250 Hz frame; a built-in's time goes to the part that called it; the profiler's own cost
  inflates every part, the small calls most).
- ``split``: the same without a profiler: the thread's CPU clock read around each part of a
  60 s flight (encoding and decoding the frame, the autopilot's tick and in it the EKF, commander
  and control law, both logs, the reply, the simulator's physics, the summary), microseconds of
  CPU per frame; the lockstep loop and the rest is what is left of the flight's CPU time.
- ``big``: a campaign of ``--flights`` flights of ``--duration-s`` (default 1,000 of 60 s) with its
  report, printing the resident memory of the scheduler and of each worker ten times along the way.

Run it with ``nice``: it keeps both cores busy.
"""
from __future__ import annotations

import argparse
import cProfile
import os
import pstats
import statistics
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from gcs_tools.campaign import campaign, expand, load  # noqa: E402

SCENARIO = "paper-appendix-robust"
FRAME_HZ = 250.0


def spec_text(flights: int, duration_s: float, name: str) -> str:
    return f"""[campaign]
name = "{name}"
scenarios = ["{SCENARIO}"]
controllers = ["full"]
seeds = [0]
duration_s = {duration_s!r}
set = ["plant_change=[]"]
[monte_carlo]
draws = {flights}
seed = 1
[monte_carlo.vary]
"wind.intensity" = {{uniform = [0.0, 1.5]}}
"plant.m_p_kg" = {{uniform = [0.0, 2.0]}}
"""


def _campaign(tmp: Path, flights: int, duration_s: float, workers: int, in_process: bool, name: str,
              memory_samples: int = 0):
    spec = tmp / f"{name}.toml"
    spec.write_text(spec_text(flights, duration_s, name))
    with open(os.devnull, "w") as quiet:
        t0 = time.perf_counter()
        outcome, files, runs, d = campaign(str(spec), str(tmp / name), workers, None, False, in_process,
                                           stream=quiet if not memory_samples else None,
                                           memory_samples=memory_samples)
        wall = time.perf_counter() - t0
    bad = [r for r in outcome.rows if r["status"] in ("failed", "timeout")]
    if bad:
        print(f"  {len(bad)} runs failed, e.g.: {bad[0]['reason']}")
    return outcome, files, wall


def throughput(tmp: Path, a) -> None:
    n, dur = a.throughput_flights, a.throughput_duration_s
    rates = {}
    for workers in (1, 2):
        load0 = os.getloadavg()[0]
        outcome, _, wall = _campaign(tmp, n, dur, workers, not a.sitl, f"throughput-{workers}")
        rates[workers] = n / wall * 3600.0
        runs_wall = sum(r["wall_time_s"] for r in outcome.rows)
        cpu = sum(r["cpu_time_s"] or 0.0 for r in outcome.rows)
        print(f"  {workers} worker(s): {n} flights of {dur:g} s in {wall:.1f} s (cluster start-up included): "
              f"{rates[workers]:.0f} flights/hour; the runs themselves {runs_wall / n:.2f} s wall, "
              f"{cpu / n:.2f} s CPU each; load average {load0:.1f} -> {os.getloadavg()[0]:.1f}")
        # where the time went: cluster start-up, each worker's busy time and first (warm-up) run, the rest
        by_worker: dict = {}
        for r in outcome.rows:
            by_worker.setdefault(r["worker"], []).append(r)
        busy = {w: sum(r["wall_time_s"] for r in rs) for w, rs in by_worker.items()}
        first = {w: rs[0]["wall_time_s"] - sum(r["wall_time_s"] for r in rs[1:]) / max(len(rs) - 1, 1)
                 for w, rs in by_worker.items()}
        span = outcome.wall_s - outcome.startup_s
        print(f"    cluster start-up {outcome.startup_s:.1f} s; runs {span:.1f} s; report and the rest "
              f"{wall - outcome.wall_s:.1f} s; per worker: " + ", ".join(
                  f"{len(by_worker[w])} runs busy {busy[w]:.1f} s (idle {span - busy[w]:.1f} s, first run "
                  f"{first[w]:+.1f} s over the others' mean)" for w in busy))
    print(f"throughput: 2 workers / 1 worker = {rates[2] / rates[1]:.2f}x (target >= 1.7x); "
          f"load average {os.getloadavg()[0]:.1f}")


def overhead(tmp: Path, a) -> None:
    from distributed import Client, LocalCluster
    import logging
    n, dur = a.throughput_flights, a.throughput_duration_s
    outcome, _, wall = _campaign(tmp, n, dur, 1, not a.sitl, "overhead")
    runs_wall = sum(r["wall_time_s"] for r in outcome.rows)
    per_run = (wall - runs_wall) / n
    t_run = [r["wall_time_s"] / r["sim_time_s"] for r in outcome.rows if r["sim_time_s"]]
    flight300 = 300.0 * sum(t_run) / len(t_run)
    print(f"overhead: 1 worker, {n} runs: campaign {wall:.1f} s, the runs {runs_wall:.1f} s: {per_run:.2f} s a run "
          f"with the cluster's start-up and the report, {100 * per_run / flight300:.1f} % of a 300 s flight's run time "
          f"({flight300:.1f} s here) (target < 5 %)")
    with LocalCluster(n_workers=1, threads_per_worker=1, processes=True, host="127.0.0.1",
                      dashboard_address="127.0.0.1:0", silence_logs=logging.ERROR) as cluster, Client(cluster) as c:
        c.submit(int, 0).result()
        t0 = time.perf_counter()
        futs = c.map(int, range(500), pure=False)
        c.gather(futs)
        rt = (time.perf_counter() - t0) / 500
    print(f"overhead: an empty Dask task {rt * 1e3:.2f} ms (500 in a row), {100 * rt / flight300:.4f} % of that flight")


def rtf(tmp: Path, a) -> None:
    """The start-up once (a 0.1 s flight in this fresh process: the compiled kernels loaded from
    their cache, what every process pays once), then ``--rtf-flights`` flights of 300 s as
    ``fly_summary`` flies them (both logs, the summary), as a campaign's worker flies its runs:
    each flight's real-time factor in wall time, and per CPU second with its logs and summary; the
    target is judged on the median of the latter."""
    from gcs_tools.lockstep import fly_summary
    t0, c0 = time.perf_counter(), time.process_time()
    fly_summary(SCENARIO, 0, duration_s=0.1)
    start_wall, start_cpu = time.perf_counter() - t0, time.process_time() - c0
    flights, per_cpu = [], []
    for _ in range(a.rtf_flights):
        t0, c0 = time.perf_counter(), time.process_time()
        s = fly_summary(SCENARIO, 0)
        wall, cpu = time.perf_counter() - t0, time.process_time() - c0
        flights.append(s["real_time_factor"])
        per_cpu.append(s["sim_time_s"] / cpu)
        print(f"rtf: {SCENARIO} {s['sim_time_s']:.0f} s in-process: flight {s['wall_time_s']:.2f} s wall = "
              f"{s['real_time_factor']:.1f}x real time; with its logs and summary {wall:.2f} s wall, {cpu:.2f} s CPU "
              f"({per_cpu[-1]:.1f}x per CPU second); load average {os.getloadavg()[0]:.1f}")
        sys.stdout.flush()
    med = statistics.median(per_cpu)
    first = s["sim_time_s"] / (start_cpu + s["sim_time_s"] / med)
    print(f"rtf: median of {len(per_cpu)}: {statistics.median(flights):.1f}x real time in wall time, "
          f"{med:.1f}x per CPU second with the logs and summary (target >= 60x: {'met' if med >= 60.0 else 'missed'}); "
          f"start-up once a process {start_cpu:.2f} s CPU ({start_wall:.2f} s wall): a process's first flight "
          f"with it {first:.1f}x per CPU second")


PARTS = (   # the first match of the function's file names its part
    ("planner", ("autopilot/planning/",)),
    ("autopilot EKF", ("autopilot/estimation/", "filterpy")),
    ("autopilot control law", ("autopilot/control/",)),
    ("HIL codecs and MAVLink (both sides)", ("autopilot/link/", "simulator/link", "pymavlink", "tandem_common/mavlink")),
    ("logs (MCAP writing, summary)", ("autopilot/log/", "simulator/log", "mcap", "gcs_tools/analysis",
                                      "gcs_tools/logs")),
    ("simulator physics (plant, wind, actuators)", ("simulator/plant", "simulator/wind", "simulator/actuators")),
    ("simulator sensors", ("simulator/sensors",)),
    ("autopilot (rest: core, commander, params)", ("autopilot/",)),
    ("simulator (rest: session, scenario)", ("simulator/",)),
    ("lockstep loop", ("gcs_tools/lockstep",)),
    ("numpy and scipy", ("numpy", "scipy")),
)


def profile(tmp: Path, a) -> None:
    from gcs_tools.lockstep import fly_summary
    prof = cProfile.Profile(time.process_time)   # CPU time: on a shared machine wall time counts the others
    prof.enable()
    s = fly_summary(SCENARIO, 0, sets=("scenario.duration_s=60.0",))
    prof.disable()
    frames = s["sim_time_s"] * FRAME_HZ
    st = pstats.Stats(prof)
    def part_of(file: str) -> str:
        for part, keys in PARTS:
            if any(k in file for k in keys):
                return part
        return "other (the standard library and the rest)"

    parts: dict[str, float] = {}
    for (file, _, func), (_, _, tottime, _, callers) in st.stats.items():
        if file == "~" and callers:    # a built-in (math, struct, numpy's C calls): its callers' part
            for (cfile, _, _), (_, _, ctt, _) in callers.items():
                name = part_of(cfile)
                parts[name] = parts.get(name, 0.0) + ctt
            continue
        name = part_of(file)
        parts[name] = parts.get(name, 0.0) + tottime
    total = sum(parts.values())
    print(f"profile: {SCENARIO} 60 s in-process under cProfile, {total / frames * 1e6:.0f} us a frame in all:")
    for name, t in sorted(parts.items(), key=lambda kv: -kv[1]):
        print(f"  {name:<50} {t / frames * 1e6:7.1f} us a frame  {100 * t / total:5.1f} %")


def _timed(acc: dict, owner, name: str, part: str) -> None:
    """Charge the CPU time of ``owner.name`` (a class's or a module's, where it exists) to ``part``."""
    f = owner.__dict__.get(name)
    if f is None:
        return
    clock = time.thread_time

    def timed(*args, **kwargs):
        t0 = clock()
        try:
            return f(*args, **kwargs)
        finally:
            acc[part] = acc.get(part, 0.0) + clock() - t0
    setattr(owner, name, timed)


SPLIT = (   # (module, owner, function, part); a part inside another is indented under it
    ("simulator.link", "HilCodec", "encode_frame", "simulator: encoding the frame (HIL messages)"),
    ("simulator.link", "HilCodec", "frame_carried", "simulator: encoding the frame (HIL messages)"),
    ("autopilot.link.hil", "HilCodec", "decode_datagram", "autopilot: decoding the frame"),
    ("autopilot.link.hil", "HilCodec", "decode_carried", "autopilot: decoding the frame"),
    ("autopilot.core", "Autopilot", "tick", "autopilot: tick"),
    ("autopilot.estimation.ekf", "PlanarEkf", "predict_imu", "  EKF predict"),
    ("autopilot.estimation.ekf", "PlanarEkf", "update_baro", "  EKF baro update"),
    ("autopilot.estimation.ekf", "PlanarEkf", "update_gps", "  EKF GPS update"),
    ("autopilot.commander.commander", "Commander", "step", "  commander"),
    ("autopilot.control.sliding", "SlidingController", "step", "  control law"),
    ("autopilot.log.flight_log", "FlightLog", "tick", "autopilot: 50 Hz log"),
    ("autopilot.link.hil", "HilCodec", "actuators", "the reply (encoding, decoding)"),
    ("autopilot.link.hil", "HilCodec", "actuators_carried", "the reply (encoding, decoding)"),
    ("simulator.link", "HilCodec", "replies", "the reply (encoding, decoding)"),
    ("simulator.session", "Simulation", "advance", "simulator: physics, wind, sensors"),
    ("simulator.log", "TruthLog", "frame", "simulator: 50 Hz log"),
    ("gcs_tools.logs", "Log", "__init__", "summary (reading logs back, metrics)"),
    ("gcs_tools.logs", "MemoryLog", "__init__", "summary (reading logs back, metrics)"),
    ("gcs_tools.analysis", None, "summarize", "summary (reading logs back, metrics)"),
)


def split(tmp: Path, a) -> None:
    """Where an in-process frame's CPU time goes, without a profiler: the thread's CPU clock read
    around each part (``SPLIT``), a 60 s flight as ``fly_summary`` flies it (both logs, summary)."""
    import importlib
    from gcs_tools import lockstep
    fly_summary = lockstep.fly_summary
    fly_summary(SCENARIO, 0, sets=("scenario.duration_s=2.0",))      # imports and caches warm
    acc: dict = {}
    for mod, owner, name, part in SPLIT:
        m = importlib.import_module(mod)
        if owner is None:
            _timed(acc, m, name, part)          # a module's function
        elif hasattr(m, owner):
            _timed(acc, getattr(m, owner), name, part)
    c0 = time.process_time()
    s = fly_summary(SCENARIO, 0, sets=("scenario.duration_s=60.0",))
    cpu = time.process_time() - c0
    frames = s["sim_time_s"] * FRAME_HZ
    top = sum(t for k, t in acc.items() if not k.startswith(" "))
    acc["the lockstep loop, set-up and the rest"] = cpu - top
    print(f"split: {SCENARIO} 60 s in-process (fly_summary), {cpu / frames * 1e6:.0f} us of CPU a frame, "
          f"{s['sim_time_s'] / cpu:.1f}x real time per CPU second (the clock reads included); load average "
          f"{os.getloadavg()[0]:.1f}")
    for part in dict.fromkeys([p for *_, p in SPLIT] + ["the lockstep loop, set-up and the rest"]):
        if part in acc:
            t = acc[part]
            print(f"  {part:<50} {t / frames * 1e6:7.1f} us a frame  {100 * t / cpu:5.1f} %")


def big(tmp: Path, a) -> None:
    outcome, files, wall = _campaign(tmp, a.flights, a.duration_s, 2, not a.sitl, "big", memory_samples=10)
    print(f"big: {len(outcome.rows)} flights of {a.duration_s:g} s on 2 workers in {wall:.0f} s "
          f"({len(outcome.rows) / wall * 3600:.0f} flights/hour); report {files.get('report')}")
    for m in outcome.memory:
        print(f"  after {m['done']:5d} runs: scheduler {m['scheduler_mb']:.0f} MB, workers "
              + ", ".join(f"{w:.0f}" for w in m["workers_mb"]) + " MB")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--only", default="throughput,overhead,rtf,profile,big")
    ap.add_argument("--flights", type=int, default=1000)
    ap.add_argument("--duration-s", type=float, default=60.0)
    # 24: a worker's first run also imports the flight's code and loads its kernels (about 1.2 s,
    # once); with 8 flights of 60 s (0.8 s each now) that one-time cost was a fifth of the campaign
    ap.add_argument("--throughput-flights", type=int, default=24)
    ap.add_argument("--rtf-flights", type=int, default=3, help="rtf: 300 s flights after the start-up")
    ap.add_argument("--throughput-duration-s", type=float, default=60.0)
    ap.add_argument("--sitl", action="store_true", help="two-process SITL runs instead of in-process")
    ap.add_argument("--keep", default=None, metavar="DIR", help="keep the campaigns' folders here")
    a = ap.parse_args(argv)
    steps = {"throughput": throughput, "overhead": overhead, "rtf": rtf, "profile": profile, "split": split,
             "big": big}
    only = [s for s in a.only.split(",") if s]
    bad = [s for s in only if s not in steps]
    if bad:
        ap.error(f"--only {a.only!r}: known parts are {', '.join(steps)}")
    expand(load_spec_check())
    with tempfile.TemporaryDirectory(prefix="campaign-bench-") as t:
        tmp = Path(a.keep or t)
        tmp.mkdir(parents=True, exist_ok=True)
        for s in only:
            steps[s](tmp, a)
            sys.stdout.flush()
    return 0


def load_spec_check():
    """The benchmark's spec is a valid spec (checked before anything flies)."""
    with tempfile.NamedTemporaryFile("w", suffix=".toml", delete=False) as fh:
        fh.write(spec_text(2, 1.0, "check"))
    try:
        return load(fh.name)
    finally:
        os.unlink(fh.name)


if __name__ == "__main__":
    sys.exit(main())
