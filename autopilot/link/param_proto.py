"""The MAVLink parameter protocol over the one registry (``params.py``).

``PARAM_REQUEST_LIST`` queues every parameter (sent paced, ``LIST_BATCH`` ``PARAM_VALUE`` s per
service call, about every 5 ms of wall time), ``PARAM_REQUEST_READ`` answers one (by index or name), ``PARAM_SET`` sets one and answers
with the value now in force, also after a refusal (a ``STATUSTEXT`` says why: unknown name, out of
range, read at start-up only, ``CTL_TYPE`` while armed). Names are matched in any case (``mpc_xy_vel_max``
is ``MPC_XY_VEL_MAX``), as MAVProxy does client side, and answered with the registry's spelling.

``PX4_ALIASES``: the few PX4 parameters a PX4 ground station sets by name for the vehicle's
behaviour (MAVSDK's ``set_takeoff_altitude`` is ``MIS_TAKEOFF_ALT``, since the vehicle says
``MAV_AUTOPILOT_PX4``) are read and set as the registry's parameter that does that job, answered
under the name asked for. They are not listed (``PARAM_REQUEST_LIST``): each is one registry entry.
"""
from __future__ import annotations

from .. import params as P
from .mav import mavlink as m

LIST_BATCH = 50      # PARAM_VALUEs of a list sent per service call (150 parameters: three calls, about 10 ms)


def _param_type(p: P.Param) -> int:
    return m.MAV_PARAM_TYPE_REAL32 if p.kind == "float" else m.MAV_PARAM_TYPE_INT32


def _index(name: str) -> int:
    return [p.name for p in P.PARAMS].index(name)


PX4_ALIASES = {"MIS_TAKEOFF_ALT": "NAV_TKO_ALT", "RTL_RETURN_ALT": "NAV_RTL_ALT", "MPC_XY_CRUISE": "NAV_CRUISE_SPEED"}


def _asked(msg) -> str:
    name = msg.param_id if isinstance(msg.param_id, str) else msg.param_id.decode(errors="replace")
    return name.rstrip("\x00")


def _name(msg) -> str:
    """The parameter a message names, in the registry's spelling when one matches in any case
    (a PX4 alias: the registry's parameter it stands for)."""
    name = _asked(msg)
    name = name if name in P.BY_NAME else _UPPER.get(name.upper(), name)
    return PX4_ALIASES.get(name.upper(), name)


def _reply_name(msg, name: str) -> str | None:
    """The name to answer under: the alias asked for, else None (the registry's)."""
    asked = _asked(msg).upper()
    return asked if asked in PX4_ALIASES else None


_UPPER = {name.upper(): name for name in P.BY_NAME}


def _lockout(params, name: str, value: float, sender: int) -> str | None:
    """Why a set would shut its own sender out (MAV_GCS_ENFORCE 1 with another MAV_GCS_SYSID), or None."""
    enforce, gcs = params["MAV_GCS_ENFORCE"], int(params["MAV_GCS_SYSID"])
    if name == "MAV_GCS_ENFORCE":
        enforce = value
    elif name == "MAV_GCS_SYSID":
        gcs = value
    else:
        return None
    if enforce == 1 and gcs != sender:
        return (f"{name} = {value:g} would refuse this ground station's own commands (system id {sender}, "
                f"MAV_GCS_SYSID {gcs:g}): set MAV_GCS_SYSID to {sender} first")
    return None


class ParamProto:
    def __init__(self, gcs, vehicle):
        self.gcs = gcs
        self.vehicle = vehicle             # the VehicleHandle: its params and status
        self.queue: list[int] = []

    def send(self, idx: int, to=None, as_name: str | None = None) -> None:
        p = P.PARAMS[idx]
        self.gcs._send(m.MAVLink_param_value_message((as_name or p.name).encode(), float(self.vehicle.params[p.name]),
                                                     _param_type(p), len(P.PARAMS), idx), to)

    def service(self) -> None:
        for _ in range(min(len(self.queue), LIST_BATCH)):   # paced: LIST_BATCH PARAM_VALUEs per call
            self.send(self.queue.pop(0))

    def on_request_list(self, msg, addr) -> None:
        self.queue = list(range(len(P.PARAMS)))

    def on_request_read(self, msg, addr) -> None:
        idx = msg.param_index
        if idx < 0:
            name = _name(msg)
            if name not in P.BY_NAME:
                self.gcs.statustext(f"PARAM_REQUEST_READ: no parameter {name!r}", "warning")
                return
            idx = _index(name)
            if 0 <= idx < len(P.PARAMS):
                self.send(idx, addr, _reply_name(msg, name))
            return
        if 0 <= idx < len(P.PARAMS):
            self.send(idx, addr)

    def on_refused(self, msg, addr) -> None:
        """A PARAM_SET the link refused for who sent it: the value in force, to the sender."""
        name = _name(msg)
        if name in P.BY_NAME:
            self.send(_index(name), addr, _reply_name(msg, name))

    def on_set(self, msg, addr) -> None:
        stats = self.gcs.stats
        name = _name(msg)
        if name not in P.BY_NAME:
            stats.params_refused += 1
            self.gcs.statustext(f"PARAM_SET refused: no parameter {name!r}", "warning")
            return
        idx = _index(name)
        as_name = _reply_name(msg, name)
        if name in P.BOOT_ONLY:
            stats.params_refused += 1
            self.gcs.statustext(f"PARAM_SET refused: {name} is read at start-up only (give it with --param or in the scenario)",
                                "warning")
            self.send(idx, None, as_name)
            return
        why = P.armed_refusal(name) if self.vehicle.status.armed else None
        if why:
            stats.params_refused += 1
            self.gcs.statustext(f"PARAM_SET refused: {why}", "warning")
            self.send(idx, None, as_name)
            return
        lockout = _lockout(self.vehicle.params, name, msg.param_value, msg.get_srcSystem())
        if lockout:
            stats.params_refused += 1
            self.gcs.statustext(f"PARAM_SET refused: {lockout}", "warning")
            self.send(idx, None, as_name)
            return
        try:
            self.vehicle.params.set(name, msg.param_value)
            stats.params_set += 1
        except P.ParamError as e:
            stats.params_refused += 1
            self.gcs.statustext(f"PARAM_SET refused: {e}", "warning")
        self.send(idx, None, as_name)   # the value now in force, also after a refusal
