"""Mixed pattern, thesis Algorithm 5: contour rings until the shape is round, then zigzag inside.

Contour-parallel rings follow the irregular outline while it is irregular; once the offset
outline is round enough (circularity >= ``min_circularity``) its inside is finished by zigzag
(or by small-area spots when it is no larger than the tool's treatment area). This suits
star-shaped residues with tendrils. Long shapes do not get rounder as they are offset, and their
circularity can even *fall*: there the rings stop as soon as circularity drops, and zigzag
finishes the inside, instead of ringing all the way in (which would turn the plan into the
contour-parallel one). An offset that splits into pieces is handled piece by piece.
"""

from __future__ import annotations

import math

import numpy as np

from .._validate import as_finite_float
from ..geometry import circularity
from .coverage import complete_coverage, edge_offset
from .offset import offset
from .segments import as_segment, link_checker, ring_path
from .targets import as_target, check_stepover, check_tool_radius, parts
from .small_area import small_area
from .zigzag import zigzag

__all__ = ["mixed"]


def mixed(polygon, tool_radius, *, min_circularity=0.8, stepover=None, complete=True, context=None):
    """Mixed contour-parallel and zigzag tool-down segments covering a polygon.

    Parameters
    ----------
    polygon : (N, 2) array_like or shapely (Multi)Polygon
        Outline [mm] in either orientation.
    tool_radius : float
        Radius of the treatment disc [mm].
    min_circularity : float
        f_circmin: rings continue while the offset outline's circularity is below it (0.8;
        the thesis leaves the value open).
    stepover : float, optional
        Distance between rings and between zigzag lines [mm]; default the tool radius.
    complete : bool
        Add rest passes until the whole polygon is swept (default).

    context : CoverageContext, optional
        The rest passes' raster and depth map for this target, shared by the patterns of one
        residue (``plan_residue`` passes one); built here when not given.

    Returns
    -------
    list of (K, 2) ndarray
        Tool-down segments in execution order: rings outside in, then the inner fill.

    References
    ----------
    Thesis section 3.2.3, Algorithm 5.

    Examples
    --------
    >>> from toolkit.shapes import star
    >>> segs = mixed(star(5, 6.0, 3.0), 1.0, complete=False)
    >>> len(segs) >= 1
    True
    """
    r = check_tool_radius(tool_radius)
    s = check_stepover(stepover, r)
    fmin = as_finite_float(min_circularity, "min_circularity")
    if not 0 < fmin <= 1:
        raise ValueError(f"min_circularity must be in (0, 1], got {fmin}")
    target = as_target(polygon)
    return _mixed_target(target, r, s, fmin, complete, context)


def _mixed_target(target, r, s, fmin, complete, context=None):
    segments: list[np.ndarray] = []
    tool_area = math.pi * r * r
    for part in parts(target):
        inside = link_checker(part, 0.02 * r)
        for ring_region in offset(part, -edge_offset(r)):  # the first ring: the disc follows the outline
            segments.extend(_mx_region(ring_region, r, s, fmin, tool_area, inside))
    if complete:
        segments = complete_coverage(segments, target, r, context=context)
    return segments


def _mx_region(region, r, s, fmin, tool_area, inside) -> list[np.ndarray]:
    """Algorithm 5, lines 3-14, for one connected offset region whose boundary is the current ring."""
    chain = [ring_path(region, None)]
    circ = circularity(np.asarray(region.exterior.coords)[:-1])
    current = region
    while circ < fmin:
        nxt = offset(current, -s)
        if not nxt:  # rings reached the middle: nothing left to fill (as contour-parallel)
            return [as_segment(np.vstack(chain))]
        if len(nxt) > 1:  # the offset split: finish each piece on its own
            out = [as_segment(np.vstack(chain))]
            for piece in nxt:
                out.extend(_mx_region(piece, r, s, fmin, tool_area, inside))
            return out
        piece = nxt[0]
        new_circ = circularity(np.asarray(piece.exterior.coords)[:-1])
        ring = ring_path(piece, chain[-1][-1])
        if inside(chain[-1][-1], ring[0]):
            chain.append(ring)
        else:
            return [as_segment(np.vstack(chain))] + _mx_region(piece, r, s, fmin, tool_area, inside)
        current = piece
        if new_circ < circ:  # long shape: circularity falls as it is offset; fill now
            circ = new_circ
            break
        circ = new_circ
    out = [as_segment(np.vstack(chain))]
    # lines 7-13: finish the inside of the last ring
    if current.area > tool_area:
        fill = zigzag(current, r, stepover=s, boundary_offset=r, complete=False)  # lines end one radius inside the ring
    else:
        fill = small_area(current, r, complete=False)
    if fill:
        if inside(out[-1][-1], fill[0][0]):
            out[-1] = as_segment(np.vstack([out[-1], fill[0]]))
            fill = fill[1:]
        out.extend(fill)
    return out
