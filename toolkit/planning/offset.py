"""Inward and outward offsets of polygons with round joins, by Clipper2 (clipper2-py) on integer coordinates."""

from __future__ import annotations

import numpy as np
import clipper2
import shapely
from shapely.geometry import Polygon

from .targets import polygons

__all__ = ["ARC_TOLERANCE_MM", "CLIPPER_SCALE", "offset"]

# Clipper works on integers: coordinates are scaled to 10 nm and arcs are flattened to 5 um.
CLIPPER_SCALE = 1e5  # integer units per mm
ARC_TOLERANCE_MM = 0.005


def _to_clipper(poly: Polygon) -> list:
    """The polygon's rings as integer paths: the exterior counter-clockwise, holes clockwise."""
    ext = np.asarray(poly.exterior.coords)[:-1]
    if shapely.LinearRing(ext).is_ccw is False:
        ext = ext[::-1]
    paths = [np.rint(ext * CLIPPER_SCALE).astype(np.int64)]
    for ring in poly.interiors:
        hole = np.asarray(ring.coords)[:-1]
        if shapely.LinearRing(hole).is_ccw:
            hole = hole[::-1]
        paths.append(np.rint(hole * CLIPPER_SCALE).astype(np.int64))
    return paths


def offset(geom, distance: float) -> list[Polygon]:
    """Inward (negative) or outward offset of a (Multi)Polygon with round joins, via Clipper2 (clipper2-py).

    Coordinates are scaled to integers (``CLIPPER_SCALE``) and arcs flattened to
    ``ARC_TOLERANCE_MM``, set explicitly: at Clipper's defaults round joins explode in vertex count.
    """
    key = (id(geom), float(distance))
    hit = _OFFSET_CACHE.get(key)
    if hit is not None and hit[0] is geom:  # the patterns of one residue deflate the same outline
        return list(hit[1])
    out: list[Polygon] = []
    for part in polygons(geom):
        # Clipper's cost grows fast with vertex count; dropping vertices within the arc tolerance
        # (5 um) changes nothing that matters and speeds dense outlines up about tenfold.
        simple = shapely.simplify(part, ARC_TOLERANCE_MM, preserve_topology=False)  # Clipper unions any crossing
        if simple.geom_type != "Polygon" or simple.area <= 0:  # simplification split or collapsed it
            simple = part
        co = clipper2.ClipperOffset(2.0, ARC_TOLERANCE_MM * CLIPPER_SCALE)
        co.add_paths(_to_clipper(simple), clipper2.JoinType.ROUND, clipper2.EndType.POLYGON)
        tree = co.execute_tree(distance * CLIPPER_SCALE)
        out.extend(_polytree_polygons(tree))
    out = sorted(out, key=lambda g: -g.area)
    if len(_OFFSET_CACHE) >= 32:
        _OFFSET_CACHE.clear()
    _OFFSET_CACHE[key] = (geom, tuple(out))  # the input is held, so its id is not reused meanwhile
    return out


_OFFSET_CACHE: dict = {}


def _polytree_polygons(node) -> list[Polygon]:
    polys = []
    for child in node:  # outer rings; their children are holes, whose children are outers again
        ext = child.polygon / CLIPPER_SCALE
        holes = [h.polygon / CLIPPER_SCALE for h in child]
        if len(ext) >= 3:
            poly = Polygon(ext, [h for h in holes if len(h) >= 3])
            if poly.area > 0:
                polys.append(poly if poly.is_valid else shapely.make_valid(poly))
        for h in child:
            polys.extend(_polytree_polygons(h))
    return [p for g in polys for p in polygons(g)]
