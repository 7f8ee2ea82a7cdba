"""One simulated flight, frame by frame, without I/O: plant, rotors, wind, sensors, plant changes.

``Simulation.advance(left, right)`` holds the two rotor commands (fractions of T_max) over one
frame, integrates ``physics_rate_hz / frame_rate_hz`` RK4 steps (the rotor arm checked against the
scenario's solid obstacles after each, when it has any), applies the plant changes whose
time has come, steps the wind and samples the sensors at the new frame time. Time is counted in
whole microseconds so that frames, plant changes and the HIL timestamps agree exactly.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from tandem_common.sections import home_frame
from tandem_common.quickinit import quick_init

from . import plant
from .plant_changes import PlantChanges
from .scenario import Scenario
from .sensors import BaroSample, GpsFix, ImuSample, SensorParams, Sensors
from .wind import Wind


@quick_init
@dataclass(frozen=True)
class Frame:
    t_us: int
    state: tuple           # plant.STATE_NAMES
    f_body: tuple          # true specific force, body FRD (x, z), m/s^2
    F_W_N: float
    M_W_Nm: float
    imu: ImuSample
    baro: BaroSample | None
    gps: GpsFix | None


class Simulation:
    def __init__(self, scenario: Scenario, seed: int):
        v = scenario.values
        sim = v["simulation"]
        self.scenario = scenario
        self.seed = seed
        self.frame_rate_hz = sim["frame_rate_hz"]
        self.frame_us = 1_000_000 // self.frame_rate_hz
        self.substeps = sim["physics_rate_hz"] // self.frame_rate_hz
        self.h_s = 1.0 / sim["physics_rate_hz"]
        self.ground = sim["ground"]
        self.crash_speed_mps = sim["crash_speed_mps"]
        duration = v["scenario"]["duration_s"]
        self.end_us = int(round(duration * 1e6)) if duration > 0 else None
        self.home = home_frame(scenario)
        wind_ss, sensor_ss = np.random.SeedSequence(seed).spawn(2)
        w = v["wind"]
        self._steady = (w["steady_x_mps"], w["steady_z_mps"])
        self.params = plant.PlantParams(**v["plant"])
        self._d = plant.derive(self.params, *self._steady)
        self.wind = Wind(np.random.default_rng(wind_ss), self.frame_us * 1e-6, w["intensity"],
                         w["force_filters"], w["moment_filters"])
        self.sensors = Sensors(SensorParams(**v["sensors"]), self.home, self.frame_rate_hz, sensor_ss)
        self.changes = PlantChanges(scenario.plant_changes)
        self.obstacles = scenario.obstacles
        self._struck: set[int] = set()  # obstacles the arm has touched (each is one crash event)
        self._clear = True              # the arm touches no obstacle (see plant.step_frame_among)
        self.events: list[dict] = []
        self.t_us = 0
        ini = v["initial"]
        z0 = ini["z_m"]
        hover = self.params.hover_thrust_per_rotor_N() if z0 > 0.0 else 0.0
        T_L = hover if ini["T_L_N"] < 0.0 else ini["T_L_N"]
        T_R = T_L if ini["T_R_N"] < 0.0 else ini["T_R_N"]
        self.state = (ini["x_m"], z0, ini["th_rad"], ini["xd_mps"], ini["zd_mps"], ini["thd_radps"], T_L, T_R)
        if self.ground and z0 <= 0.0:
            self.state, _ = plant.ground_contact(self.state)
        if self.obstacles and self.obstacles.arm_contact(*self.state[:3], self._d.half_l) is not None:
            self._clear = False         # started inside an obstacle: a crash at the first frame, free to leave
        self._apply_changes()
        self._wind_next = self.wind.next_frame
        self._FM = self._wind_next()    # the wind force and moment held over the frame that begins
        self._sample_sensors = self.sensors.sample
        self.frame = self._sample()

    @property
    def t_s(self) -> float:
        return self.t_us / 1e6

    @property
    def finished(self) -> bool:
        return self.end_us is not None and self.t_us >= self.end_us

    @property
    def crashed(self) -> bool:
        return any(e["event"] == "crash" for e in self.events)

    def _apply_changes(self) -> bool:
        """The plant changes whose time has come (True when one was applied)."""
        new = self.changes.due(self.t_us, self.params)
        if new is None:
            return False
        self.params = new
        self._d = plant.derive(new, *self._steady)
        if self.obstacles:          # a longer arm may now touch: the obstacle does not hold it there
            self._clear = self.obstacles.arm_contact(*self.state[:3], self._d.half_l) is None
        self.events.append({"event": "plant_change", "t_s": self.t_s, **self.changes.applied[-1][1],
                            "I_yy_kgm2": new.I_yy_kgm2})
        return True

    def _sample(self) -> Frame:
        """The frame at the present time (``advance`` makes its own the same way)."""
        s = self.state
        F_W, M_W = self._FM
        f_body = plant.specific_force_body(s, F_W, self._d)
        imu, baro, gps = self._sample_sensors(self.t_us, s[0], s[1], s[3], s[4], f_body[0], f_body[1], s[5])
        return Frame(self.t_us, s, f_body, F_W, M_W, imu, baro, gps)

    def advance(self, left: float, right: float) -> Frame:
        """Hold rotor commands (fractions of T_max, already cleaned) for one frame; the next frame.

        The wind of the next frame is drawn first (its own stream: the order among the streams
        does not matter), so that among no obstacles one compiled call (``plant.frame_sensed``)
        takes the frame's steps and gives the specific force at the new state under the next
        frame's wind; a plant change at the new time makes it again with the new constants."""
        d = self._d
        s = self.state
        airborne = s[1] > 0.0
        F_W, M_W = self._FM
        self._FM = FM = self._wind_next()
        if self.obstacles:
            args = (s, plant.commanded_thrust_N(left, d), plant.commanded_thrust_N(right, d),
                    F_W, M_W, d, self.h_s, self.substeps, self.ground)
            self.state, impact, contact, self._clear = plant.step_frame_among(*args, self.obstacles, self._clear)
            f_body = None
        else:
            self.state, impact, fx, fz = plant._frame_sensed(s, left, right, F_W, M_W, FM[0], d.packed, self.h_s,
                                                             self.substeps, self.ground)
            f_body = (fx, fz)
            contact = None
        self.t_us = t_us = self.t_us + self.frame_us
        if airborne and impact > 0.0:
            kind = "crash" if impact > self.crash_speed_mps else "touchdown"
            self.events.append({"event": kind, "t_s": self.t_s, "speed_mps": impact})
        if contact is not None and contact[0] not in self._struck:   # any touch of a solid obstacle is a
            self._struck.add(contact[0])                                 # crash: the first one is reported
            self.events.append({"event": "crash", "t_s": self.t_s, "speed_mps": contact[1],
                                "obstacle": self.obstacles.names[contact[0]]})
        if t_us >= self.changes.next_us and self._apply_changes():   # (due's own test, asked first)
            f_body = None           # the new state's specific force with the new constants
        s = self.state
        F_W, M_W = FM
        if f_body is None:
            f_body = plant.specific_force_body(s, F_W, self._d)
        imu, baro, gps = self._sample_sensors(t_us, s[0], s[1], s[3], s[4], f_body[0], f_body[1], s[5])
        self.frame = frame = Frame(t_us, s, f_body, F_W, M_W, imu, baro, gps)
        return frame
