"""Zigzag (raster) coverage, thesis Algorithm 3.

Parallel lines, ``stepover`` apart (the thesis' d_offset = sqrt(A_t / pi), the tool radius), are
intersected with the outline through monotone chains. The "in"/"out" intersection points are
sorted into boustrophedon sub-paths (the thesis' steps 1 to 5), and the tool retracts between
sub-paths. Lines run along the polygon's minimum-width direction, which needs the fewest lines
and turns. The first and last lines lie within one tool radius of the extreme boundary points,
so no strip is left uncovered (Fields2Cover's missing last swath). Rest passes then cover what
the discs miss at tips, tendrils and corners.
"""

from __future__ import annotations

import numpy as np
import shapely

from .._validate import as_finite_float
from .coverage import complete_coverage
from .offset import offset
from .segments import as_segment, link_checker
from .targets import as_target, check_stepover, check_tool_radius, parts

__all__ = ["zigzag", "min_width_angle", "monotone_chains", "chain_intersections"]


def zigzag(polygon, tool_radius, *, stepover=None, boundary_offset=None, angle=None, complete=True, context=None):
    """Zigzag tool-down segments covering a polygon.

    Parameters
    ----------
    polygon : (N, 2) array_like or shapely (Multi)Polygon
        Outline [mm] in either orientation; a self-intersecting outline is repaired.
    tool_radius : float
        Radius of the treatment disc [mm].
    stepover : float, optional
        Distance between neighbouring lines [mm], at most ``2 * tool_radius``. Default: the
        tool radius, the thesis' d_offset = sqrt(A_t / pi).
    boundary_offset : float, optional
        How far inside the outline the lines end [mm]. 0 runs the tool centre up to the outline
        (the thesis' zigzag: more healthy tissue swept). Default: half the tool radius.
    angle : float, optional
        Direction of the lines [rad]. Default: the minimum-width direction of the outline.
    complete : bool
        Add rest passes until the whole polygon is swept (default). ``False`` gives the bare
        pattern, which under-covers as the thesis' Fig. 3.4 shows.

    context : CoverageContext, optional
        The rest passes' raster and depth map for this target, shared by the patterns of one
        residue (``plan_residue`` passes one); built here when not given.

    Returns
    -------
    list of (K, 2) ndarray
        Tool-down segments in execution order; the tool retracts between them.

    References
    ----------
    Thesis section 3.2.3, Algorithm 3.

    Examples
    --------
    >>> square = [[0, 0], [6, 0], [6, 4], [0, 4]]
    >>> segs = zigzag(square, 1.5, complete=False)
    >>> len(segs), segs[0][:2].round(3).tolist()  # one boustrophedon path, lines along x
    (1, [[0.75, 1.5], [5.25, 1.5]])
    """
    r = check_tool_radius(tool_radius)
    s = check_stepover(stepover, r)
    inset = 0.5 * r if boundary_offset is None else as_finite_float(boundary_offset, "boundary_offset")
    if inset < 0:
        raise ValueError(f"boundary_offset must be >= 0, got {inset}")
    theta = None if angle is None else as_finite_float(angle, "angle")
    target = as_target(polygon)
    return _zigzag_target(target, r, s, inset, theta, complete, context)


def _zigzag_target(target, r, s, inset, theta, complete, context=None):
    """Zigzag over every part of a shapely target, then (optionally) rest passes."""
    segments: list[np.ndarray] = []
    regions = offset(target, -inset) if inset > 0 else parts(target)
    for region in regions:
        segments.extend(_zz_region(region, r, s, theta))
    if complete:
        segments = complete_coverage(segments, target, r, context=context)
    return segments


# A turn is a via-point where the robot stops for feedback: about as costly as 0.5 mm of travel
# (2 s of dwell at 0.25 mm/s in the default TimeModel).
_ZZ_TURN_COST_MM = 0.5


def min_width_angle(region) -> float:
    """Direction [rad] of the hull edge that attains the minimum width (rotating calipers).

    The zigzag's lines run this way: it needs the fewest lines and turns. ``region`` is a
    shapely geometry or an (N, 2) polygon.

    Examples
    --------
    >>> round(min_width_angle([[0, 0], [10, 0], [10, 2], [0, 2]]), 6)  # a long box: along its length
    0.0
    """
    if not hasattr(region, "convex_hull"):
        region = shapely.Polygon(np.asarray(region, float))
    hull = np.asarray(region.convex_hull.exterior.coords)[:-1]
    if len(hull) < 3:
        return 0.0
    edges = np.roll(hull, -1, axis=0) - hull
    angles = np.arctan2(edges[:, 1], edges[:, 0])
    normals = np.column_stack([-np.sin(angles), np.cos(angles)])
    widths = np.ptp(hull @ normals.T, axis=0)
    return float(angles[int(np.argmin(widths))])


def _zz_region(region, r, s, theta) -> list[np.ndarray]:
    """Algorithm 3 on one connected region: the min-width direction, or its normal if that is cheaper."""
    if theta is not None:
        return _zz_pattern(region, r, s, theta)
    base = min_width_angle(region)
    best = None
    for cand in (base, base + np.pi / 2):
        segs = _zz_pattern(region, r, s, cand)
        length = sum(float(np.sum(np.linalg.norm(np.diff(g, axis=0), axis=1))) for g in segs)
        turns = sum(len(g) for g in segs)
        key = (len(segs), length + _ZZ_TURN_COST_MM * turns)  # retractions first, then length and turns
        if best is None or key < best[0]:
            best = (key, segs)
    return best[1]


def monotone_chains(ring: np.ndarray) -> list[tuple[np.ndarray, np.ndarray]]:
    """Algorithm 3, step 2: split a closed ring ((N, 2), no repeated last vertex) into chains
    monotone in y, each as (ys, xs) increasing in y."""
    ring = np.asarray(ring, float)
    y = ring[:, 1]
    n = len(ring)
    dy = np.sign(np.roll(y, -1) - y)  # direction of edge i -> i+1
    # break at vertices where the y-direction changes (local extrema); flat edges join either side
    nz = dy.copy()
    for i in range(n):  # carry the last non-zero direction over flat edges
        if nz[i] == 0:
            nz[i] = nz[i - 1]
    breaks = [i for i in range(n) if nz[i] != nz[i - 1]]
    if not breaks:
        return []
    chains = []
    for a, b in zip(breaks, breaks[1:] + [breaks[0] + n]):
        idx = np.arange(a, b + 1) % n
        cx, cy = ring[idx, 0], ring[idx, 1]
        if cy[-1] < cy[0]:
            cx, cy = cx[::-1], cy[::-1]
        chains.append((cy, cx))
    return chains


def chain_intersections(chains, ys: np.ndarray) -> list[np.ndarray]:
    """Algorithm 3, step 3: x of every chain crossing at each line y (half-open edge rule).

    Each chain's edge j covers ``[y_j, y_j+1)``, so a chain covers ``[y_first, y_last)`` and a
    vertex inside a chain is counted once. All chains' edges are intersected with all lines at
    once.
    """
    ys = np.asarray(ys, float)
    if not chains:
        return [np.zeros(0) for _ in ys]
    y0 = np.concatenate([cy[:-1] for cy, _ in chains])
    y1 = np.concatenate([cy[1:] for cy, _ in chains])
    x0 = np.concatenate([cx[:-1] for _, cx in chains])
    x1 = np.concatenate([cx[1:] for _, cx in chains])
    rising = y1 > y0  # flat edges never cross a line
    y0, y1, x0, x1 = y0[rising], y1[rising], x0[rising], x1[rising]
    hit = (ys[:, None] >= y0[None, :]) & (ys[:, None] < y1[None, :])
    rows, edges = np.nonzero(hit)
    t = (ys[rows] - y0[edges]) / (y1[edges] - y0[edges])
    xq = x0[edges] + t * (x1[edges] - x0[edges])
    order = np.lexsort((xq, rows))
    rows, xq = rows[order], xq[order]
    bounds = np.searchsorted(rows, np.arange(len(ys) + 1))
    return [xq[bounds[k]:bounds[k + 1]] for k in range(len(ys))]


def _zz_avoid_saddles(ys: np.ndarray, chains, s: float) -> np.ndarray:
    """Move lines off the heights where the region's topology changes (chain ends).

    A line exactly through such a vertex (a horizontal edge, a saddle) cuts the region where
    one interval becomes two, and the sub-paths break needlessly there.
    """
    ends = np.unique(np.concatenate([[cy[0], cy[-1]] for cy, _ in chains])) if chains else np.zeros(0)
    if ends.size == 0:
        return ys
    guard = 0.05 * s
    out = ys.copy()
    for k, y in enumerate(ys):
        d = y - ends
        j = int(np.argmin(np.abs(d)))
        if abs(d[j]) < guard:
            out[k] = ends[j] + (guard if d[j] > 0 else -guard)
    return out


def _zz_valid(xs: np.ndarray, region, y: float) -> bool:
    """Even count, and interval midpoints alternately inside and outside (the thesis' validity check)."""
    if len(xs) % 2:
        return False
    if len(xs) == 0:
        return True
    mids = (xs[:-1] + xs[1:]) / 2
    inside = shapely.contains_xy(region, mids, np.full_like(mids, y))
    expect = np.arange(len(mids)) % 2 == 0
    return bool(np.all(inside == expect))


def _zz_pattern(region, r, s, theta) -> list[np.ndarray]:
    """Lines along ``theta`` over ``region``, sorted into boustrophedon sub-paths (steps 1-5)."""
    c, si = np.cos(theta), np.sin(theta)
    rot = np.array([[c, -si], [si, c]])  # rotated frame: lines along +x
    rings = [np.asarray(region.exterior.coords)[:-1]] + [np.asarray(h.coords)[:-1] for h in region.interiors]
    rings = [ring @ rot for ring in rings]  # world -> rotated (row vectors times rot = R^T p)
    local = shapely.Polygon(rings[0], rings[1:])
    shapely.prepare(local)  # many point-in-polygon checks follow
    ymin, ymax = min(rg[:, 1].min() for rg in rings), max(rg[:, 1].max() for rg in rings)
    height = ymax - ymin
    edge = min(s / 2, height / 2)
    n_lines = 1 if height <= 2 * edge + 1e-12 else int(np.ceil((height - 2 * edge) / s - 1e-9)) + 1
    ys = np.array([ymin + height / 2]) if n_lines == 1 else np.linspace(ymin + edge, ymax - edge, n_lines)
    chains = [ch for rg in rings for ch in monotone_chains(rg)]
    ys = _zz_avoid_saddles(ys, chains, s)
    rows = chain_intersections(chains, ys)
    eps = 1e-7 * max(1.0, height)
    for k, xs in enumerate(rows):
        tries = 0
        while not _zz_valid(xs, local, ys[k]) and tries < 4:  # numerical trouble: use a neighbouring line
            tries += 1
            ys[k] += eps * (-1) ** tries * tries
            xs = chain_intersections(chains, ys[k:k + 1])[0]
        if len(xs) % 2:
            xs = xs[:-1]
        keep = np.repeat(np.diff(xs)[::2] > 1e-9, 2) if len(xs) else np.zeros(0, bool)
        rows[k] = xs[keep]
    world_inside = link_checker(region, 0.02 * r)  # shared with the other patterns and directions

    def inside(a, b) -> bool:
        return world_inside(np.asarray(a) @ rot.T, np.asarray(b) @ rot.T)

    subpaths = _zz_sort(rows, ys, inside)
    return [as_segment(np.asarray(p) @ rot.T) for p in subpaths]


def _zz_sort(rows, ys, inside) -> list[list]:
    """Algorithm 3, step 4 (the thesis' steps 1-5): "in"/"out" points into zigzag sub-paths."""
    intervals = [[(xs[2 * i], xs[2 * i + 1]) for i in range(len(xs) // 2)] for xs in rows]
    used = [[False] * len(iv) for iv in intervals]
    subpaths = []
    while True:
        # step 1: the "in" point of the lowest row with an unvisited interval
        start = next(((j, i) for j in range(len(rows)) for i in range(len(intervals[j])) if not used[j][i]), None)
        if start is None:  # step 2: nothing left
            return subpaths
        j, i = start
        used[j][i] = True
        x_in, x_out = intervals[j][i]
        path = [(x_in, ys[j]), (x_out, ys[j])]  # step 3: in -> out
        at_out = True
        while j + 1 < len(rows):
            # step 4: the closest point of the same group ("out" after "out", "in" after "in") in the next row
            here = path[-1]
            cands = [(abs((iv[1] if at_out else iv[0]) - here[0]), k) for k, iv in enumerate(intervals[j + 1])
                     if not used[j + 1][k]]
            nxt = None
            for _, k in sorted(cands):
                iv = intervals[j + 1][k]
                entry = (iv[1], ys[j + 1]) if at_out else (iv[0], ys[j + 1])
                if inside(here, entry):
                    nxt = k
                    break
            if nxt is None:
                break
            j += 1
            used[j][nxt] = True
            iv = intervals[j][nxt]
            path += [(iv[1], ys[j]), (iv[0], ys[j])] if at_out else [(iv[0], ys[j]), (iv[1], ys[j])]
            at_out = not at_out
        subpaths.append(path)  # step 5: visited points are marked; back to step 1
