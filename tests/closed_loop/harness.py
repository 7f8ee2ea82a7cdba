"""In-process lockstep: the simulator's session and the autopilot's core in one process, no sockets.

Each frame takes the path it takes over UDP, less the socket: the simulator's ``HilCodec`` encodes
it (``HIL_STATE_QUATERNION``, ``HIL_GPS``, ``HIL_SENSOR``), the autopilot's ``HilCodec`` decodes it
into a ``SensorFrame`` (latitude and longitude to the plane), ``Autopilot.tick`` runs, and the reply
goes back as ``HIL_ACTUATOR_CONTROLS`` through the simulator's codec and ``RotorCommand``. The
autopilot is configured from the scenario as ``tandem-autopilot --scenario`` configures it
(``autopilot.app._configure``), and GPS fixes join the frame they came with, as in ``app.run``.

So a scenario that flies itself (``[start]``) gives here the flight the two processes give in
lockstep, bit for bit (``test_harness.py`` compares the truth logs), in a fraction of the time:
this is what the closed-loop tests fly. ``script(t_s, vehicle)`` may submit commands through the
``VehicleHandle`` a link would use; they are carried out at the next tick, as a link's are.
"""
from __future__ import annotations

from dataclasses import dataclass, field, replace

from autopilot import app as autopilot_app
from autopilot.link.hil import HilCodec as AutopilotCodec
from simulator import scenario as scn
from simulator.actuators import RotorCommand
from simulator.app import link_frame
from simulator.link import HilCodec as SimCodec
from simulator.session import Simulation


@dataclass
class Flight:
    """What a harness flight leaves: the two sides, and one record every ``record_every`` frames
    (simulated time, truth, the state flown on, the reference position ``[x_d_m, z_d_m]`` or None,
    the rotor commands, the mode, and the controller's output ``ctl``, a ``ControlOutput`` or None)."""
    sim: Simulation
    autopilot: object
    records: list = field(default_factory=list)
    events: list = field(default_factory=list)       # the autopilot's Events, in order
    frames: int = 0


def fly(scenario: str, seed: int = 0, duration_s: float | None = None, sets: tuple = (), params: tuple = (),
        controller: str | None = None, feedback: str = "estimate", record_every: int = 25, script=None,
        truth_log: str | None = None, truth_log_rate_hz: float = 50.0) -> Flight:
    """Fly ``scenario`` (a name or a file) in lockstep until its duration (or ``duration_s``).
    ``sets``: ``SECTION.KEY=VALUE`` for both sides (as ``tandem fly --set``); ``params``:
    ``NAME=VALUE`` autopilot parameters; ``truth_log``: write the simulator's truth log (MCAP)."""
    overrides = list(sets) + ([f"scenario.duration_s={duration_s}"] if duration_s is not None else [])
    sc = scn.load(scenario, overrides)
    sim = Simulation(sc, seed)
    argv = ["--scenario", scenario, "--feedback", feedback, "--gcs", "none"]
    for s in overrides:
        argv += ["--set", s]
    for p in params:
        argv += ["--param", p]
    if controller:
        argv += ["--controller", controller]
    ap, home, _ = autopilot_app._configure(autopilot_app.build_parser().parse_args(argv))
    vehicle = ap.handle()
    sim_codec = SimCodec(sc.values["home"]["heading_deg"])
    ap_codec = AutopilotCodec(home, int(ap.store["MAV_SYS_ID"]))
    cmd = RotorCommand()
    counters = {"frames": 0, "resends": 0, "late_replies": 0, "duplicate_replies": 0, "future_replies": 0}
    log = None
    if truth_log:
        from simulator.log import TruthLog
        log = TruthLog(truth_log, sim, seed, truth_log_rate_hz)
    flight = Flight(sim, ap)
    frame = sim.frame
    if log is not None:
        log.frame(frame, cmd, counters)
    while True:
        got = ap_codec.decode_datagram(link_frame(sim_codec, sim, frame))
        f = got.frame if not got.gps else replace(got.frame, gps=tuple(got.gps))
        if script is not None:
            script(f.t_us / 1e6, vehicle)
        result = ap.tick(f, vehicle.take())
        out = result.output
        flight.events.extend(result.events)
        if flight.frames % record_every == 0:
            vs = out.state
            r = out.reference
            flight.records.append({
                "t_s": f.t_us / 1e6, "truth": list(frame.state[:6]),
                "flown": None if vs is None else [vs.x_m, vs.z_m, vs.th_rad, vs.xd_mps, vs.zd_mps, vs.thd_radps],
                "ref": None if r is None else [r.x_d_m, r.z_d_m], "ctl": out.control,
                "u": [out.left, out.right], "mode": str(result.status.mode), "armed": out.armed})
        for t_us, controls, mode in sim_codec.replies(ap_codec.actuators(f.t_us, out.left, out.right, out.armed)):
            if t_us == frame.t_us:
                cmd.set_from(controls, mode)
        frame = sim.advance(*cmd.fractions())
        flight.frames += 1
        counters["frames"] += 1
        if log is not None:
            log.frame(frame, cmd, counters)
        if sim.finished:
            break
    if log is not None:
        log.close({"scenario": sc.name, "seed": seed, "outcome": "duration reached", "sim_time_s": sim.t_s,
                   **counters, "crashed": sim.crashed, "events": sim.events})
    return flight


def ground_station(scenario: str, sets: tuple = ()):
    """The script ``tandem fly`` plays for a scenario without ``[start]``: upload its fence, rally
    points and mission (positions rounded as ``MISSION_ITEM_INT`` carries them), arm once the
    pre-arm checks pass, start the mission. Returns ``(script, said)``: ``said`` collects the
    vehicle's verdicts."""
    import math

    import numpy as np

    from autopilot import messages as C
    from autopilot.commander import mission as MI
    from gcs_tools.scenario_plan import from_scenario

    plan = from_scenario(scn.load(scenario, list(sets)))

    def raw(seq, it):
        s = 1.0 if it.frame == MI.F_MISSION else 1e7
        f32 = lambda v: float(np.float32(v))     # noqa: E731 (REAL32 on the wire)
        xi = (int(round(it.x * s)) if math.isfinite(it.x) else 0) / s
        yi = (int(round(it.y * s)) if math.isfinite(it.y) else 0) / s
        return MI.RawItem(seq, it.frame, it.command, 1 if seq == 0 else 0, it.autocontinue,
                          tuple(f32(v) for v in it.params), xi, yi, f32(it.z))

    said: list = []

    def script(t_s, vehicle):
        if not said:
            for kind, items in plan.lists.items():
                if items:
                    said.append(vehicle.submit(C.SetList(kind, tuple(raw(i, it) for i, it in enumerate(items)))))
        elif len(said) == sum(1 for v in plan.lists.values() if v) and vehicle.status.pre_arm_failure is None:
            said.append(vehicle.submit(C.Arm()))
            if plan.mission:
                said.append(vehicle.submit(C.MissionStart()))

    return script, said
