"""Simulator speed: physics steps per second and the simulator's own time per frame.

    python bench/sim_frame.py [--frames N] [--scenario NAME] [--wind-intensity Q] [--against-no-fence]
                             [--set SECTION.KEY=VALUE ...]

A frame is what the simulator does between two actuator replies in lockstep: four RK4 steps
(1000 Hz physics, 250 Hz frames), plant changes, wind, sensors, MAVLink encoding and the UDP send
(to a local socket nobody reads). Target (issue 2): at most 60 us per frame on a 2-core machine.
Figures are medians of five repetitions, with their ratio to the target.

``--against-no-fence`` measures the cost of the obstacle check: the scenario as it is and again
with its ``[fence]`` emptied (the simulator's code path without obstacles), the two alternated in
one run so that both see the same machine load, timed in the process's CPU time and the fastest
of five repetitions taken (on a busy machine wall time and medians drown a microsecond).
"""
from __future__ import annotations

import argparse
import socket
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from simulator import plant, scenario  # noqa: E402
from simulator.app import link_frame  # noqa: E402
from simulator.link import HilServer  # noqa: E402
from simulator.session import Simulation  # noqa: E402

TARGET_US = 60.0
CLOCK = time.perf_counter   # --against-no-fence: time.process_time


def physics_steps_per_s(n: int) -> float:
    d = plant.derive(plant.PlantParams(0.5, 3.0, 2.0, 0.4, 1.0, 1.57, 0.05, 80.0, 9.81))
    s = (0.0, 10.0, 0.05, 1.0, 0.2, 0.0, 24.5, 24.5)
    t = time.perf_counter()
    for _ in range(n):
        s = plant.rk4_step(s, 24.6, 24.4, 1.0, 0.1, d, 0.001)
    return n / (time.perf_counter() - t)


NO_FENCE = ["fence.circles=[]", "fence.polygons=[]"]


def frame_us(sc_name: str, wind: float, n: int, extra: list[str] = ()) -> dict:
    sc = scenario.load(sc_name, [f"wind.intensity={wind}", "scenario.duration_s=0", *extra])
    sim = Simulation(sc, seed=0)
    link = HilServer("127.0.0.1", 0)
    sink = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sink.bind(("127.0.0.1", 0))
    sink.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 16)
    link.peer = sink.getsockname()
    u = sim.params.hover_thrust_per_rotor_N() / sim.params.T_max_N
    parts = {}
    t = CLOCK()
    for _ in range(n):
        sim.advance(u, u)
    parts["physics+wind+sensors"] = (CLOCK() - t) / n * 1e6
    frames = [sim.advance(u, u) for _ in range(n)]
    t = CLOCK()
    data = [link_frame(link, sim, f) for f in frames]
    parts["encode"] = (CLOCK() - t) / n * 1e6
    t = CLOCK()
    for d in data:
        link.send(d)
    parts["send"] = (CLOCK() - t) / n * 1e6
    t = CLOCK()
    for _ in range(n):
        link.send(link_frame(link, sim, sim.advance(u, u)))
    parts["frame"] = (CLOCK() - t) / n * 1e6
    link.close()
    sink.close()
    return parts


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=20000)
    ap.add_argument("--scenario", default="paper-appendix")
    ap.add_argument("--wind-intensity", type=float, default=1.0)
    ap.add_argument("--set", action="append", default=[], metavar="SECTION.KEY=VALUE",
                    help="override a scenario setting (repeatable), e.g. --set initial.x_m=15")
    ap.add_argument("--against-no-fence", action="store_true",
                    help="also the same scenario without its fence, alternated: the obstacle check's cost")
    a = ap.parse_args()
    if a.against_no_fence:
        global CLOCK
        CLOCK = time.process_time
        runs = {"with fence": [], "without fence": []}
        for _ in range(5):
            runs["with fence"].append(frame_us(a.scenario, a.wind_intensity, a.frames, a.set))
            runs["without fence"].append(frame_us(a.scenario, a.wind_intensity, a.frames, a.set + NO_FENCE))
        n_obs = len(scenario.load(a.scenario, a.set).obstacles.shapes)
        print(f"scenario {a.scenario} ({n_obs} obstacles), wind intensity {a.wind_intensity:g}, {a.frames} frames x 5, "
              f"alternated, fastest of five in CPU time")
        med = {}
        for name, rs in runs.items():
            med[name] = {k: min(r[k] for r in rs) for k in rs[0]}
            print(f"{name:<14} physics+wind+sensors {med[name]['physics+wind+sensors']:7.1f} us   frame {med[name]['frame']:7.1f} us")
        d = med["with fence"]["physics+wind+sensors"] - med["without fence"]["physics+wind+sensors"]
        print(f"obstacle check: {d:+.1f} us per frame ({d / 4:+.2f} us per RK4 step), "
              f"{d / med['without fence']['frame'] * 100:+.1f} % of a frame")
        return
    sps = statistics.median(physics_steps_per_s(a.frames * 4) for _ in range(5))
    runs = [frame_us(a.scenario, a.wind_intensity, a.frames, a.set) for _ in range(5)]
    med = {k: statistics.median(r[k] for r in runs) for k in runs[0]}
    print(f"scenario {a.scenario}, wind intensity {a.wind_intensity:g}, {a.frames} frames x 5")
    print(f"physics RK4 steps per second        {sps:12,.0f}")
    for k, v in med.items():
        print(f"per frame: {k:<24} {v:8.1f} us")
    print(f"frame time / target ({TARGET_US:.0f} us)          {med['frame'] / TARGET_US:8.2f}")
    print(f"frames per second (simulator alone)  {1e6 / med['frame']:10,.0f}  = {1e6 / med['frame'] / 250:.0f}x real time at 250 Hz")


if __name__ == "__main__":
    main()
