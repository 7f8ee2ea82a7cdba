"""The scenario's obstacles: its ``[fence]`` exclusion shapes in the vertical x-z plane, and the
plane geometry the simulator (contact) and the ground station (clearance) measure them with.

Exclusion circles and polygons are solid: the simulator checks the vehicle's rotor arm against
them at every integration step, and a touch is a crash. Inclusion shapes are a geofence, the
flyable boundary the autopilot keeps to (PX4 treats them as virtual too): nothing physical, so
they are not obstacles here.

Pure functions on plain floats (they run at the physics rate, where numpy's per-call cost would
exceed the arithmetic):

- ``point_segment_distance``: a point to a segment;
- ``point_circle_distance``, ``point_polygon_distance``: signed, negative inside;
- ``segment_circle_distance``, ``segment_polygon_distance``: the gap between a segment and a
  shape, 0 when they touch or overlap;
- ``arm_segment``: the rotor arm of length l centred on (x, z) along the pitch angle
  (rotor L at (x, z) + (l/2)(cos th, sin th), rotor R at minus that: docs/conventions.md).

``fence_entries`` validates a scenario's ``[fence]`` table once (a ``ScenarioError`` naming the
file, key and value on a bad one); ``read_fence`` turns it into ``Obstacles``, and the ground
station builds its fence items from the same entries.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

from .scenario import ScenarioError
from .validate import number


@dataclass(frozen=True)
class Circle:
    x_m: float
    z_m: float
    radius_m: float


@dataclass(frozen=True)
class Polygon:
    vertices: tuple[tuple[float, float], ...]   # (x_m, z_m), in order, at least 3


Shape = Circle | Polygon


def point_segment_distance(px: float, pz: float, ax: float, az: float, bx: float, bz: float) -> float:
    """Distance from the point P to the segment AB (A == B: the distance to the point A)."""
    dx, dz = bx - ax, bz - az
    qx, qz = px - ax, pz - az
    L2 = dx * dx + dz * dz
    if L2 > 0.0:
        t = (qx * dx + qz * dz) / L2
        if t >= 1.0:
            qx, qz = px - bx, pz - bz
        elif t > 0.0:
            qx, qz = qx - t * dx, qz - t * dz
    return math.hypot(qx, qz)


def _orient(ax: float, az: float, bx: float, bz: float, cx: float, cz: float) -> float:
    return (bx - ax) * (cz - az) - (bz - az) * (cx - ax)


def segments_intersect(ax, az, bx, bz, cx, cz, dx, dz) -> bool:
    """Whether the segments AB and CD share a point (touching ends and collinear overlap included)."""
    d1 = _orient(cx, cz, dx, dz, ax, az)
    d2 = _orient(cx, cz, dx, dz, bx, bz)
    d3 = _orient(ax, az, bx, bz, cx, cz)
    d4 = _orient(ax, az, bx, bz, dx, dz)
    if ((d1 > 0.0 and d2 < 0.0) or (d1 < 0.0 and d2 > 0.0)) and ((d3 > 0.0 and d4 < 0.0) or (d3 < 0.0 and d4 > 0.0)):
        return True

    def on(px, pz, qx, qz, rx, rz):   # R on segment PQ, given the three are collinear
        return min(px, qx) <= rx <= max(px, qx) and min(pz, qz) <= rz <= max(pz, qz)

    return ((d1 == 0.0 and on(cx, cz, dx, dz, ax, az)) or (d2 == 0.0 and on(cx, cz, dx, dz, bx, bz))
            or (d3 == 0.0 and on(ax, az, bx, bz, cx, cz)) or (d4 == 0.0 and on(ax, az, bx, bz, dx, dz)))


def point_in_polygon(px: float, pz: float, vertices) -> bool:
    """Whether P lies strictly inside the polygon (even-odd rule; a point on an edge may go either way:
    the distance functions below count the boundary as touching)."""
    inside = False
    n = len(vertices)
    x0, z0 = vertices[n - 1]
    for x1, z1 in vertices:
        if (z1 > pz) != (z0 > pz) and px < x0 + (pz - z0) * (x1 - x0) / (z1 - z0):
            inside = not inside
        x0, z0 = x1, z1
    return inside


def _edges_distance(px: float, pz: float, vertices) -> float:
    n = len(vertices)
    x0, z0 = vertices[n - 1]
    best = math.inf
    for x1, z1 in vertices:
        d = point_segment_distance(px, pz, x0, z0, x1, z1)
        if d < best:
            best = d
        x0, z0 = x1, z1
    return best


def point_circle_distance(px: float, pz: float, cx: float, cz: float, r: float) -> float:
    """Signed distance from P to the circle's disc: positive outside, negative inside."""
    return math.hypot(px - cx, pz - cz) - r


def point_polygon_distance(px: float, pz: float, vertices) -> float:
    """Signed distance from P to the polygon's area: positive outside, negative inside."""
    d = _edges_distance(px, pz, vertices)
    return -d if point_in_polygon(px, pz, vertices) else d


def segment_circle_distance(ax: float, az: float, bx: float, bz: float, cx: float, cz: float, r: float) -> float:
    """The gap between the segment AB and the disc: 0 when they touch or overlap."""
    d = point_segment_distance(cx, cz, ax, az, bx, bz) - r
    return d if d > 0.0 else 0.0


def segment_polygon_distance(ax: float, az: float, bx: float, bz: float, vertices) -> float:
    """The gap between the segment AB and the polygon's area: 0 when they touch or overlap (an end
    inside, or AB crossing or touching an edge)."""
    if point_in_polygon(ax, az, vertices):
        return 0.0
    n = len(vertices)
    x0, z0 = vertices[n - 1]
    best = math.inf
    for x1, z1 in vertices:
        if segments_intersect(ax, az, bx, bz, x0, z0, x1, z1):
            return 0.0
        d = min(point_segment_distance(ax, az, x0, z0, x1, z1), point_segment_distance(bx, bz, x0, z0, x1, z1),
                point_segment_distance(x0, z0, ax, az, bx, bz))
        if d < best:
            best = d
        x0, z0 = x1, z1
    return best


def arm_segment(x: float, z: float, th: float, half_l: float) -> tuple[float, float, float, float]:
    """The rotor arm (rotor L at the front, rotor R at the back) as (xL, zL, xR, zR)."""
    cx, cz = half_l * math.cos(th), half_l * math.sin(th)
    return x + cx, z + cz, x - cx, z - cz


def point_distance(px: float, pz: float, shape: Shape) -> float:
    if isinstance(shape, Circle):
        return point_circle_distance(px, pz, shape.x_m, shape.z_m, shape.radius_m)
    return point_polygon_distance(px, pz, shape.vertices)


def segment_distance(ax: float, az: float, bx: float, bz: float, shape: Shape) -> float:
    if isinstance(shape, Circle):
        return segment_circle_distance(ax, az, bx, bz, shape.x_m, shape.z_m, shape.radius_m)
    return segment_polygon_distance(ax, az, bx, bz, shape.vertices)


def _bbox(shape: Shape) -> tuple[float, float, float, float]:
    if isinstance(shape, Circle):
        r = shape.radius_m
        return shape.x_m - r, shape.x_m + r, shape.z_m - r, shape.z_m + r
    xs = [v[0] for v in shape.vertices]
    zs = [v[1] for v in shape.vertices]
    return min(xs), max(xs), min(zs), max(zs)


@dataclass(frozen=True)
class Obstacles:
    """The exclusion shapes of a fence (``names``: their keys, ``fence.circles[0]``), with bounding
    boxes: the contact check is a few comparisons unless the vehicle is near one."""

    shapes: tuple[Shape, ...] = ()
    names: tuple[str, ...] = ()
    boxes: tuple = field(init=False, repr=False, compare=False)   # (x_lo, x_hi, z_lo, z_hi) of each
    box: tuple = field(init=False, repr=False, compare=False)     # ... and of them all

    def __post_init__(self):
        boxes = tuple(_bbox(s) for s in self.shapes)
        object.__setattr__(self, "boxes", boxes)
        object.__setattr__(self, "box", (min(b[0] for b in boxes), max(b[1] for b in boxes),
                                         min(b[2] for b in boxes), max(b[3] for b in boxes))
                           if boxes else (math.inf, -math.inf, math.inf, -math.inf))

    def __bool__(self) -> bool:
        return bool(self.shapes)

    def candidates(self, x: float, z: float, margin: float) -> tuple[int, ...]:
        """The shapes whose bounding box, widened by ``margin``, holds the point: the only ones
        an arm of half-length up to ``margin`` centred there can touch."""
        x0, x1, z0, z1 = self.box
        if x < x0 - margin or x > x1 + margin or z < z0 - margin or z > z1 + margin:
            return ()
        out = []
        i = 0
        for b0, b1, b2, b3 in self.boxes:
            if b0 - margin <= x <= b1 + margin and b2 - margin <= z <= b3 + margin:
                out.append(i)
            i += 1
        return tuple(out)

    def arm_contact(self, x: float, z: float, th: float, half_l: float, among: tuple[int, ...] | None = None) -> int | None:
        """The index of the first shape the rotor arm touches, or None; ``among``: check only these
        shapes (``candidates`` found beforehand), else the bounding boxes choose."""
        idx = self.candidates(x, z, half_l) if among is None else among
        if not idx:
            return None
        arm = arm_segment(x, z, th, half_l)
        for i in idx:
            if segment_distance(*arm, self.shapes[i]) <= 0.0:
                return i
        return None

    def clearance_m(self, points) -> float | None:
        """Closest approach of a path (a sequence of (x, z), joined by straight lines) to any shape:
        negative when a point of it lies inside one (by the depth of the deepest), 0 when a piece
        of it touches or crosses one; None without shapes or points."""
        pts = list(points)
        if not self.shapes or not pts:
            return None
        best = math.inf
        for shape in self.shapes:
            for px, pz in pts:
                d = point_distance(px, pz, shape)
                if d < best:
                    best = d
            if best > 0.0:
                for (ax, az), (bx, bz) in zip(pts, pts[1:]):
                    d = segment_distance(ax, az, bx, bz, shape)
                    if d < best:
                        best = d
        return best


@dataclass(frozen=True)
class FenceEntry:
    """One shape of a scenario's ``[fence]``, as the file gives it: its key (``fence.circles[0]``),
    whether it is an inclusion (a bound) or an exclusion (an obstacle), and the shape."""
    key: str
    inclusion: bool
    shape: Shape


def fence_entries(fence, path: str) -> list[FenceEntry]:
    """The shapes of a scenario's ``[fence]`` table (``{}``: none) in the file's order, circles
    first; ``ScenarioError`` naming the file, the key and the value on a bad one. The one
    validation of the section: the simulator's obstacles (``read_fence``) and the ground
    station's fence items (``gcs_tools.scenario_plan.fence_of``) both come from it."""
    def fail(key: str, why: str):
        raise ScenarioError(f"{path}: key '{key}' {why}")

    def num(key: str, v, lo=None) -> float:
        try:
            return number(v, f"key '{key}'", lo)
        except ValueError as e:
            raise ScenarioError(f"{path}: {e}") from None

    def table(key: str, v) -> dict:
        if not isinstance(v, dict):
            fail(key, f"= {v!r}: must be a table")
        return v

    def listed(key: str, v) -> list:
        if not isinstance(v, list):
            fail(key, f"= {v!r}: must be a list")
        return v

    def only(key: str, d: dict, known: set) -> None:
        for k in d:
            if k not in known:
                fail(f"{key}.{k}", f"= {d[k]!r}: unknown key (known: {', '.join(sorted(known))})")

    def inclusion(key: str, d: dict) -> bool:
        inc = d.get("inclusion", False)
        if not isinstance(inc, bool):
            fail(f"{key}.inclusion", f"= {inc!r}: must be true or false")
        return inc

    sec = table("fence", fence)
    only("fence", sec, {"circles", "polygons"})
    out: list[FenceEntry] = []
    for i, c in enumerate(listed("fence.circles", sec.get("circles", []))):
        key = f"fence.circles[{i}]"
        c = table(key, c)
        only(key, c, {"x_m", "z_m", "radius_m", "inclusion"})
        for k in ("x_m", "z_m", "radius_m"):
            if k not in c:
                fail(f"{key}.{k}", "is missing")
        shape = Circle(num(f"{key}.x_m", c["x_m"]), num(f"{key}.z_m", c["z_m"]), num(f"{key}.radius_m", c["radius_m"], 1e-3))
        out.append(FenceEntry(key, inclusion(key, c), shape))
    for i, poly in enumerate(listed("fence.polygons", sec.get("polygons", []))):
        key = f"fence.polygons[{i}]"
        poly = table(key, poly)
        only(key, poly, {"vertices", "inclusion"})
        verts = listed(f"{key}.vertices", poly.get("vertices"))
        if len(verts) < 3:
            fail(f"{key}.vertices", f"= {verts!r}: a polygon needs 3 or more vertices")
        inc = inclusion(key, poly)
        vs = []
        for k, v in enumerate(verts):
            if not isinstance(v, list) or len(v) != 2:
                fail(f"{key}.vertices[{k}]", f"= {v!r}: expected [x_m, z_m]")
            vs.append((num(f"{key}.vertices[{k}][0]", v[0]), num(f"{key}.vertices[{k}][1]", v[1])))
        out.append(FenceEntry(key, inc, Polygon(tuple(vs))))
    return out


def read_fence(fence, path: str) -> tuple[Obstacles, Obstacles]:
    """(exclusion shapes, inclusion shapes) of a scenario's ``[fence]`` table (``{}``: none);
    ``ScenarioError`` naming the file, the key and the value on a bad one (``fence_entries``)."""
    entries = fence_entries(fence, path)
    return tuple(Obstacles(tuple(e.shape for e in entries if e.inclusion is inc),
                           tuple(e.key for e in entries if e.inclusion is inc)) for inc in (False, True))
