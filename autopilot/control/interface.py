"""Shared types of every controller in ``autopilot.control`` (adaptive laws and baselines).

Frames and signs follow ``docs/conventions.md``:

* world ``x`` forward (north), ``z`` UP (MAVLink NED down = ``-z``), ``g = 9.81 m/s^2``;
* ``th`` is pitch, positive nose-up; the plant reads
  ``(m+m_p) xdd = -F sin(th) - c_d |xd| xd`` so nose-down (th < 0) accelerates forward;
* rotor L sits at ``+x`` (front), rotor R at ``-x`` (rear); ``M = (T_L - T_R) l/2`` is positive
  nose-up.

Every controller is a pure core: ``step(state, vs, ref, params, dt_s) -> (ControlOutput, state)``.
``state`` and ``params`` are immutable (frozen dataclasses / tuples) and are never mutated; the
caller keeps the returned state for the next tick.  ``step`` must never raise on bad numbers and
must never emit NaN/inf: on a non-finite input or result it returns a safe output with ``fault``
set and leaves the state as it was.

Thrusts in ``ControlOutput`` are *desired* rotor thrusts in newtons, before the (unknown) thrust
coefficient ``c_t`` of the actuators, clamped to ``[0, T_max_N]`` (``saturated`` says whether the
clamp acted).

A controller is obtained by name from ``autopilot.control.variants.make_controller(name)``
('full', 'nonadaptive', 'linear', and the baselines 'pid', 'lqr').  Internals that do not apply to
a controller (e.g. ``s`` for a PID) are left at NaN (floats) or ``None`` (tuples).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Optional, Protocol, Tuple, runtime_checkable

from tandem_common.quickinit import quick_init

NAN = float("nan")

__all__ = [
    "NAN",
    "Reference",
    "VehicleState",
    "VehicleConstants",
    "PlantModel",
    "ControlOutput",
    "Controller",
    "hover_reference",
    "safe_output",
]


@quick_init
@dataclass(frozen=True, slots=True)
class Reference:
    """Desired trajectory sample at this tick (SI units, ``z`` up)."""

    x_d_m: float
    xd_d_mps: float
    xdd_d_mps2: float
    z_d_m: float
    zd_d_mps: float
    zdd_d_mps2: float
    xddd_d_mps3: float = 0.0  # jerk, optional (0 when the source does not provide it)
    zddd_d_mps3: float = 0.0


def hover_reference(x_m: float, z_m: float) -> Reference:
    """A reference that holds the point ``(x_m, z_m)`` at rest."""
    return Reference(x_m, 0.0, 0.0, z_m, 0.0, 0.0)


@quick_init
@dataclass(frozen=True, slots=True)
class VehicleState:
    """What the estimator (or truth, in tests) gives the controller. ``z`` up, pitch nose-up."""

    x_m: float
    z_m: float
    th_rad: float
    xd_mps: float
    zd_mps: float
    thd_radps: float


@dataclass(frozen=True, slots=True)
class VehicleConstants:
    """Geometry and limits the controller may know exactly (Table III)."""

    l_m: float = 0.5  # rotor-to-rotor distance; each rotor at +-l/2 from the centre
    T_max_N: float = 80.0  # per-rotor thrust limit
    g_mps2: float = 9.81


@dataclass(frozen=True, slots=True)
class PlantModel:
    """Physical parameters of the vehicle + payload (Table III, t < 150 s by default).

    For the adaptive laws these are only the *true* values used to build initial estimates
    (0.5 x true) and the 'nonadaptive' variant; baselines may use them as their nominal model.
    """

    m_kg: float = 3.0
    m_p_kg: float = 2.0
    l_p_m: float = 0.4
    c_t: float = 1.0
    c_d_kgpm: float = 1.57
    l_m: float = 0.5
    g_mps2: float = 9.81

    @property
    def I_yy_kgm2(self) -> float:
        """``m l^2/8 + m_p l_p^2`` (0.414 kg m^2 with the defaults)."""
        return self.m_kg * self.l_m * self.l_m / 8.0 + self.m_p_kg * self.l_p_m * self.l_p_m

    @property
    def a_out(self) -> Tuple[float, float]:
        """True outer-loop parameters ``[(m+m_p)/c_t, c_d/c_t]``."""
        return ((self.m_kg + self.m_p_kg) / self.c_t, self.c_d_kgpm / self.c_t)

    @property
    def a_in(self) -> Tuple[float, float]:
        """True inner-loop parameters ``[I_yy/c_t, -m_p l_p g/c_t]``."""
        return (self.I_yy_kgm2 / self.c_t, -self.m_p_kg * self.l_p_m * self.g_mps2 / self.c_t)


@quick_init
@dataclass(frozen=True, slots=True)
class ControlOutput:
    """One tick of controller output, plus the internals the flight log records."""

    T_L_d_N: float  # front rotor, desired thrust (before c_t), clamped to [0, T_max]
    T_R_d_N: float  # rear rotor
    F_T_d_N: float  # desired total thrust (before the clamp)
    M_T_d_Nm: float  # desired pitching moment, positive nose-up (before the clamp)
    th_d_rad: float  # desired pitch the inner loop tracks (after the command filter, if any)
    thd_d_radps: float
    thdd_d_radps2: float
    s: Tuple[float, float, float] = (NAN, NAN, NAN)  # (s_x, s_z, s_th)
    s_delta: Tuple[float, float, float] = (NAN, NAN, NAN)  # dead-zone sliding variables
    a_hat_out: Optional[Tuple[float, ...]] = None
    a_hat_in: Optional[Tuple[float, ...]] = None
    u1: float = NAN  # outer-loop virtual input, z row (vertical force / c_t)
    u2: float = NAN  # outer-loop virtual input, x row
    saturated: bool = False  # True when a rotor command was clamped to 0 or T_max
    fault: Optional[str] = None  # None when healthy; a short reason when a safe output was used
    th_d_cmd_rad: float = NAN  # raw outer-loop th_d before any command filter (NaN if n/a)
    w_hat: Optional[Tuple[float, ...]] = None  # wind estimate (x force, z force, moment) used, if any

    def is_finite(self) -> bool:
        return all(
            math.isfinite(v)
            for v in (self.T_L_d_N, self.T_R_d_N, self.F_T_d_N, self.M_T_d_Nm, self.th_d_rad)
        )


def safe_output(F_N: float, T_max_N: float, reason: str, **internals) -> ControlOutput:
    """Level, ``F_N`` split evenly (nothing if it is not a positive number), zero moment, ``fault``
    set: what every controller answers when an input or a result is not finite."""
    if not (math.isfinite(F_N) and F_N > 0.0):
        F_N = 0.0
    half = min(0.5 * F_N, T_max_N)
    return ControlOutput(half, half, F_N, 0.0, 0.0, 0.0, 0.0, saturated=half >= T_max_N, fault=reason, **internals)


@runtime_checkable
class Controller(Protocol):
    """What every controller provides.  Instances are stateless; all state is in ``state``.

    ``name``            the registry name ('full', 'pid', ...).
    ``default_params()`` an immutable params object with the defaults for this controller.
    ``init_state(params)`` the initial (immutable) controller state.
    ``step(state, vs, ref, params, dt_s)`` -> ``(ControlOutput, new_state)``.
    """

    name: str

    def default_params(self) -> Any: ...

    def init_state(self, params: Any) -> Any: ...

    def step(
        self, state: Any, vs: VehicleState, ref: Reference, params: Any, dt_s: float
    ) -> Tuple[ControlOutput, Any]: ...
