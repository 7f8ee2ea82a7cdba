"""The MAVLink parameter protocol over the one registry (``params.py``).

``PARAM_REQUEST_LIST`` queues every parameter (sent paced, twenty ``PARAM_VALUE`` s per service
call), ``PARAM_REQUEST_READ`` answers one (by index or name), ``PARAM_SET`` sets one and answers
with the value now in force, also after a refusal (a ``STATUSTEXT`` says why: unknown name, out of
range, read at start-up only, ``CTL_TYPE`` while armed). Names are matched in any case (``mpc_xy_vel_max``
is ``MPC_XY_VEL_MAX``), as MAVProxy does client side, and answered with the registry's spelling.
"""
from __future__ import annotations

from .. import params as P
from .mav import mavlink as m

def _param_type(p: P.Param) -> int:
    return m.MAV_PARAM_TYPE_REAL32 if p.kind == "float" else m.MAV_PARAM_TYPE_INT32


def _index(name: str) -> int:
    return [p.name for p in P.PARAMS].index(name)


def _name(msg) -> str:
    """The parameter a message names, in the registry's spelling when one matches in any case."""
    name = msg.param_id if isinstance(msg.param_id, str) else msg.param_id.decode(errors="replace")
    name = name.rstrip("\x00")
    return name if name in P.BY_NAME else _UPPER.get(name.upper(), name)


_UPPER = {name.upper(): name for name in P.BY_NAME}


class ParamProto:
    def __init__(self, gcs, vehicle):
        self.gcs = gcs
        self.vehicle = vehicle             # the VehicleHandle: its params and status
        self.queue: list[int] = []

    def send(self, idx: int, to=None) -> None:
        p = P.PARAMS[idx]
        self.gcs._send(m.MAVLink_param_value_message(p.name.encode(), float(self.vehicle.params[p.name]),
                                                     _param_type(p), len(P.PARAMS), idx), to)

    def service(self) -> None:
        for _ in range(min(len(self.queue), 20)):   # paced: twenty PARAM_VALUEs per call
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
            self.send(idx, addr)

    def on_set(self, msg, addr) -> None:
        stats = self.gcs.stats
        name = _name(msg)
        if name not in P.BY_NAME:
            stats.params_refused += 1
            self.gcs.statustext(f"PARAM_SET refused: no parameter {name!r}", "warning")
            return
        idx = _index(name)
        if name in P.BOOT_ONLY:
            stats.params_refused += 1
            self.gcs.statustext(f"PARAM_SET refused: {name} is read at start-up only (give it with --param or in the scenario)",
                                "warning")
            self.send(idx)
            return
        if name == "CTL_TYPE" and self.vehicle.status.armed:
            stats.params_refused += 1
            self.gcs.statustext("PARAM_SET refused: CTL_TYPE cannot change while armed", "warning")
            self.send(idx)
            return
        try:
            self.vehicle.params.set(name, msg.param_value)
            stats.params_set += 1
        except P.ParamError as e:
            stats.params_refused += 1
            self.gcs.statustext(f"PARAM_SET refused: {e}", "warning")
        self.send(idx)          # the value now in force, also after a refusal
