"""The controllers by name: one table from name to (controller class, the registry parameters that
set its parameter dataclass).

``CONTROLLERS[name]`` is an ``Entry``: ``cls(*args)`` builds the controller, ``params`` maps each
registry parameter (``autopilot/params.py``) to a field of the controller's parameter dataclass,
with its conversion (``bool`` for a 0/1 switch, ``math.radians`` for a value declared in degrees)
and, for a field that is a tuple, the index it sets.  ``VEHICLE`` and ``PLANT`` map the ``VEH_*``
parameters to the ``vehicle`` (geometry and limits) and ``plant`` (nominal model) fields that a
parameter dataclass has.

Adding a gain: one line in ``params.py`` (name, default, range, unit, doc) and one here.
``tests/test_registry.py`` checks that every controller parameter of the registry is mapped to
an existing field and every mapped name is declared.

``make_controller(name)`` builds a controller, ``controller_params(name, ctl, store)`` its
parameter object from a ``params.ParamStore`` (the autopilot rebuilds it whenever a parameter is
set, so a change takes effect at the next tick).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields, replace
from typing import Callable, Dict, Mapping, Optional, Tuple, Union

from .interface import Controller, PlantModel, VehicleConstants
from .lqr import LQRController
from .pid import PIDController
from .sliding import SlidingController


@dataclass(frozen=True)
class Field:
    """Where a registry parameter goes: ``field`` (``[index]`` of a tuple field), ``convert``ed."""

    field: str
    convert: Callable[[float], object] = float
    index: Optional[int] = None


def _f(field: str, convert: Callable[[float], object] = float, index: Optional[int] = None) -> Field:
    return Field(field, convert, index)


ParamMap = Mapping[str, Union[str, Field]]   # registry name -> field name or Field


@dataclass(frozen=True)
class Entry:
    """``cls(*args)`` is the controller; ``params`` sets its parameter dataclass."""

    cls: type
    args: Tuple
    params: ParamMap


# the vehicle as the autopilot knows it: VehicleConstants (exact) and PlantModel (nominal)
VEHICLE: Dict[str, str] = {"VEH_ARM_L": "l_m", "VEH_TMAX": "T_max_N", "VEH_GRAVITY": "g_mps2"}
PLANT: Dict[str, str] = {
    "VEH_MASS": "m_kg", "VEH_PAY_MASS": "m_p_kg", "VEH_PAY_ARM": "l_p_m", "VEH_CT": "c_t",
    "VEH_CD": "c_d_kgpm", "VEH_ARM_L": "l_m", "VEH_GRAVITY": "g_mps2",
}

# the paper's sliding controller and its appendix variants (sliding.SlidingParams)
SLIDING: ParamMap = {
    "CTL_PHI_X": "Phi_x",
    "CTL_PHI_Z": "Phi_z",
    "CTL_PHI_TH": "Phi_th",
    "CTL_LAM_X": "lam_x",
    "CTL_LAM_Z": "lam_z",
    "CTL_LAM_TH": "lam_th",
    "CTL_K_X": "k_x",
    "CTL_K_Z": "k_z",
    "CTL_K_TH": "k_th",
    "CTL_GAM_X": "gamma_x",
    "CTL_GAM_Z": "gamma_z",
    "CTL_GAM_TH": "gamma_th",
    "CTL_INIT_SCALE": "init_scale",
    "CTL_CMD_WN": "cmd_wn_radps",
    "CTL_PROJ": _f("projection", bool),
    "CTL_AOUT1_MIN": _f("a_out_min", index=0),
    "CTL_AOUT2_MIN": _f("a_out_min", index=1),
    "CTL_AOUT1_MAX": _f("a_out_max", index=0),
    "CTL_AOUT2_MAX": _f("a_out_max", index=1),
    "CTL_AIN1_MIN": _f("a_in_min", index=0),
    "CTL_AIN2_MIN": _f("a_in_min", index=1),
    "CTL_AIN1_MAX": _f("a_in_max", index=0),
    "CTL_AIN2_MAX": _f("a_in_max", index=1),
    "CTL_KTH_BAL": _f("k_th_balanced", bool),
    "CTL_AIRMODE": _f("airmode", bool),
    "CTL_U1_MIN": "u1_min",
    "CTL_F_ALIGN": _f("f_align", bool),
    "CTL_AW_ADAPT": _f("aw_adapt", int),
    "CTL_KD_X": "k_D_x",
    "CTL_KD_Z": "k_D_z",
    "CTL_KD_TH": "k_D_th",
    "CTL_INT": _f("integral", bool),
    "CTL_LAMI_X": "lam_I_x",
    "CTL_LAMI_Z": "lam_I_z",
    "CTL_LAMI_TH": "lam_I_th",
    "CTL_EI_MAX_X": "e_int_max_x",
    "CTL_EI_MAX_Z": "e_int_max_z",
    "CTL_EI_MAX_TH": "e_int_max_th",
    "CTL_WIND": _f("wind", bool),
    "CTL_GAM_WX": "gamma_w_x",
    "CTL_GAM_WZ": "gamma_w_z",
    "CTL_GAM_WTH": "gamma_w_th",
    "CTL_WMAX_X": "w_max_x",
    "CTL_WMAX_Z": "w_max_z",
    "CTL_WMAX_TH": "w_max_th",
}

# the PX4-style cascade (pid.PIDParams): PX4's parameter names where PX4 has the gain
PID: ParamMap = {
    "MPC_XY_P": "pos_P_x_1ps",
    "MPC_Z_P": "pos_P_z_1ps",
    "MPC_XY_VEL_MAX": "vel_max_x_mps",
    "MPC_Z_VEL_MAX_UP": "vel_max_up_mps",
    "MPC_Z_VEL_MAX_DN": "vel_max_dn_mps",
    "MPC_XY_VEL_P_ACC": "vel_P_x_1ps",
    "MPC_XY_VEL_I_ACC": "vel_I_x_1ps2",
    "MPC_XY_VEL_D_ACC": "vel_D_x",
    "MPC_Z_VEL_P_ACC": "vel_P_z_1ps",
    "MPC_Z_VEL_I_ACC": "vel_I_z_1ps2",
    "MPC_Z_VEL_D_ACC": "vel_D_z",
    "PID_VINT_MAX_X": "vel_int_max_x_mps2",
    "PID_VINT_MAX_Z": "vel_int_max_z_mps2",
    "MPC_VELD_LP": "vel_deriv_cutoff_hz",
    "MPC_TILTMAX_AIR": _f("tilt_max_rad", math.radians),
    "MPC_THR_MIN": "thr_min_frac",
    "MPC_THR_MAX": "thr_max_frac",
    "MPC_THR_XY_MARG": "thr_xy_margin_frac",
    "PID_HTE_EN": _f("hte_enabled", bool),
    "PID_HTE_TAU": "hte_tau_s",
    "PID_HTE_RESID": "hte_resid_max_mps2",
    "PID_HTE_MIN": "hte_min_frac",
    "PID_HTE_MAX": "hte_max_frac",
    "PID_HTE_MIN_ALT": "hte_min_alt_m",
    "MC_PITCH_P": "att_P_pitch_1ps",
    "MC_PITCHRATE_MAX": _f("rate_max_radps", math.radians),
    "MC_PITCHRATE_P": "rate_P",
    "MC_PITCHRATE_I": "rate_I",
    "MC_PITCHRATE_D": "rate_D",
    "MC_PITCHRATE_FF": "rate_FF",
    "MC_PR_INT_LIM": "rate_int_lim",
    "IMU_DGYRO_CUTOFF": "rate_deriv_cutoff_hz",
    "PID_TORQUE_SCL": "torque_scale_Nm",
    "MC_AIRMODE": _f("airmode", bool),
}

# the hover LQR (lqr.LQRParams): Bryson deviations and limits
LQR: ParamMap = {
    "LQR_DEV_X": "dev_x_m",
    "LQR_DEV_Z": "dev_z_m",
    "LQR_DEV_TH": "dev_th_rad",
    "LQR_DEV_XD": "dev_xd_mps",
    "LQR_DEV_ZD": "dev_zd_mps",
    "LQR_DEV_THD": "dev_thd_radps",
    "LQR_DEV_IX": "dev_ix_m_s",
    "LQR_DEV_IZ": "dev_iz_m_s",
    "LQR_DEV_F": "dev_F_N",
    "LQR_DEV_M": "dev_M_Nm",
    "LQR_POS_ERR_MAX": "pos_err_max_m",
    "LQR_INT_MAX": "int_max_m_s",
    "LQR_INT_VBAND": "int_vel_band_mps",
    "LQR_TILT_MAX": _f("tilt_max_rad", math.radians),
    "LQR_AIRMODE": _f("airmode", bool),
}

CONTROLLERS: Dict[str, Entry] = {
    "full": Entry(SlidingController, ("full",), SLIDING),
    "nonadaptive": Entry(SlidingController, ("nonadaptive",), SLIDING),
    "linear": Entry(SlidingController, ("linear",), SLIDING),
    "pid": Entry(PIDController, (), PID),
    "lqr": Entry(LQRController, (), LQR),
}


def field_of(spec: Union[str, Field]) -> Field:
    return spec if isinstance(spec, Field) else Field(spec)


def available_controllers() -> Tuple[str, ...]:
    return tuple(CONTROLLERS)


def entry(name: str) -> Entry:
    """The table's entry; ``KeyError`` listing the known names otherwise."""
    try:
        return CONTROLLERS[name]
    except KeyError:
        raise KeyError(f"unknown controller {name!r}; available: {', '.join(CONTROLLERS)}") from None


def make_controller(name: str) -> Controller:
    """The controller registered as ``name``; ``KeyError`` listing the known names otherwise."""
    e = entry(name)
    return e.cls(*e.args)


def vehicle_constants(store) -> VehicleConstants:
    return VehicleConstants(**{f: store[n] for n, f in VEHICLE.items()})


def plant_model(store) -> PlantModel:
    """The nominal model from the ``VEH_*`` parameters."""
    return PlantModel(**{f: store[n] for n, f in PLANT.items()})


def controller_params(name: str, ctl, store):
    """``ctl``'s parameter object from the registry ``store`` (a ``ParamStore`` or any mapping
    from name to value): its defaults, then ``vehicle``, ``plant`` and every mapped parameter."""
    base = ctl.default_params()
    names = {f.name for f in fields(base)}
    changes = {}
    if "vehicle" in names:
        changes["vehicle"] = vehicle_constants(store)
    if "plant" in names:
        changes["plant"] = plant_model(store)
    tuples: Dict[str, list] = {}
    for pname, spec in entry(name).params.items():
        f = field_of(spec)
        v = f.convert(store[pname])
        if f.index is None:
            changes[f.field] = v
        else:
            tuples.setdefault(f.field, list(getattr(base, f.field)))[f.index] = v
    for k, v in tuples.items():
        changes[k] = tuple(v)
    return replace(base, **changes)
