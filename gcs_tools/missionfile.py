"""Mission files ground stations write: QGC WPL 110 (MAVProxy, Mission Planner) and QGroundControl ``.plan``.

Both read into a list of ``Item`` (MAVLink item fields; ``x``/``y`` in degrees for global frames,
metres for local ones) for the mission, fence and rally lists. Errors name the file, the line or
item and the value.
"""
from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path

MISSION, FENCE, RALLY = 0, 1, 2


class MissionFileError(ValueError):
    pass


@dataclass(frozen=True)
class Item:
    frame: int
    command: int
    params: tuple          # param1..param4
    x: float
    y: float
    z: float
    autocontinue: int = 1
    current: int = 0


def load(path: str) -> dict[int, list[Item]]:
    """{MISSION: [...], FENCE: [...], RALLY: [...]} from a WPL 110 or a .plan file."""
    p = Path(path)
    try:
        text = p.read_text()
    except OSError as e:
        raise MissionFileError(f"{path}: cannot read: {e.strerror}") from None
    if text.startswith("QGC WPL"):
        return {MISSION: _wpl(path, text), FENCE: [], RALLY: []}
    try:
        doc = json.loads(text)
    except json.JSONDecodeError as e:
        raise MissionFileError(f"{path}: neither 'QGC WPL 110' nor a QGroundControl .plan (JSON: {e})") from None
    return _plan(path, doc)


def _num(path, where, v) -> float:
    if v is None:
        return math.nan
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise MissionFileError(f"{path}: {where} = {v!r}: must be a number")
    return float(v)


def _wpl(path: str, text: str) -> list[Item]:
    lines = text.splitlines()
    if not lines[0].strip().startswith("QGC WPL 110"):
        raise MissionFileError(f"{path}: line 1 = {lines[0]!r}: expected 'QGC WPL 110'")
    items = []
    for n, line in enumerate(lines[1:], 2):
        if not line.strip():
            continue
        f = line.split("\t") if "\t" in line else line.split()
        if len(f) != 12:
            raise MissionFileError(f"{path}: line {n} = {line!r}: expected 12 fields "
                                   "(seq current frame command p1 p2 p3 p4 x y z autocontinue), got {len(f)}")
        try:
            seq, cur, frame, cmd = int(f[0]), int(f[1]), int(f[2]), int(f[3])
            p1, p2, p3, p4, x, y, z = (float(v) for v in f[4:11])
            auto = int(float(f[11]))
        except ValueError as e:
            raise MissionFileError(f"{path}: line {n} = {line!r}: {e}") from None
        if seq != len(items):
            raise MissionFileError(f"{path}: line {n}: sequence number {seq}, expected {len(items)}")
        items.append(Item(frame, cmd, (p1, p2, p3, p4), x, y, z, auto, cur))
    return items


def _plan(path: str, doc) -> dict[int, list[Item]]:
    if not isinstance(doc, dict) or doc.get("fileType") != "Plan":
        raise MissionFileError(f"{path}: key 'fileType' = {doc.get('fileType') if isinstance(doc, dict) else doc!r}: "
                               "expected \"Plan\"")
    out = {MISSION: [], FENCE: [], RALLY: []}
    for i, it in enumerate(doc.get("mission", {}).get("items", [])):
        where = f"mission.items[{i}]"
        if it.get("type") != "SimpleItem":
            raise MissionFileError(f"{path}: {where}.type = {it.get('type')!r}: only SimpleItem is supported")
        params = it.get("params", [])
        if not isinstance(params, list) or len(params) != 7:
            raise MissionFileError(f"{path}: {where}.params = {params!r}: expected 7 values")
        v = [_num(path, f"{where}.params[{k}]", params[k]) for k in range(7)]
        out[MISSION].append(Item(int(it.get("frame", 3)), int(it["command"]), tuple(v[:4]), v[4], v[5], v[6],
                                 1 if it.get("autoContinue", True) else 0))
    fence = doc.get("geoFence", {})
    for i, c in enumerate(fence.get("circles", [])):
        where = f"geoFence.circles[{i}]"
        circ = c.get("circle", {})
        lat, lon = circ.get("center", [None, None])[:2]
        r = _num(path, f"{where}.circle.radius", circ.get("radius"))
        alt = _num(path, f"{where}.altitude", c.get("altitude", 0.0))   # this project's x-z convention
        out[FENCE].append(Item(3, 5003 if c.get("inclusion") else 5004, (r, 0.0, 0.0, 0.0),
                               _num(path, where, lat), _num(path, where, lon), alt))
    for i, poly in enumerate(fence.get("polygons", [])):
        where = f"geoFence.polygons[{i}]"
        verts = poly.get("polygon", [])
        cmd = 5001 if poly.get("inclusion") else 5002
        for k, v in enumerate(verts):
            alt = _num(path, f"{where}.polygon[{k}][2]", v[2]) if len(v) > 2 else 0.0
            out[FENCE].append(Item(3, cmd, (float(len(verts)), 0.0, 0.0, 0.0), _num(path, where, v[0]),
                                   _num(path, where, v[1]), alt))
    for i, pt in enumerate(doc.get("rallyPoints", {}).get("points", [])):
        out[RALLY].append(Item(3, 5100, (0.0, 0.0, 0.0, 0.0), *(_num(path, f"rallyPoints.points[{i}]", v) for v in pt[:3])))
    return out


def save_wpl(path: str, items: list[Item]) -> None:
    with open(path, "w") as fh:
        fh.write("QGC WPL 110\n")
        for i, it in enumerate(items):
            vals = [i, it.current, it.frame, it.command, *it.params, it.x, it.y, it.z, it.autocontinue]
            fh.write("\t".join(f"{v:.8f}" if isinstance(v, float) else str(v) for v in vals) + "\n")
