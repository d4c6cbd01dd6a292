"""Contour-parallel (offset) coverage, thesis Algorithm 4.

The outline is deflated again and again with Clipper (Vatti clipping, Clipper2 via clipper2-py): the first
ring lies one tool radius inside the outline, so the treatment disc follows the contour
exactly, and each further ring lies ``stepover`` further in, until nothing is left. Nested
rings are linked into continuous tool-down segments (as libarea's curve tree does), wherever
the linking move stays inside the residue. Rest passes then reach into corners sharper than the
tool and into tendrils narrower than it, which no inward offset reaches.
"""

from __future__ import annotations

import numpy as np
from shapely.geometry import Point

from .coverage import complete_coverage, edge_offset
from .offset import offset
from .segments import as_segment, link_checker, ring_path
from .targets import as_target, check_stepover, check_tool_radius, parts

__all__ = ["contour_parallel"]


def contour_parallel(polygon, tool_radius, *, stepover=None, complete=True, context=None):
    """Contour-parallel tool-down segments covering a polygon.

    Parameters
    ----------
    polygon : (N, 2) array_like or shapely (Multi)Polygon
        Outline [mm] in either orientation.
    tool_radius : float
        Radius of the treatment disc [mm]; the first ring lies this far inside the outline.
    stepover : float, optional
        Distance between neighbouring rings [mm], at most ``2 * tool_radius``. Default: the
        tool radius (the thesis' d_offset).
    complete : bool
        Add rest passes until the whole polygon is swept (default).

    context : CoverageContext, optional
        The rest passes' raster and depth map for this target, shared by the patterns of one
        residue (``plan_residue`` passes one); built here when not given.

    Returns
    -------
    list of (K, 2) ndarray
        Closed rings, linked into tool-down segments, in execution order (outside in).

    Notes
    -----
    The first ring lies ``edge_offset(tool_radius)`` inside the outline: the tool radius less
    a safety overlap of about 0.13 mm (the coverage raster's margins), so the disc surely
    reaches the outline.

    References
    ----------
    Thesis section 3.2.3, Algorithm 4; Clipper offsetting (Vatti, 1992).

    Examples
    --------
    >>> from toolkit.shapes import dot
    >>> segs = contour_parallel(dot(6.0), 1.0, complete=False)
    >>> len(segs), round(float(np.hypot(*segs[0][0])), 3)  # one linked path; first ring ~1 mm in
    (1, 2.124)
    """
    r = check_tool_radius(tool_radius)
    s = check_stepover(stepover, r)
    target = as_target(polygon)
    return _contour_parallel_target(target, r, s, complete, context)


def _contour_parallel_target(target, r, s, complete, context=None):
    segments = []
    for part in parts(target):
        rings = _cp_ring_tree(part, r, s)
        segments.extend(_cp_link(rings, link_checker(part, 0.02 * r)))
    if complete:
        segments = complete_coverage(segments, target, r, context=context)
    return segments


def cp_rings(region, first: float, step: float) -> list[list]:
    """Offset levels of a region: level k holds the polygons of the region deflated by first + k*step.

    Each level is deflated from the one before: erosion by discs composes (eroding by a, then
    by b, is eroding by a + b), and the inner levels have few vertices, so this is much faster
    than deflating the outline by the whole distance each time.
    """
    levels = []
    polys = offset(region, -first)
    k = 0
    while polys:
        levels.append(polys)
        polys = [q for p in polys for q in offset(p, -step)]
        k += 1
        if k > 10000:  # cannot happen for a finite region; keeps the loop bounded
            raise RuntimeError("contour-parallel offsetting did not terminate")
    return levels


def _cp_ring_tree(part, r, s):
    """Rings as nodes (polygon, children): each ring of level k+1 lies inside one ring of level k."""
    levels = cp_rings(part, edge_offset(r), s)
    nodes = [[{"poly": p, "children": []} for p in level] for level in levels]
    for k in range(1, len(nodes)):
        for child in nodes[k]:
            pt = child["poly"].representative_point()
            parent = next((n for n in nodes[k - 1] if n["poly"].covers(pt)), None)
            if parent is None:  # numerically on an edge: take the nearest
                parent = min(nodes[k - 1], key=lambda n: n["poly"].distance(pt))
            parent["children"].append(child)
    return nodes[0] if nodes else []


def _cp_link(roots, inside) -> list[np.ndarray]:
    """Depth-first over the ring tree, outside in; a retraction only where a link would leave the residue."""
    segments: list[list[np.ndarray]] = []
    pos = None
    stack = list(reversed(roots))
    while stack:
        node = stack.pop()
        ring = ring_path(node["poly"], pos)
        if segments and pos is not None and inside(pos, ring[0]):
            segments[-1].append(ring)
        else:
            segments.append([ring])
        pos = ring[-1]
        kids = sorted(node["children"], key=lambda n: n["poly"].distance(Point(pos)), reverse=True)
        stack.extend(kids)  # nearest child is visited next
    return [as_segment(np.vstack(chain)) for chain in segments]
