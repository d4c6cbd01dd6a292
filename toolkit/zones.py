"""Forbidden zones: where the surgeon says no plan may go (a vessel, eloquent cortex).

A zone is a disc or a polygon drawn on a plane (the residue's guidance plane, as the plan
chooser shows it, or the world's x-y plane, as the SFE looks down), extended along the
plane's normal: a prism through the wall. It is honoured twice:

- :func:`toolkit.planning.plan_residue` clips the residue by the zones, keeps every via-point
  at least the tool's radius away from them (the disc never enters a zone), and reports per
  plan the tumor area left untreated because of them
  (``PlanMetrics.forbidden_untreated_mm2``);
- :func:`toolkit.control.execute_plan` refuses a plan with a via-point inside a zone or within
  the tool radius of one, and never lets an SFE correction move a target there.

Examples
--------
>>> zone = ForbiddenZone.from_disc([1.0, 2.0], 0.5)
>>> float(zone.distance([[1.0, 3.0, -4.0]])[0])   # 1 mm from the centre, 0.5 mm from the edge
0.5
>>> float(zone.distance([[1.2, 2.0, 0.0]])[0])    # inside
0.0
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import shapely
from shapely.geometry import Point, Polygon
from shapely.ops import unary_union

from ._validate import as_finite_float, as_points, as_positive_float
from .geometry import Plane
from .tool import DEFAULT_TOOL

__all__ = ["ForbiddenZone", "as_zones", "first_too_close", "too_close", "zone_clearance", "zone_contains", "keep_out_on_plane",
           "OUT_OF_REACH_MM"]

#: Tumor closer than this to a zone is out of the default tool's reach by design
#: (:attr:`toolkit.tool.Tool.out_of_reach_mm`): the planner keeps the disc's centre the tool
#: radius plus a 0.5 mm margin from every zone, and a tilted wall takes up to a quarter of a
#: millimetre more. The check does not count it, and the evaluation reports it.
OUT_OF_REACH_MM = DEFAULT_TOOL.out_of_reach_mm

_WORLD_XY = Plane.from_point_normal([0.0, 0.0, 0.0], [0.0, 0.0, 1.0])


@dataclass(frozen=True, eq=False)
class ForbiddenZone:
    """A region no plan may enter: ``polygon`` on ``plane``, extended along its normal.

    Attributes
    ----------
    polygon : shapely.Polygon
        In the plane's 2D coordinates [mm].
    plane : Plane
        Default the world x-y plane (2D coordinates are world x and y).
    label : str
        Shown in views and in the executor's refusal.
    kind : str
        "disc" or "polygon" (how it was drawn).
    """

    polygon: Polygon
    plane: Plane = field(default=_WORLD_XY, repr=False)
    label: str = ""
    kind: str = "polygon"

    def __post_init__(self):
        if not isinstance(self.polygon, Polygon) or self.polygon.is_empty or not self.polygon.is_valid \
                or self.polygon.area <= 0:
            raise ValueError(f"polygon must be a valid shapely Polygon with an area, got {self.polygon!r}")
        if not isinstance(self.plane, Plane):
            raise TypeError(f"plane must be a toolkit.geometry.Plane, got {type(self.plane).__name__}")

    @classmethod
    def from_disc(cls, centre, radius_mm, *, plane: Plane | None = None, label: str = "") -> "ForbiddenZone":
        """A disc of ``radius_mm`` around ``centre``: 2D on ``plane``, or a 3D point (projected)."""
        plane = _WORLD_XY if plane is None else plane
        c = np.asarray(centre, float).reshape(-1)
        if c.shape == (3,):
            c = plane.plane_from_world(c[None])[0]
        if c.shape != (2,) or not np.all(np.isfinite(c)):
            raise ValueError(f"centre must be a finite 2D (plane) or 3D (world) point, got {centre!r}")
        r = as_positive_float(radius_mm, "radius_mm")
        return cls(Point(c).buffer(r, quad_segs=32), plane, label, "disc")

    @classmethod
    def from_polygon(cls, vertices, *, plane: Plane | None = None, label: str = "") -> "ForbiddenZone":
        """The polygon through ``vertices`` ((N, 2) on ``plane``, N >= 3, in order)."""
        v = as_points(vertices, "vertices", dim=2, min_points=3)
        poly = Polygon(v)
        if not poly.is_valid:
            poly = shapely.make_valid(poly)
            poly = max(getattr(poly, "geoms", [poly]), key=lambda g: getattr(g, "area", 0.0))
        if not isinstance(poly, Polygon) or poly.area <= 0:
            raise ValueError(f"vertices must enclose an area, got {len(v)} points enclosing none")
        return cls(poly, _WORLD_XY if plane is None else plane, label, "polygon")

    def distance(self, points) -> np.ndarray:
        """Distance [mm] of world points ``(N, 3)`` from the zone, across the plane; 0 inside."""
        uv = self.plane.plane_from_world(as_points(points, "points", dim=3))
        return shapely.distance(self.polygon, shapely.points(uv))

    def on_plane(self, plane: Plane) -> Polygon:
        """The zone's cross-section with another ``plane``: the prism's edges (along this zone's
        normal) meet it there. Orthogonal projection when the two planes are nearly perpendicular."""
        if plane is self.plane:
            return self.polygon
        ring = self.plane.world_from_plane(np.asarray(self.polygon.exterior.coords))
        n = self.plane.normal
        cos = float(n @ plane.normal)
        if abs(cos) > 0.1:
            ring = ring - np.outer((ring - plane.origin) @ plane.normal / cos, n)
        poly = Polygon(plane.plane_from_world(ring))
        return poly if poly.is_valid else poly.buffer(0)

    def outline_world(self) -> np.ndarray:
        """The zone's outline as world points ``(N, 3)`` on its plane."""
        return self.plane.world_from_plane(np.asarray(self.polygon.exterior.coords)[:-1])

    def to_dict(self) -> dict:
        return {"kind": self.kind, "label": self.label, "polygon": np.asarray(self.polygon.exterior.coords).tolist(),
                "plane": {k: np.asarray(getattr(self.plane, k), float).tolist() for k in ("origin", "normal", "u", "v")}}

    @classmethod
    def from_dict(cls, data: dict) -> "ForbiddenZone":
        p = data["plane"]
        plane = Plane(*(np.asarray(p[k], float) for k in ("origin", "normal", "u", "v")))
        return cls(Polygon(data["polygon"]), plane, data.get("label", ""), data.get("kind", "polygon"))


def as_zones(zones, name: str = "forbidden_zones") -> tuple:
    """``zones`` as a tuple of :class:`ForbiddenZone` (None or empty: no zones)."""
    if zones is None:
        return ()
    if isinstance(zones, ForbiddenZone):
        return (zones,)
    try:
        out = tuple(zones)
    except TypeError:
        raise TypeError(f"{name} must be a sequence of ForbiddenZone, got {type(zones).__name__}") from None
    for z in out:
        if not isinstance(z, ForbiddenZone):
            raise TypeError(f"{name} must hold ForbiddenZone objects, got {type(z).__name__}")
    return out


def zone_clearance(points, zones) -> np.ndarray:
    """For world points ``(N, 3)``: the distance to the nearest zone [mm] (inf without zones)."""
    p = as_points(points, "points", dim=3)
    d = np.full(len(p), np.inf)
    for z in as_zones(zones):
        d = np.minimum(d, z.distance(p))
    return d


def too_close(segments, zones, clearance: float) -> list[np.ndarray]:
    """The via-point rule the planner, the executor and the tree all enforce: for each segment
    ((K, 3) world via-points), which lie nearer than ``clearance`` to a zone [mm] (the tool
    radius, plus the planner's margin where it adds one; within 1 nm counts as clear)."""
    return [zone_clearance(np.asarray(g, float).reshape(-1, 3), zones) < clearance - 1e-9 for g in segments]


def first_too_close(segments, zones, clearance: float):
    """The first via-point :func:`too_close` finds: ``(segment, index, point, distance, zone)``,
    the nearest one of its segment, or None when every via-point is clear."""
    zones = as_zones(zones)
    for k, bad in enumerate(too_close(segments, zones, clearance)):
        if bad.any():
            seg = np.asarray(segments[k], float).reshape(-1, 3)
            dist = np.array([z.distance(seg) for z in zones])  # (zones, K)
            d = dist.min(axis=0)
            i = int(np.flatnonzero(bad)[np.argmin(d[bad])])
            return k, i, seg[i], float(d[i]), zones[int(np.argmin(dist[:, i]))]
    return None


def zone_contains(points, zones, *, ceiling_mm: float = np.inf, within_mm: float = 0.0) -> np.ndarray:
    """For world points ``(N, 3)``: inside a zone's prism (or within ``within_mm`` of it, across
    the prism: a tool's disc around the point) and not more than ``ceiling_mm`` above its plane
    (on the side its normal, turned upwards, points to; below the plane is in).

    The prism runs through the wall. Well above the wall the tool is in the cavity's air,
    where crossing over a vessel is harmless: the hardware cell's gate refuses only the
    column up to the ceiling.
    """
    p = as_points(points, "points", dim=3)
    within = as_finite_float(within_mm, "within_mm")
    inside = np.zeros(len(p), bool)
    for z in as_zones(zones):
        n = np.asarray(z.plane.normal, float)
        n = -n if n[2] < 0 else n
        height = (p - np.asarray(z.plane.origin, float)) @ n
        inside |= (z.distance(p) <= within) & (height <= ceiling_mm)
    return inside


def keep_out_on_plane(zones, plane: Plane, margin_mm: float = 0.0):
    """The union of ``zones`` on ``plane``, grown by ``margin_mm`` (None without zones)."""
    zones = as_zones(zones)
    if not zones:
        return None
    m = as_finite_float(margin_mm, "margin_mm")
    union = unary_union([z.on_plane(plane) for z in zones])
    return union.buffer(m, quad_segs=32) if m > 0 else union
