"""One autopilot tick without I/O: estimate, command, control, mix.

``Autopilot.tick(frame, commands)`` takes one ``SensorFrame`` (decoded by the HIL link) and the
commands accepted since the last tick, and returns a ``TickResult``: the two rotor commands as
fractions of T_max (``TickOutput``), the ``VehicleStatus`` after the tick, and the events of this
tick. Its clock is the frame's ``time_usec``; nothing here reads the wall clock. The types are in
``messages.py``; the links and the log get a ``VehicleHandle`` (check and submit commands, the
latest status, the parameter store), never the core.

The adaptive loops' estimates of a tick reach the commander at the next one, as a
``messages.PlantEstimate`` (the mission planner replans with them, ``PLN_REPLAN_EST``), and the
status after the tick (``VehicleStatus.estimate``: the ground stations' ``NAMED_VALUE_FLOAT``;
None before the first control tick, for a law without estimates, and after a change of law until
the new one has run).

Truth (``HIL_STATE_QUATERNION``) reaches the controller only with ``feedback="truth"``, the
paper's own setting; by default the controller flies on the EKF's estimate.

The loop is never poisoned: a non-finite estimate or controller output is caught here, counted,
reported as an event, and answered with the fallback (``control/fallback.py``: hold the pitch
level from the gyro and the estimate, descend at the landing speed; zero thrust on the ground),
and the controller state is kept. A controller fault in flight is a failsafe: LAND.

GPS lost in flight (no 3D fix for ``GPS_LOSS_S``): a failsafe that holds where the estimate is
(the EKF dead-reckons on the IMU and the barometer) and lands after ``COM_GPSL_LAND_T``. When
fixes come back the hold (or the landing) is anchored again where the corrected estimate puts the
vehicle, so the correction does not make it jump back. When the fixes move the estimate by more
than ``GPS_JUMP_M`` in one tick (the first fix back after a drifted outage resets it to GPS at
once; so does a run of rejected fixes), a reference left where it was asks for a jump back, and
one anchored at rest for a stop in one step: the mode's reference is re-planned from where the
estimate now is, with its velocity, and its goal stays (``Commander.rejoin``, per mode: a hold
brakes and comes back, a take-off, a return or a mission leg blends back onto its way, a landing
brakes and lands where that stops; PX4 sets its trajectory's state to the estimate after a
reset). One path for both, ``_position_moved``: a ``failsafe`` event, trigger ``gps_regained``
(the fixes back) or ``position_jump``, action ``rejoin`` (``nothing`` in a mode whose reference is
not the autopilot's: REFERENCE, OFFBOARD), with ``jump_m`` and the mode.

A geofence breach in flight (the estimate outside the fence's inclusion shape or inside one of its
exclusion shapes, checked every ``FENCE_CHECK_S``) is announced once per breach and answered as
``COM_FENCE_ACT`` says (announce only, hold, return, land).

On the ground (estimate below ``GROUND_Z_M`` in take-off or landing) the pitch law does not
adapt: the skids hold the pitch, and an inner loop adapting to that learns nonsense. In take-off
the outer law keeps adapting: that is how the paper's controller, started at half its
parameters, finds the thrust to lift off. After a touch-down in LAND it stops too: the ground
carries the weight, and the estimates the flight learned are kept for the next take-off. The same
holds on the ground whenever the reference is under it (a mission waiting on the skids for its
first leg): learning the ground's reaction there drove ``a_hat_out1`` to its floor.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

from . import params as P
from .commander.commander import HOLD, LAND, LANDED, RTL, STANDBY, TAKEOFF, Commander, StartPlan
from tandem_common.modes import MISSION
from .control.fallback import fallback_thrusts
from .control.interface import VehicleState
from .control import registry
from .estimation.ekf import EkfParams, PlanarEkf
from .messages import (Arm, Command, Event, EventKind, LandedState, PlantEstimate, SensorFrame, TickOutput, TickResult,
                       Verdict, VehicleStatus)


GROUND_Z_M = 0.15   # below this, in take-off, mission or landing, the vehicle counts as on the ground
GPS_LOSS_S = 1.0    # no 3D fix for this long (simulated time): GPS lost
FENCE_CHECK_S = 0.1  # how often the geofence breach is checked (simulated time)
GPS_JUMP_M = 1.0    # the fixes of one tick moved the estimate further than this: a jump (re-plan the reference)
_GOAL = {MISSION: "leg's goal", TAKEOFF: "take-off's goal", RTL: "return's goal"}   # (for the events' text)


def ekf_params(store: P.ParamStore) -> EkfParams:
    return EkfParams(
        gravity_mps2=store["VEH_GRAVITY"],
        gyro_noise_density_radps_rthz=store["EKF_GYR_NOISE"],
        gyro_bias_rw_radps2_rthz=store["EKF_GYR_BIAS_RW"],
        accel_noise_density_mps2_rthz=store["EKF_ACC_NOISE"],
        accel_bias_rw_mps3_rthz=store["EKF_ACC_BIAS_RW"],
        gps_pos_sigma_m=store["EKF_GPS_P_NOISE"],
        gps_vel_sigma_mps=store["EKF_GPS_V_NOISE"],
        baro_sigma_m=store["EKF_BARO_NOISE"],
        gate_probability=store["EKF_GATE_PROB"],
        delay_compensation=bool(store["EKF_DELAY_COMP"]),
    )


def controller_params(name: str, ctl, store: P.ParamStore):
    """The controller's parameter object from the registry (``control/registry.py`` maps them)."""
    return registry.controller_params(name, ctl, store)


MAX_CONTROL_DT_S = 0.05   # the control laws' longest step (the EKF clamps its IMU step the same)


def _finite_state(vs: VehicleState) -> bool:
    """Every component of ``vs`` finite: their sum is finite only if each is (a NaN or an infinity
    carries into the sum), so one ``isfinite`` answers for a good state; a sum that overflows to
    infinity from finite parts is told apart by the check of each."""
    if math.isfinite(vs.x_m + vs.z_m + vs.th_rad + vs.xd_mps + vs.zd_mps + vs.thd_radps):
        return True
    return all(map(math.isfinite, (vs.x_m, vs.z_m, vs.th_rad, vs.xd_mps, vs.zd_mps, vs.thd_radps)))


@dataclass
class Autopilot:
    store: P.ParamStore
    plan: StartPlan = field(default_factory=StartPlan)
    reference: object | None = None
    feedback: str = "estimate"
    initial_state: tuple | None = None      # (x, z, th, xd, zd) if the flight starts in the air
    home: object | None = None              # the flight plane (tandem_common.geo.PlaneFrame) for missions
    faults: int = 0

    def __post_init__(self):
        self._configure_controller(initial=True)
        self.ekf = PlanarEkf(ekf_params(self.store))
        self._ekf_seeded = False
        self._down_in_land = False   # latched at the first estimate below GROUND_Z_M in LAND
        self._events: list = []                # this tick's events (the commander appends to the same list)
        self.commander = Commander(self.store, self.plan, self.reference, events=self._events, home=self.home)
        self._t_prev_us: int | None = None
        self.last: TickOutput | None = None
        self._waiting: list = []              # accepted commands not carried out yet (no state to act on)
        self._gps = None                      # the last GPS fix received
        self._imu_rejecting = False           # the last IMU sample was rejected
        self._faulting = False                # the last tick faulted (estimate or controller)
        self._fix_t_s: float | None = None    # time of the last 3D fix received
        self._gps_lost_t_s: float | None = None   # when GPS was found lost in flight (the failsafe's start)
        self._gps_landing = False             # the GPS-loss failsafe has started its landing
        self._fence_breached = False
        self._fence_next_t_s = 0.0
        self.sensor_loss: str | None = None   # why the vehicle is not controlling (set by the app), or None
        self._ekf_reset_t_s: float | None = None   # an estimator reset this tick: land (the failsafe)
        self._status: VehicleStatus | None = None     # built when first read after a tick
        self._plant_est: PlantEstimate | None = None  # the adaptive loops' estimates of the last tick (for the planner)
        self._gps_shift_m = 0.0               # how far this tick's fixes moved the position estimate

    def _event(self, t_s: float, kind: EventKind, text: str, **fields) -> None:
        self._events.append(Event(t_s, kind, text, fields))

    @property
    def t_us(self) -> int:
        return self._t_prev_us or 0

    @property
    def status(self) -> VehicleStatus:
        """The status after the latest tick (built on first read)."""
        if self._status is None:
            self._status = self._make_status()
        return self._status

    def _configure_controller(self, initial: bool = False) -> None:
        """(Re)build the controller's parameters from the registry; a new controller type starts
        from its initial state, a gain change keeps the adaptive state. A change of what the
        initial state is built from (``CTL_INIT_SCALE``, the nominal model ``VEH_*``) while
        disarmed starts the controller from the new initial state, as a fresh boot would; while
        armed the state is kept (the parameter protocol refuses those parameters in flight)."""
        name = self.store.controller_name()
        if initial or name != self.controller_name:
            self.controller_name = name
            self.ctl = registry.make_controller(name)
            self.ctl_params = controller_params(name, self.ctl, self.store)
            self.ctl_state = self.ctl.init_state(self.ctl_params)
            self._ctl_est = None          # the status's estimates are the law in use's (none until it runs)
        else:
            old = self.ctl_params
            self.ctl_params = controller_params(name, self.ctl, self.store)
            if not self.commander.armed and self.ctl.init_state(self.ctl_params) != self.ctl.init_state(old):
                self.ctl_state = self.ctl.init_state(self.ctl_params)
        # on the ground the skids hold the pitch: the pitch law must not adapt to that
        # (nor integrate its error or learn a wind: the integral surfaces and w_hat are frozen)
        self.ctl_params_ground = (replace(self.ctl_params, gamma_th=0.0, integrate=False)
                                  if hasattr(self.ctl_params, "gamma_th") else self.ctl_params)
        # after a touch-down the ground carries the weight: the outer law must not learn that either
        # (it drove a_hat_out to its floor while LAND waited for the land detector)
        # and a pitch demand must not lift it off again: the mixer cuts the moment rather than add
        # to the collective (per-rotor clipping raised the sum by what the moment asked for, and
        # the soak saw landings bounce 0.6-1.5 m and one come down at 2.2 m/s)
        self.ctl_params_landed = (replace(self.ctl_params_ground, gamma_x=0.0, gamma_z=0.0, collective_first=True)
                                  if hasattr(self.ctl_params, "gamma_x") else self.ctl_params_ground)
        self._tmax = self.store["VEH_TMAX"]
        self._params_version = self.store.version

    def _estimate(self, f: SensorFrame, t_s: float) -> VehicleState | None:
        ekf = self.ekf
        if not self._ekf_seeded:
            self._ekf_seeded = True
            if self.initial_state is not None:   # the scenario starts the flight in the air
                x0 = list(self.initial_state) + [0.0, 0.0, 0.0]
                ekf.initialise(t_s, x0, ekf.initial_covariance())
        c = ekf.counters
        bad = c.imu_out_of_range + c.imu_nonfinite
        resets = c.nonfinite_resets + c.envelope_resets
        ekf.predict_imu(t_s, f.gyro_y_radps, f.accel_x_mps2, f.accel_z_mps2)
        if c.imu_out_of_range + c.imu_nonfinite != bad:
            if not self._imu_rejecting:     # one report per run of rejected samples
                self._imu_rejecting = True
                self._event(t_s, EventKind.FAULT, f"IMU fault: sample rejected (gyro {f.gyro_y_radps:.3g} rad/s, "
                            f"accel {f.accel_x_mps2:.3g}, {f.accel_z_mps2:.3g} m/s^2)", source="imu")
        else:
            self._imu_rejecting = False
        if f.baro_alt_m is not None:
            ekf.update_baro(t_s, f.baro_alt_m)
        self._gps_shift_m = 0.0
        if f.gps:
            airborne = not self._on_ground()
            before = ekf.x_list() if ekf.initialised else None
            for g in f.gps:
                if g.fix_type >= 3:
                    ekf.update_gps(g.t_us / 1e6, g.x_m, g.z_m, g.xd_mps, g.zd_mps, airborne)
            if before is not None:
                after = ekf.x_list()
                self._gps_shift_m = math.hypot(after[0] - before[0], after[1] - before[1])
        if self.commander.mode == LANDED:
            # landed (the detector's second of ground contact), rotors idle: the pitch from the
            # gravity direction whenever the vehicle is at rest (EKF level_at_rest): the touch-down
            # levelled it within one IMU sample, unseen by the gyro, and a bounce on the skids can
            # tip it again. (Not in LAND's last centimetres: a steady descent looks at rest too.)
            ekf.level_at_rest()
        if c.nonfinite_resets + c.envelope_resets != resets:
            self._estimator_reset(t_s)
        if not ekf.initialised:
            return None
        x, z, th, xd, zd, _, _, _ = ekf.x_list()
        return VehicleState(x, z, th, xd, zd, ekf.pitch_rate_radps)

    def _on_ground(self) -> bool:
        """Whether the vehicle stands on the ground, as the last tick left it (for the EKF):
        disarmed, landed, down in a landing, or under ``GROUND_Z_M`` in a take-off or a mission."""
        cmd = self.commander
        if not cmd.armed or cmd.mode == LANDED or self._down_in_land:
            return True
        vs = self.last.state if self.last is not None else None
        return cmd.mode in (TAKEOFF, MISSION) and vs is not None and vs.z_m < GROUND_Z_M

    def tick(self, f: SensorFrame, commands=()) -> TickResult:
        t_s = f.t_us / 1e6
        if commands:
            self._waiting.extend(commands)
        prev = self.status if self._waiting else None     # what the commands were checked against
        if self.store.version != self._params_version:    # a parameter was set: gains take effect now
            self._configure_controller()
        dt = 0.004 if self._t_prev_us is None else (f.t_us - self._t_prev_us) / 1e6
        dt = min(dt, MAX_CONTROL_DT_S)       # after a gap in the frames the laws integrate one bounded step
        self._t_prev_us = f.t_us
        if f.gps:
            self._gps = f.gps[-1]
            if any(g.fix_type >= 3 for g in f.gps):
                self._fix_t_s = t_s
        est = self._estimate(f, t_s)
        vs = f.truth if self.feedback == "truth" else est
        if vs is not None and not _finite_state(vs):
            self.faults += 1
            faulted = True
            if not self._faulting:          # one report per run of faulting ticks (all counted)
                self._event(t_s, EventKind.FAULT, "non-finite state estimate: fallback", source="estimate")
            vs = None
        else:
            faulted = False
        cmd = self.commander
        if prev is not None and vs is not None:
            for c in self._waiting:
                cmd.carry_out(c, t_s, vs, prev)
            self._waiting.clear()
        if self._ekf_reset_t_s is not None and vs is not None:
            self._ekf_reset_t_s = None
            self._failsafe_land(t_s, vs, f"estimator reset ({self.ekf.last_reset_reason})", "estimator_reset")
        # (_gps_watch has nothing to do while no loss is on and the last fix is recent)
        regained = (vs is not None and self._fix_t_s is not None
                    and (self._gps_lost_t_s is not None or t_s - self._fix_t_s > GPS_LOSS_S)
                    and self._gps_watch(t_s, vs))
        if vs is not None and (regained or self._gps_shift_m > GPS_JUMP_M):
            self._position_moved(t_s, vs, regained)
        if vs is not None and (cmd.fence or self._fence_breached) and t_s >= self._fence_next_t_s:
            self._fence_next_t_s = t_s + FENCE_CHECK_S
            self._fence_watch(t_s, vs)
        ref = cmd.step(t_s, vs.x_m, vs.z_m, vs.zd_mps, self._plant_est) if vs is not None else (
            cmd.step(t_s, 0.0, 0.0, 0.0) if self.initial_state is None else None)
        out = None
        left = right = 0.0
        if cmd.armed and cmd.mode != LANDED:
            if vs is None or ref is None:
                left, right = self._fallback(vs)
            else:
                # (a mission's take-off flies in MISSION: on the ground there, it waits for its leg)
                on_ground = vs.z_m < GROUND_Z_M and cmd.mode in (TAKEOFF, LAND, MISSION)
                # in LAND, once down, stay down: the estimate's noise across GROUND_Z_M after the
                # touch-down must not let the laws adapt (or integrate) for a few ticks again
                self._down_in_land = cmd.mode == LAND and (self._down_in_land or on_ground)
                on_ground = on_ground or self._down_in_land
                # on the ground with the reference under it (LAND, a mission waiting on the skids for
                # its first leg) the ground carries the weight: the outer law must not learn that
                # (the wait drove a_hat_out1 to its floor, and the take-off overshot relearning it)
                params = (self.ctl_params if not on_ground else
                          self.ctl_params_landed if cmd.mode == LAND or ref.z_d_m < 0.0 else self.ctl_params_ground)
                out, st = self.ctl.step(self.ctl_state, vs, ref, params, dt)
                if out.fault is not None or not (math.isfinite(out.T_L_d_N) and math.isfinite(out.T_R_d_N)):
                    self.faults += 1
                    why = out.fault or "non-finite output"
                    if not self._faulting:
                        self._event(t_s, EventKind.FAULT, f"controller fault ({why}): fallback", source="controller",
                                    reason=why)
                    faulted = True
                    left, right = self._fallback(vs)
                    if cmd.mode != LAND:
                        self._failsafe_land(t_s, vs, f"controller fault ({why})", "controller_fault")
                else:
                    self.ctl_state = st
                    left, right = out.T_L_d_N / self._tmax, out.T_R_d_N / self._tmax
                    if out.a_hat_out is not None and out.a_hat_in is not None:   # an adaptive law
                        self._plant_est = self._ctl_est = PlantEstimate(out.a_hat_out, out.a_hat_in, out.w_hat)
        self._faulting = faulted
        self.last = TickOutput(min(max(left, 0.0), 1.0), min(max(right, 0.0), 1.0), cmd.armed, ref, vs, out, cmd.mode)
        self._status = None
        if self._events:
            events = tuple(self._events)
            self._events.clear()
        else:
            events = ()
        return TickResult(self.last, events, self._status_getter)

    def set_sensor_loss(self, why: str | None) -> None:
        """The composition root's word that no sensor frame is coming (``why``), or that frames
        are back (None): the status says whether the vehicle is controlling."""
        if why != self.sensor_loss:
            self.sensor_loss = why
            self._status = None

    def _gps_watch(self, t_s: float, vs: VehicleState) -> bool:
        """The GPS-loss failsafe (module docstring). True: the fixes are back at this tick (what
        that does is ``_position_moved``'s)."""
        cmd = self.commander
        lost = t_s - self._fix_t_s > GPS_LOSS_S
        if self._gps_lost_t_s is None:
            if lost and cmd.armed and cmd.mode not in (LAND, LANDED, STANDBY) and vs.z_m > 0.3:
                self._gps_lost_t_s = t_s
                self._gps_landing = False
                land_t = self.store["COM_GPSL_LAND_T"]
                from . import messages as C
                v = cmd.react(C.Hold(), t_s, vs, self.status)
                self._event(t_s, EventKind.FAILSAFE, f"GPS lost: hold on IMU and baro, land in {land_t:g} s"
                            + ("" if v.accepted else f" (hold refused: {v.text})"),
                            trigger="gps_lost", action="hold", accepted=v.accepted)
            return False
        if not lost:
            self._gps_lost_t_s = None
            return True
        if not self._gps_landing and t_s - self._gps_lost_t_s >= self.store["COM_GPSL_LAND_T"]:
            self._gps_landing = True
            self._failsafe_land(t_s, vs, f"GPS lost for {self.store['COM_GPSL_LAND_T']:g} s", "gps_lost")
        return False

    def _position_moved(self, t_s: float, vs: VehicleState, regained: bool) -> None:
        """The one path for what moves the position estimate under the reference: the fixes back
        after a GPS loss (``regained``), or this tick's fixes moving it by more than ``GPS_JUMP_M``
        (a reset after an outage or after a run of rejected fixes). A jump in flight re-plans the
        mode's reference from the new estimate and its velocity (``Commander.rejoin``, per mode;
        not when the controller flies on the truth): a ``failsafe`` event, trigger
        ``gps_regained`` or ``position_jump``, action ``rejoin`` (``nothing`` where the mode has
        no reference of its own to re-plan), with ``jump_m`` and the mode. Fixes back without a
        jump anchor a hold (or a landing) again where the corrected estimate is. Consumes the
        tick's shift."""
        shift, self._gps_shift_m = self._gps_shift_m, 0.0
        cmd = self.commander
        trigger, head = ("gps_regained", "GPS regained: ") if regained else ("position_jump", "")
        if shift > GPS_JUMP_M and self.feedback != "truth" and cmd.armed and vs.z_m > 0.3:
            mode = cmd.mode
            target = cmd.rejoin(t_s, vs.x_m, vs.z_m, vs.xd_mps, vs.zd_mps)
            if target is not None:
                why = (f"landing where the braking stops, at x = {target[0]:.1f} m" if mode == LAND else
                       f"braking, back to the hold at x = {target[0]:.1f} m, z = {target[1]:.1f} m" if mode == HOLD
                       else f"the reference from there, blended back onto the way to the {_GOAL[mode]} at "
                       f"x = {target[0]:.1f} m, z = {target[1]:.1f} m")
                self._event(t_s, EventKind.FAILSAFE, f"{head}position estimate moved {shift:.1f} m in {mode}: {why}",
                            trigger=trigger, action="rejoin", jump_m=round(shift, 3), mode=str(mode))
                return
            if mode not in (HOLD, LAND):      # a mode whose reference is not the autopilot's to re-plan: say so
                self._event(t_s, EventKind.FAILSAFE, f"{head}position estimate moved {shift:.1f} m in {mode}: "
                            "reference kept", trigger=trigger, action="nothing", jump_m=round(shift, 3),
                            mode=str(mode))
                return
        if not regained:
            return
        self._event(t_s, EventKind.FAILSAFE, "GPS regained", trigger="gps_regained", action="nothing")
        if cmd.armed and cmd.mode == HOLD:        # anchored again where the vehicle now is
            cmd.hold(t_s, vs.x_m, vs.z_m)
        elif cmd.armed and cmd.mode == LAND:
            cmd.land(t_s, vs.x_m, vs.z_m)

    def _fence_watch(self, t_s: float, vs: VehicleState) -> None:
        """The geofence-breach failsafe (module docstring)."""
        from .commander.commander import fence_breach
        cmd = self.commander
        why = fence_breach(cmd, vs.x_m, vs.z_m) if cmd.armed and vs.z_m > 0.3 else None
        if why is None:
            if self._fence_breached:
                self._fence_breached = False
                self._status = None
                self._event(t_s, EventKind.FAILSAFE, "back inside the geofence", trigger="fence_cleared",
                            action="nothing")
            return
        if self._fence_breached:
            return
        self._fence_breached = True
        self._status = None
        act = int(self.store["COM_FENCE_ACT"])
        what = ("nothing", "hold", "rtl", "land")[act]
        text = f"geofence breach: {why}"
        if act:
            from . import messages as C
            v = cmd.react((None, C.Hold, C.Rtl, C.Land)[act](), t_s, vs, self.status)
            text += f": {what}" + ("" if v.accepted else f" refused ({v.text})")
        self._event(t_s, EventKind.FAILSAFE, text, trigger="fence_breach", action=what)

    def _estimator_reset(self, t_s: float) -> None:
        self._ekf_reset_t_s = t_s
        if self.feedback == "truth":      # the controller does not fly on the estimate: say so only
            self._ekf_reset_t_s = None
            self._event(t_s, EventKind.FAILSAFE, f"estimator reset ({self.ekf.last_reset_reason})",
                        trigger="estimator_reset", action="nothing")

    def _failsafe_land(self, t_s: float, vs: VehicleState, why: str, trigger: str) -> None:
        """A failsafe that lands: LAND where the vehicle is if it flies (and is not landing already)."""
        cmd = self.commander
        if cmd.armed and cmd.mode not in (LAND, LANDED, STANDBY):
            from . import messages as C
            v = cmd.react(C.Land(), t_s, vs, self.status)
            self._event(t_s, EventKind.FAILSAFE, f"{why}: land" + ("" if v.accepted else f" refused ({v.text})"),
                        trigger=trigger, action="land", accepted=v.accepted)
        else:
            self._event(t_s, EventKind.FAILSAFE, why, trigger=trigger, action="nothing")

    def _status_getter(self) -> VehicleStatus:
        return self.status

    def _make_status(self) -> VehicleStatus:
        c, last = self.commander, self.last
        vs = last.state if last is not None else None
        armed, mode = c.armed, c.mode
        airborne = armed and vs is not None and vs.z_m > 0.3
        landed = (LandedState.ON_GROUND if not armed or mode == LANDED or not airborne and mode != TAKEOFF
                  else LandedState.TAKEOFF if mode == TAKEOFF
                  else LandedState.LANDING if mode == LAND else LandedState.IN_AIR)
        health = self.ekf.health()
        tasked = armed and mode not in (STANDBY, LANDED) or any(w.tasks for w in self._waiting)
        return VehicleStatus(
            self.t_us, mode, armed, airborne, landed, last is not None, vs,
            last.reference if last is not None else None,
            last.left if last is not None else 0.0, last.right if last is not None else 0.0,
            c.mission_index, len(c.mission), c.mission_state, len(c.reached), health,
            self._pre_arm_failure(health), self._gps, self.faults, self.controller_name, tasked,
            self.sensor_loss is None, self._fence_breached, self._ctl_est)

    # -- ground-station requests ----------------------------------------------------------------
    def pre_arm_failure(self) -> str | None:
        """Why the vehicle may not arm now, or None (``status.pre_arm_failure`` without building
        the whole status: the composition root asks after every tick until the vehicle is ready)."""
        if self._status is not None:
            return self._status.pre_arm_failure
        return self._pre_arm_failure(self.ekf.health())

    def _pre_arm_failure(self, h) -> str | None:
        """Why the vehicle may not arm now, or None."""
        if self.last is None:
            return "no sensor data yet (waiting for the simulator)"
        if not self.store["COM_ARM_EKF"]:
            return None
        if not h.initialised:
            return "estimator not initialised (no GPS fix yet)"
        if not h.converged:
            return f"estimator not converged (position sigma {h.pos_sigma_m:.2f} m, pitch sigma {h.pitch_sigma_rad:.3f} rad)"
        if not h.gps_fresh:
            return "no recent GPS"
        if not h.baro_fresh:
            return "no recent barometer"
        return None

    def check(self, command: Command, pending=()) -> Verdict:
        """The commander's verdict on a command against the latest status (``pending``: commands
        accepted since the last tick, not carried out yet)."""
        return self.commander.check(command, self.status, [*self._waiting, *pending])

    def apply_now(self, command: Command) -> None:
        """Carry out an accepted ``at_once`` command (data: a list, a setpoint) now."""
        st = self.status
        self.commander.carry_out(command, self.t_us / 1e6, st.state, st)
        self._status = None

    def handle(self) -> "VehicleHandle":
        return VehicleHandle(self)

    def _fallback(self, vs: VehicleState | None) -> tuple[float, float]:
        """The rotor fractions after a fault: level and descending at the landing speed
        (``fallback.py``; without a state, the gyro's rate damped). Its thrust is below hover's
        unless the vehicle is falling, so it never lifts a vehicle off the ground."""
        if vs is None:
            th, thd, xd, zd = 0.0, self.ekf.pitch_rate_radps, 0.0, 0.0
        else:
            th, thd, xd, zd = vs.th_rad, vs.thd_radps, vs.xd_mps, vs.zd_mps
        tl, tr = fallback_thrusts(th, thd, xd, zd, registry.plant_model(self.store), self.store["NAV_LAND_SPEED"],
                                  self._tmax)
        return tl / self._tmax, tr / self._tmax


class VehicleHandle:
    """What a link (and the composition root) holds of the vehicle: check and submit commands,
    the latest status, the parameter store (the parameter protocol sets it directly)."""

    def __init__(self, ap: Autopilot):
        self._ap = ap
        self.params = ap.store
        self._queue: list = []
        self.refused = 0            # arms and tasking commands refused so far (COM_RDY_HOLD_S stops waiting)

    @property
    def status(self) -> VehicleStatus:
        return self._ap.status

    def check(self, command: Command) -> Verdict:
        return self._ap.check(command, self._queue)

    def submit(self, command: Command) -> Verdict:
        """Check a command; if it is accepted, it is carried out at the next tick (``at_once``: now)."""
        v = self._ap.check(command, self._queue)
        if not v.accepted and (command.tasks or isinstance(command, Arm)):
            self.refused += 1
        if v.accepted and v.act:
            if command.at_once:
                self._ap.apply_now(command)
            else:
                self._queue.append(command)
        return v

    def take(self) -> list | tuple:
        """The commands accepted since the last call (for the next tick)."""
        if not self._queue:
            return ()
        q, self._queue = self._queue, []
        return q

    def tasked(self) -> bool:
        """Armed (or about to be) and given something to do: a flying mode, or a command for one."""
        return self._ap.status.tasked or any(c.tasks for c in self._queue)
