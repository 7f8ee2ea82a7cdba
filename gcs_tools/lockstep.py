"""In-process lockstep: the simulator's session and the autopilot's core in one process, no sockets.

Each frame takes the path it takes over UDP, less the socket and the bytes: the simulator's
``HilCodec`` makes its messages (``HIL_STATE_QUATERNION``, ``HIL_GPS``, ``HIL_SENSOR``) and hands
their field values across as the autopilot would unpack them from the datagram (``frame_carried``:
one ``struct`` pack and unpack a message, float32 and integer fields), the autopilot's
``HilCodec`` reads them into a ``SensorFrame`` (``decode_carried``: latitude and longitude to the
plane, the arithmetic of its datagram decoder), ``Autopilot.tick`` runs, and the reply goes back as
``HIL_ACTUATOR_CONTROLS``' two float32 controls and mode (``actuators_carried``) to
``RotorCommand``. The ground truth (``HIL_STATE_QUATERNION``), which the autopilot only logs (or
flies on with ``--feedback truth``), is handed across on the frames its log samples and not on
the others. ``fly(..., wire_bytes=True)`` packs and parses the real datagrams instead, to the same
flight (tests/closed_loop/test_wire.py; tests/unit/test_hil_codec.py compares the frames). The
autopilot is configured from the scenario as ``tandem-autopilot --scenario`` configures it
(``autopilot.app._configure``), and GPS fixes join the frame they came with, as in ``app.run``.

So a scenario that flies itself (``[start]``) gives here the flight the two processes give in
lockstep, bit for bit (``tests/sitl/test_harness_equals_sitl.py`` compares the truth logs), in a
fraction of the time. ``script(t_s, vehicle)`` may submit commands through the ``VehicleHandle`` a
link would use; they are carried out at the next tick, as a link's are.

``ground_station=True`` flies what ``tandem fly`` flies: the scenario's ``[autopilot]`` parameters
go in as ``PARAM_SET`` would put them (float32 on the wire), its fence, rally and mission as the
mission protocol would (``MISSION_ITEM_INT``: latitude and longitude in 1e-7 degrees, params and
altitude float32), ``COM_END_DISARM`` ends the session at the frame the vehicle disarms, and a
scenario without ``[start]`` is armed and started at the tick the vehicle becomes ready (what
``COM_RDY_HOLD_S`` makes of ``tandem fly``'s ground station). ``fly_summary`` adds both logs and
returns the figures ``tandem fly --json`` gives, from ``gcs_tools.analysis``.

This module is the one place in ``gcs_tools`` that imports the autopilot (the layering test says
why): it composes both programs in one process, as ``tandem fly`` composes them as processes.
"""
from __future__ import annotations

import gc
import math
import struct
import tempfile
import time
from dataclasses import dataclass, field, replace
from pathlib import Path

from autopilot import app as autopilot_app
from autopilot import messages as C
from autopilot.commander import mission as MI
from autopilot.link.hil import HilCodec as AutopilotCodec
from simulator import scenario as scn
from simulator.actuators import RotorCommand
from simulator.app import link_frame
from simulator.link import HilCodec as SimCodec
from simulator.session import Simulation
from tandem_common.controllers import CONTROLLERS
from tandem_common.events import EventKind

from . import analysis
from .logs import MemoryLog
from .missionfile import FENCE, MISSION, RALLY
from .scenario_plan import from_scenario


class LockstepError(ValueError):
    """The flight could not be set up (a bad scenario or override, a list the vehicle refused)."""


@dataclass
class Flight:
    """What a lockstep flight leaves: the two sides, and one record every ``record_every`` frames
    (simulated time, truth, the state flown on, the reference position ``[x_d_m, z_d_m]`` or None, the
    rotor commands, the mode, and the controller's output ``ctl``, a ``ControlOutput`` or None)."""
    sim: Simulation
    autopilot: object
    records: list = field(default_factory=list)
    events: list = field(default_factory=list)       # the autopilot's Events, in order
    frames: int = 0
    outcome: str = "duration reached"
    setup: dict = field(default_factory=dict)         # ground_station: what was set and uploaded
    logs: dict = field(default_factory=dict)          # keep_logs: "sim", "autopilot" -> logs.MemoryLog


def _f32(v: float) -> float:
    """A value as it arrives in a MAVLink float field."""
    return struct.unpack("<f", struct.pack("<f", float(v)))[0]


def wire_item(seq: int, it) -> MI.RawItem:
    """A ground station's item as the vehicle decodes it from ``MISSION_ITEM_INT``
    (``gcs_tools.client.mission_upload`` sends it, ``autopilot.link.mission_proto`` decodes it)."""
    def to_int(v: float, scale: float) -> int:
        return int(round(v * scale)) if math.isfinite(v) else 0
    scale = 1.0 if it.frame == MI.F_MISSION else 1e7
    back = 1.0 if it.frame == MI.F_MISSION else 1e-7
    return MI.RawItem(seq, it.frame, it.command, 1 if seq == 0 else 0, it.autocontinue,
                      tuple(_f32(p) for p in it.params), to_int(it.x, scale) * back, to_int(it.y, scale) * back,
                      _f32(it.z))


def _ground_station_setup(vehicle, plan) -> dict:
    """What ``tandem fly`` does over MAVLink before the clock starts: parameters (refusals because
    of another parameter tried again once the rest are in), then fence, rally and mission."""
    todo = dict(plan.params)
    why = {}
    for _ in range(3):
        for name, value in list(todo.items()):
            try:
                vehicle.params.set(name, _f32(value))
                del todo[name]
            except ValueError as e:       # ParamError
                why[name] = str(e)
        if not todo:
            break
    if todo:
        name = next(iter(todo))
        raise LockstepError(f"the vehicle refused {name} = {todo[name]:g}: {why[name]}")
    uploaded = {}
    for kind, word in ((FENCE, "fence"), (RALLY, "rally"), (MISSION, "mission")):
        items = plan.lists[kind]
        uploaded[word] = len(items)
        if not items:
            continue
        v = vehicle.submit(C.SetList(kind, tuple(wire_item(i, it) for i, it in enumerate(items))))
        if not v.accepted:
            raise LockstepError(f"the vehicle refused the {word}: {v.text}")
    return {"params_set": len(plan.params), "uploaded": uploaded}


#: a full collection before every this many flights of a process (``fly``)
COLLECT_EVERY_FLIGHTS = 16
_flights_since_collect = 0


def fly(*args, **kwargs) -> Flight:
    """``_fly``, with what the process holds before the flight (the imports' objects) set aside
    from the garbage collector's passes (``gc.freeze``) while it flies: the collector's full
    passes, a few a flight, walked all of it each time (117 ms each in a 300 s flight). Given back
    at the end, unless something else had frozen objects before. Frozen, the earlier flights'
    garbage in reference cycles is not collected either, and given back it no longer counts
    towards the next full collection (CPython starts one when the objects promoted to the oldest
    generation since the last reach a quarter of it): a campaign's worker grew 0.5 MB a flight,
    so a full collection runs before every ``COLLECT_EVERY_FLIGHTS``-th flight (about 65 ms)."""
    global _flights_since_collect
    frozen_before = gc.get_freeze_count()
    _flights_since_collect += 1
    if _flights_since_collect >= COLLECT_EVERY_FLIGHTS and not frozen_before:
        _flights_since_collect = 0
        gc.collect()
    gc.freeze()
    try:
        return _fly(*args, **kwargs)
    finally:
        if not frozen_before:
            gc.unfreeze()


def _fly(scenario: str, seed: int = 0, duration_s: float | None = None, sets: tuple = (), params: tuple = (),
         controller: str | None = None, feedback: str = "estimate", record_every: int = 25, script=None,
         truth_log: str | None = None, truth_log_rate_hz: float = 50.0, autopilot_log: str | None = None,
         autopilot_log_rate_hz: float = 50.0, ground_station: bool = False, tamper=None,
         wire_bytes: bool = False, keep_logs: bool = False) -> Flight:
    """Fly ``scenario`` (a name or a file) in lockstep until its duration (or ``duration_s``).
    ``sets``: ``SECTION.KEY=VALUE`` for both sides (as ``tandem fly --set``); ``params``:
    ``NAME=VALUE`` autopilot parameters; ``truth_log`` / ``autopilot_log``: write the simulator's /
    the autopilot's log (MCAP); ``ground_station``: fly as ``tandem fly`` does (module docstring);
    ``tamper(frame)``: a faulty sensor or link, the simulator's ``Frame`` as the autopilot is sent it
    (the simulator's own state is untouched). ``wire_bytes``: each frame and reply is packed into
    its MAVLink bytes and decoded from them, as over UDP; by default (False) the messages' values
    go across as the receiver would unpack them (float32, integer fields; the module docstring),
    the same frames without the bytes (tests/closed_loop/test_wire.py flies both). ``keep_logs``: the
    logs written are also kept in memory, ``Flight.logs`` (``gcs_tools.logs.MemoryLog``: the records
    reading the files back gives).
    Raises ``LockstepError`` (a ``ValueError``) on a bad scenario, override or parameter."""
    overrides = list(sets) + ([f"scenario.duration_s={duration_s}"] if duration_s is not None else [])
    try:
        sc = scn.load(scenario, overrides)
    except scn.ScenarioError as e:
        raise LockstepError(str(e)) from None
    plan = None
    argv = ["--scenario", scenario, "--feedback", feedback, "--gcs", "none", "--seed", str(seed)]
    for s in overrides:
        argv += ["--set", s]
    if ground_station:
        try:
            plan = from_scenario(sc, list(params) + ([f"CTL_TYPE={CONTROLLERS.index(controller)}"]
                                                     if controller else []))
        except ValueError as e:            # ScenarioPlanError
            raise LockstepError(str(e)) from None
        unattended = "start" in sc.foreign
        plan.params.setdefault("COM_END_DISARM", 1.0)
        if not unattended and plan.mission:
            plan.params.setdefault("COM_RDY_HOLD_S", 60.0)
        argv.append("--gcs-setup")
        for k, v in plan.boot_params.items():
            argv += ["--param", f"{k}={v!r}"]
    else:
        for p in params:
            argv += ["--param", p]
        if controller:
            argv += ["--controller", controller]
    try:
        ap, home, meta = autopilot_app._configure(autopilot_app.build_parser().parse_args(argv))
    except (ValueError, KeyError) as e:
        raise LockstepError(str(e)) from None
    sim = Simulation(sc, seed)
    vehicle = ap.handle()
    flight = Flight(sim, ap)
    start_on_ready = False
    if plan is not None:
        flight.setup = _ground_station_setup(vehicle, plan)
        start_on_ready = "start" not in sc.foreign and bool(plan.mission)
        flight.setup["start"] = ("scenario" if "start" in sc.foreign else
                                 "ground station" if plan.mission else "none")
    sim_codec = SimCodec(sc.values["home"]["heading_deg"])
    ap_codec = AutopilotCodec(home, int(ap.store["MAV_SYS_ID"]))
    cmd = RotorCommand()
    counters = {"frames": 0, "resends": 0, "late_replies": 0, "duplicate_replies": 0, "future_replies": 0}
    log = ap_log = None
    if truth_log:
        from simulator.log import TruthLog
        log = TruthLog(truth_log, sim, seed, truth_log_rate_hz, keep=keep_logs)
    if autopilot_log:
        from autopilot import __version__
        from autopilot.log.flight_log import FlightLog
        ap_log = FlightLog(autopilot_log, {**meta, "seed": seed, "version": __version__,
                                           "controller": ap.controller_name, "feedback": ap.feedback},
                           ap.store, ap.ekf, autopilot_log_rate_hz, keep=keep_logs)
    end_on_disarm = plan is not None
    was_armed = announced_ready = False
    frame = sim.frame
    if log is not None:
        log.frame(frame, cmd, counters)
    if wire_bytes:
        def frame_to_autopilot(fr):
            got = ap_codec.decode_datagram(link_frame(sim_codec, sim, fr))
            return got.frame if not got.gps else replace(got.frame, gps=tuple(got.gps))

        def reply_to_sim(t_us, left, right, armed):
            for t, controls, mode in sim_codec.replies(ap_codec.actuators(t_us, left, right, armed)):
                if t == frame.t_us:
                    cmd.set_from(controls, mode)
    else:
        truth_always = ap.feedback == "truth"
        home = sim.home

        def frame_to_autopilot(fr):
            # HIL_STATE_QUATERNION is handed across only on the frames the autopilot reads it: truth
            # feedback, and the samples of its log (asked of the log: its tick comes after)
            t_us = fr.t_us
            truth = truth_always or (ap_log is not None and ap_log.samples_at(t_us))
            return ap_codec.decode_carried(sim_codec.frame_carried(t_us, fr.state, fr.f_body, fr.imu, fr.baro,
                                                                   fr.gps, home, truth))

        def reply_to_sim(t_us, left, right, armed):
            t, controls, mode = ap_codec.actuators_carried(t_us, left, right, armed)
            if t == frame.t_us:
                cmd.set_from(controls, mode)
    end_us = sim.end_us
    while True:
        f = frame_to_autopilot(frame if tamper is None else tamper(frame))
        if script is not None:
            script(f.t_us / 1e6, vehicle)
        result = ap.tick(f, vehicle.take())
        out = result.output
        if result.events:
            flight.events.extend(result.events)
        if flight.frames % record_every == 0:
            vs = out.state
            r = out.reference
            flight.records.append({
                "t_s": f.t_us / 1e6, "truth": list(frame.state[:6]),
                "flown": None if vs is None else [vs.x_m, vs.z_m, vs.th_rad, vs.xd_mps, vs.zd_mps, vs.thd_radps],
                "ref": None if r is None else [r.x_d_m, r.z_d_m], "ctl": out.control,
                "u": [out.left, out.right], "mode": str(result.status.mode), "armed": out.armed})
        if start_on_ready and not announced_ready and ap.pre_arm_failure() is None:
            announced_ready = True          # the clock waits here for the ground station (COM_RDY_HOLD_S)
            for c in (C.Arm(), C.MissionStart()):
                v = vehicle.submit(c)
                if not v.accepted:
                    flight.outcome = f"the vehicle refused {type(c).__name__}: {v.text}"
        was_armed |= out.armed
        end_session = end_on_disarm and was_armed and not out.armed and ap.store["COM_END_DISARM"]
        if ap_log is not None:
            ap_log.tick(f, result)
        reply_to_sim(f.t_us, out.left, out.right, out.armed)
        frame = sim.advance(*cmd.fractions())
        flight.frames += 1
        counters["frames"] += 1
        if log is not None:
            log.frame(frame, cmd, counters)
        if end_us is not None and frame.t_us >= end_us:     # sim.finished
            break
        if end_session:
            flight.outcome = "the autopilot ended the session"
            break
    if log is not None:
        log.close({"scenario": sc.name, "seed": seed, "outcome": flight.outcome, "sim_time_s": sim.t_s,
                   **counters, "crashed": sim.crashed, "events": sim.events})
    if ap_log is not None:
        ap_log.close({"outcome": flight.outcome, "controller": ap.controller_name, "feedback": ap.feedback,
                      "sim_time_s": f.t_us / 1e6, "events": [e.as_dict() for e in flight.events]})
    if keep_logs:
        flight.logs = {name: MemoryLog(lg.kept, path) for name, lg, path in (
            ("sim", log, truth_log), ("autopilot", ap_log, autopilot_log)) if lg is not None}
    return flight


def fly_summary(scenario: str, seed: int = 0, controller: str | None = None, feedback: str = "estimate",
                sets: tuple = (), params: tuple = (), duration_s: float | None = None, skip_s: float = 0.0,
                log_rate_hz: float = 50.0, keep_logs: str | None = None, script=None) -> dict:
    """Fly as ``tandem fly`` does (``ground_station=True``) and return the figures ``tandem fly
    --json`` gives for that flight: RMS and peak position error in flight (``analysis.in_flight``),
    per phase, the final parameter
    estimates, crashed, the mission items reached; plus wall time and real-time factor of this
    process. ``skip_s`` > 0 adds ``skip``: the same error figures leaving out the first ``skip_s``
    of the flight and of each phase (as ``tandem analyze --skip-s``). The two logs are written at ``log_rate_hz`` into ``keep_logs`` (a run folder that
    ``tandem analyze`` reads) or a temporary folder, and summarised by ``gcs_tools.analysis`` from
    the records they were written with (kept in memory: the files are not read back).
    ``script``: as ``fly``'s (``tandem campaign`` stops a flight that overruns its wall time with it)."""
    with tempfile.TemporaryDirectory(prefix="lockstep-") as tmp:
        d = Path(keep_logs) if keep_logs else Path(tmp)
        d.mkdir(parents=True, exist_ok=True)
        ap_path, sim_path = d / "autopilot.mcap", d / "sim.mcap"
        wall0 = time.perf_counter()
        fl = fly(scenario, seed, duration_s, tuple(sets), tuple(params), controller, feedback,
                 record_every=1 << 30, script=script, truth_log=str(sim_path), truth_log_rate_hz=log_rate_hz,
                 autopilot_log=str(ap_path), autopilot_log_rate_hz=log_rate_hz, ground_station=True,
                 keep_logs=True)
        wall = time.perf_counter() - wall0
        ap, sim = fl.logs["autopilot"], fl.logs["sim"]
        out = {"scenario": fl.sim.scenario.name, "controller": fl.autopilot.controller_name, "seed": seed,
               "feedback": feedback, "sim_time_s": fl.sim.t_s, "wall_time_s": wall,
               "real_time_factor": fl.sim.t_s / wall if wall > 0 else None}
        out.update(analysis.summarize(ap, sim))
        if skip_s > 0.0:
            sk = analysis.summarize(ap, sim, skip_s)
            out["skip"] = {"skip_s": skip_s, **{k: sk[k] for k in ("rms_position_error_m", "max_position_error_m",
                                                                  "phases")}}
    out["crashed"] = fl.sim.crashed
    reached = sorted({int(e.fields["seq"]) for e in fl.events if e.kind == EventKind.ITEM_REACHED})
    out["ground_station"] = {**fl.setup, "mission_items": fl.setup["uploaded"]["mission"], "reached": reached,
                             "landed": any(e.kind == EventKind.LANDED for e in fl.events) and not fl.autopilot.status.armed}
    out["mission_completed"] = analysis.mission_completed([e.as_dict() for e in fl.events],
                                                          fl.setup.get("uploaded", {}).get("mission", 0))
    out["outcome"] = fl.outcome
    return out
