"""Complete coverage: the conservative raster of what the tool swept, rest passes for what it missed,
and the plane figures the surgeon compares."""

from __future__ import annotations

import copy
import math

import cv2
import numba
import numpy as np

from .segments import as_segment, links_inside
from .targets import polygons

__all__ = ["CoverageContext", "INSCRIBED", "cells_enclosing_circle", "complete_coverage", "edge_offset", "greedy_discs", "grid_pixel",
           "plane_figures"]

# Shapely buffers approximate circles by inscribed polygons; a checker using quad_segs = 8 (32-gon)
# sees a disc of this relative inscribed radius. Planning against it keeps coverage >= 99.5 % for
# any checker at quad_segs >= 8.
INSCRIBED = math.cos(math.pi / 32)


def grid_pixel(tool_radius: float) -> float:
    """Pixel size [mm] of the coverage raster."""
    return min(0.03, tool_radius / 30.0)


def edge_offset(tool_radius: float) -> float:
    """How far inside the outline a pass must run for its disc to reach the outline, as the
    conservative coverage raster sees it: the inscribed radius less four raster pixels (the
    raster's margins: target pixels touching the outline, drawn discs 1.5 px short). Passes
    that follow the contour use this, so the disc overlaps the outline by about 0.13 mm."""
    return tool_radius * INSCRIBED - 4.0 * grid_pixel(tool_radius)


def plane_figures(segments, region, tool_radius: float, *, pixel_mm: float = 0.05) -> tuple[float, float]:
    """(share of ``region`` swept by the disc on the plane, healthy area swept outside it [mm^2]).

    Measured on a raster of about ``pixel_mm`` (the path drawn with round caps and joins as thick
    as the disc, the region filled; the pixel is adjusted so the radius is a whole number of
    them), which is good to about a pixel along the edges: these are the figures the surgeon
    compares, not the coverage guarantee.
    """
    radius_px = max(1, int(round(tool_radius / float(pixel_mm))))
    px = tool_radius / radius_px
    xmin, ymin, xmax, ymax = region.bounds
    pad = tool_radius + 2 * px
    for seg in segments:
        xmin, ymin = min(xmin, seg[:, 0].min()), min(ymin, seg[:, 1].min())
        xmax, ymax = max(xmax, seg[:, 0].max()), max(ymax, seg[:, 1].max())
    x0, y0 = xmin - pad, ymin - pad
    w, h = int(np.ceil((xmax - xmin + 2 * pad) / px)), int(np.ceil((ymax - ymin + 2 * pad) / px))

    def fixed(xy):
        return np.rint(np.column_stack([(xy[:, 0] - x0) / px - 0.5, (xy[:, 1] - y0) / px - 0.5]) * 16).astype(np.int32)

    inside = np.zeros((h, w), np.uint8)
    for part in polygons(region):
        cv2.fillPoly(inside, [fixed(np.asarray(part.exterior.coords))], 1, cv2.LINE_8, 4)
        for hole in part.interiors:
            cv2.fillPoly(inside, [fixed(np.asarray(hole.coords))], 0, cv2.LINE_8, 4)
    # OpenCV draws a line of odd thickness 2R - 1 as the pixels whose centres are within about
    # R - 1/2 of it, with round caps: within 0.3 % of the disc's exact swept area at R = 30
    swept = np.zeros((h, w), np.uint8)
    thickness = 2 * radius_px - 1
    for seg in segments:
        pts = fixed(seg)
        if len(pts) > 1:
            cv2.polylines(swept, [pts], False, 1, thickness, cv2.LINE_8, 4)
        else:
            cv2.circle(swept, (int(pts[0, 0]), int(pts[0, 1])), 8 * thickness, 1, -1, cv2.LINE_8, 4)
    n_in = int(np.count_nonzero(inside))
    covered = int(np.count_nonzero(swept & inside))
    outside = int(np.count_nonzero(swept)) - covered
    return (covered / n_in if n_in else 0.0), outside * px * px


class CoverageContext:
    """What every pattern's rest passes share for one target: its raster and its depth map.

    ``plan_residue`` builds one per residue so the three patterns do not rebuild them.
    """

    def __init__(self, target, tool_radius: float):
        self.target = target
        self.tool_radius = tool_radius
        self.template = _CoverageGrid(target, tool_radius)
        self._depth = None

    def grid(self) -> "_CoverageGrid":
        g = copy.copy(self.template)
        g.covered = np.zeros_like(self.template.covered)
        return g

    @property
    def depth_map(self) -> np.ndarray:
        """Signed distance into the tumor [mm] per raster pixel (negative outside)."""
        if self._depth is None:  # on a raster 3x coarser: it only ranks where to put a spot
            g = self.template
            mask = cv2.resize(g.target.astype(np.uint8), ((g.w + 2) // 3, (g.h + 2) // 3),
                              interpolation=cv2.INTER_NEAREST)
            coarse = (cv2.distanceTransform(mask, cv2.DIST_L2, 3)
                      - cv2.distanceTransform(1 - mask, cv2.DIST_L2, 3)) * (3 * g.px)
            self._depth = cv2.resize(coarse, (g.w, g.h), interpolation=cv2.INTER_LINEAR)
        return self._depth

    def links_inside(self, starts, ends) -> np.ndarray:
        """Do the tool-down moves starts[k] -> ends[k] stay inside the tumor?"""
        return links_inside(self.target, 0.05 * self.tool_radius, starts, ends)


class _CoverageGrid:
    """A conservative raster of what the tool has swept, to find what it missed.

    Target pixels are those touching the target (pixel centres inside, dilated by one pixel);
    a pixel counts as swept only when all of it lies within the inscribed tool radius. So the
    raster never reports coverage that the exact geometry would not confirm.
    """

    def __init__(self, target, tool_radius: float, pixel_mm: float | None = None):
        self.r_eff = tool_radius * INSCRIBED
        self.px = float(pixel_mm or grid_pixel(tool_radius))
        xmin, ymin, xmax, ymax = target.bounds
        pad = tool_radius + 3 * self.px
        self.x0, self.y0 = xmin - pad, ymin - pad
        self.w = int(math.ceil((xmax - xmin + 2 * pad) / self.px))
        self.h = int(math.ceil((ymax - ymin + 2 * pad) / self.px))
        inside = np.zeros((self.h, self.w), np.uint8)
        for part in polygons(target):
            cv2.fillPoly(inside, [self._fixed(np.asarray(part.exterior.coords))], 1, cv2.LINE_8, 4)
            for hole in part.interiors:
                cv2.fillPoly(inside, [self._fixed(np.asarray(hole.coords))], 0, cv2.LINE_8, 4)
        self.target = cv2.dilate(inside, np.ones((3, 3), np.uint8)).astype(bool)
        self.covered = np.zeros((self.h, self.w), np.uint8)
        self.draw_radius_px = self.r_eff / self.px - 1.5  # margin: pixel half-diagonal + rasterisation
        if self.draw_radius_px < 2:
            raise ValueError(f"tool_radius {tool_radius:g} mm is too small for the coverage raster")

    def _fixed(self, xy: np.ndarray) -> np.ndarray:
        """Fixed-point (4 fractional bits) pixel coordinates with pixel centres at integers."""
        col = (xy[:, 0] - self.x0) / self.px - 0.5
        row = (xy[:, 1] - self.y0) / self.px - 0.5
        return np.rint(np.column_stack([col, row]) * 16).astype(np.int32)

    def centres(self, rows, cols) -> np.ndarray:
        return np.column_stack([self.x0 + (cols + 0.5) * self.px, self.y0 + (rows + 0.5) * self.px])

    def add(self, segments) -> None:
        thick = max(1, int(2 * self.draw_radius_px))
        radius = int(self.draw_radius_px * 16)
        for seg in segments:
            pts = self._fixed(seg)
            if len(pts) == 1:
                cv2.circle(self.covered, tuple(int(v) for v in pts[0]), radius, 1, -1, cv2.LINE_8, 4)
            else:
                cv2.polylines(self.covered, [pts], False, 1, thick, cv2.LINE_8, 4)
                for p in (pts[0], pts[-1]):  # round caps of exactly the drawn radius
                    cv2.circle(self.covered, tuple(int(v) for v in p), radius, 1, -1, cv2.LINE_8, 4)

    def missing(self) -> np.ndarray:
        return self.target & (self.covered == 0)


_SPOT_ANGLES = np.linspace(0, 2 * np.pi, 12, endpoint=False)
_SPOT_RING = np.vstack([[0.0, 0.0]] + [f * np.column_stack([np.cos(_SPOT_ANGLES), np.sin(_SPOT_ANGLES)])
                                        for f in (0.5, 0.95)])


@numba.njit(cache=True)
def _hull_of_cells(rows, cols):
    """Indices of the convex hull of raster cells sorted by (row, col) (Andrew's monotone chain,
    exact on the integer coordinates; collinear cells dropped)."""
    n = len(rows)
    if n < 3:
        return np.arange(n)
    hull = np.empty(2 * n, np.int64)
    k = 0
    for sweep in range(2):
        start = k
        for t in range(n):
            i = t if sweep == 0 else n - 1 - t
            while k >= start + 2:
                a, b = hull[k - 2], hull[k - 1]
                cross = ((rows[b] - rows[a]) * (cols[i] - cols[a]) - (cols[b] - cols[a]) * (rows[i] - rows[a]))
                if cross > 0:
                    break
                k -= 1
            hull[k] = i
            k += 1
        k -= 1  # the last point of each sweep starts the other
    return hull[:max(k, 1)]


@numba.njit(cache=True)
def _enclosing_circle(xs, ys):
    """The smallest circle holding all points (Welzl's incremental algorithm; for a hull's few points)."""
    cx, cy, r2 = xs[0], ys[0], 0.0
    eps = 1e-12
    for i in range(1, len(xs)):
        if (xs[i] - cx) ** 2 + (ys[i] - cy) ** 2 <= r2 + eps:
            continue
        cx, cy, r2 = xs[i], ys[i], 0.0
        for j in range(i):
            if (xs[j] - cx) ** 2 + (ys[j] - cy) ** 2 <= r2 + eps:
                continue
            cx, cy = 0.5 * (xs[i] + xs[j]), 0.5 * (ys[i] + ys[j])
            r2 = (xs[i] - cx) ** 2 + (ys[i] - cy) ** 2
            for m in range(j):
                if (xs[m] - cx) ** 2 + (ys[m] - cy) ** 2 <= r2 + eps:
                    continue
                ax, ay = xs[j] - xs[i], ys[j] - ys[i]  # circumcircle of i, j, m
                bx, by = xs[m] - xs[i], ys[m] - ys[i]
                d = 2.0 * (ax * by - ay * bx)
                if d == 0.0:
                    continue
                a2, b2 = ax * ax + ay * ay, bx * bx + by * by
                ux, uy = (by * a2 - ay * b2) / d, (ax * b2 - bx * a2) / d
                cx, cy, r2 = xs[i] + ux, ys[i] + uy, ux * ux + uy * uy
    return cx, cy


def cells_enclosing_circle(rows, cols, px: float = 1.0, origin=(0.0, 0.0)) -> tuple[np.ndarray, float]:
    """(centre, radius) of the smallest circle through the centres of raster cells, as the rest
    passes' spot placement computes it (the hull of the cells, then Welzl's algorithm).

    Cell (row, col) has its centre at ``origin + ((col + 0.5) px, (row + 0.5) px)``.

    Examples
    --------
    >>> centre, radius = cells_enclosing_circle([0, 0, 2], [0, 2, 0])
    >>> centre.tolist(), round(radius, 6)
    ([1.5, 1.5], 1.414214)
    """
    r, c = np.asarray(rows, np.int64).ravel(), np.asarray(cols, np.int64).ravel()
    if len(r) == 0 or len(r) != len(c):
        raise ValueError(f"rows and cols must be non-empty and of one length, got {len(r)} and {len(c)}")
    order = np.lexsort((c, r))
    r, c = r[order], c[order]
    idx = _hull_of_cells(r, c)
    xs = origin[0] + (c[idx] + 0.5) * px
    ys = origin[1] + (r[idx] + 0.5) * px
    cx, cy = _enclosing_circle(xs, ys)
    return np.array([cx, cy]), float(np.sqrt(np.max((xs - cx) ** 2 + (ys - cy) ** 2)))


@numba.njit(cache=True)
def _root(parent, i):
    while parent[i] != i:
        parent[i] = parent[parent[i]]  # path halving
        i = parent[i]
    return i


@numba.njit(cache=True)
def _label_cells(rows, cols, h, w):
    """8-connected regions of raster cells given in raster order (sorted by row, then column).

    Returns (label of each cell, 0 for the region of the first cell, 1 for the next region met
    in raster order, ...; each region's area, width and height in cells). Union-find over the
    cells alone: the missed cells are a few thousand of a raster of ~10^5 pixels.
    """
    n = len(rows)
    parent = np.arange(n)
    row_start = 0  # first cell of this row
    prev_start, prev_end = 0, 0  # the cells of the row above (empty when that row has none)
    p = 0
    for i in range(n):
        r, c = rows[i], cols[i]
        if i == 0 or r != rows[i - 1]:
            if i > 0 and rows[i - 1] == r - 1:
                prev_start, prev_end = row_start, i
            else:
                prev_start, prev_end = i, i
            row_start, p = i, prev_start
        neighbours = 0
        if i > row_start and cols[i - 1] == c - 1:  # left
            neighbours = 1
        while p < prev_end and cols[p] < c - 1:  # the row above, from column c - 1 (p only moves on)
            p += 1
        q = p
        while True:
            if neighbours == 1:
                j = i - 1
                neighbours = 0
            elif q < prev_end and cols[q] <= c + 1:  # above left, above, above right
                j = q
                q += 1
            else:
                break
            a, b = _root(parent, i), _root(parent, j)
            if a != b:
                parent[max(a, b)] = min(a, b)  # the root is the region's first cell
    label = np.empty(n, np.int64)
    of_root = np.full(n, -1, np.int64)
    k = 0
    for i in range(n):
        root = _root(parent, i)
        if of_root[root] < 0:
            of_root[root] = k
            k += 1
        label[i] = of_root[root]
    area = np.zeros(k, np.int64)
    r0, r1 = np.full(k, h, np.int64), np.full(k, -1, np.int64)
    c0, c1 = np.full(k, w, np.int64), np.full(k, -1, np.int64)
    for i in range(n):
        q = label[i]
        area[q] += 1
        r0[q], r1[q] = min(r0[q], rows[i]), max(r1[q], rows[i])
        c0[q], c1[q] = min(c0[q], cols[i]), max(c1[q], cols[i])
    return label, area, c1 - c0 + 1, r1 - r0 + 1


@numba.njit(cache=True)
def _spot_centres(rows, cols, starts, ends, x0, y0, px, reach, ring, depth):
    """One disc centre per missed region (the cells ``rows[s:e], cols[s:e]`` for each start s and
    end e), placed as deep inside the target (``depth`` raster) as the slack allows; NaN where
    the region fits in no disc of radius ``reach``."""
    out = np.full((len(starts), 2), np.nan)
    h, w = depth.shape
    for k in range(len(starts)):
        s, e = starts[k], ends[k]
        idx = _hull_of_cells(rows[s:e], cols[s:e]) + s  # the farthest cell from any centre is a hull vertex
        xs = x0 + (cols[idx] + 0.5) * px
        ys = y0 + (rows[idx] + 0.5) * px
        cx, cy = _enclosing_circle(xs, ys)
        rho = np.sqrt(np.max((xs - cx) ** 2 + (ys - cy) ** 2))
        if rho > reach:
            continue
        best = -np.inf
        for c in range(len(ring)):  # the centre, and two rings of 12 around it
            qx, qy = cx + (reach - rho) * ring[c, 0], cy + (reach - rho) * ring[c, 1]
            if np.max((xs - qx) ** 2 + (ys - qy) ** 2) > reach * reach:
                continue
            col = min(max(int(np.floor((qx - x0) / px)), 0), w - 1)
            row = min(max(int(np.floor((qy - y0) / px)), 0), h - 1)
            if depth[row, col] > best:
                best = depth[row, col]
                out[k, 0], out[k, 1] = qx, qy
    return out


def greedy_discs(pts: np.ndarray, reach: float, depth_of, px: float, max_points: int = 600,
                 max_candidates: int = 150) -> list[np.ndarray]:
    """Greedy set cover of the pixel centres ``pts`` by discs of radius ``reach``.

    Each step takes the candidate covering most of what is left, the deepest inside the tumor
    on ties. The pixels are thinned to a coarser grid first; the discs are shrunk by that grid's
    half-diagonal, so covering the thinned points covers every pixel.
    """
    stride = max(1, int(np.ceil(np.sqrt(len(pts) / max_points))))
    if stride > 1:
        cell = np.floor(pts / (stride * px)).astype(np.int64)
        cell -= cell.min(axis=0)
        key = cell[:, 0] * (int(cell[:, 1].max()) + 1) + cell[:, 1]  # one integer per coarse cell
        first = np.full(int(key.max()) + 1, len(key))
        np.minimum.at(first, key, np.arange(len(key)))  # the first point of each cell, without sorting
        pts = pts[np.sort(first[first < len(key)])]
        reach = reach - stride * px * 0.71
    cand = pts[np.linspace(0, len(pts) - 1, min(len(pts), max_candidates)).astype(int)]
    depth = depth_of(cand)
    d2 = (cand[:, None, 0] - pts[None, :, 0]) ** 2 + (cand[:, None, 1] - pts[None, :, 1]) ** 2
    within = (d2 <= reach * reach).astype(np.float32)
    left = np.ones(len(pts), np.float32)
    centres = []
    while left.any():
        gain = within @ left
        if gain.max() < 0.5:  # what is left is out of every candidate's reach: centre a disc on it
            k = int(np.flatnonzero(left)[0])
            centres.append(pts[k])
            left *= ((pts[:, 0] - pts[k, 0]) ** 2 + (pts[:, 1] - pts[k, 1]) ** 2 > reach * reach)
            continue
        best = np.flatnonzero(gain >= gain.max() - 0.5)
        pick = best[int(np.argmax(depth[best]))]
        centres.append(cand[pick])
        left *= 1.0 - within[pick]
    return centres


@numba.njit(cache=True)
def _nearest_first(pts, x, y):
    """Visiting order of ``pts`` from (x, y), always to the nearest point not yet visited (the
    first of equals)."""
    n = len(pts)
    left = np.ones(n, np.bool_)
    order = np.empty(n, np.int64)
    for k in range(n):
        best, pick = np.inf, -1
        for i in range(n):
            if left[i]:
                d2 = (pts[i, 0] - x) ** 2 + (pts[i, 1] - y) ** 2
                if d2 < best:
                    best, pick = d2, i
        left[pick] = False
        order[k] = pick
        x, y = pts[pick, 0], pts[pick, 1]
    return order


def _chain(centres, links_ok, start, max_link: float) -> list[np.ndarray]:
    """Order disc centres nearest-first; join neighbours whose link is short and stays inside the
    tumor (``links_ok(starts, ends)``, vectorised).

    Longer hops retract instead: dragging the tool over treated tissue costs more time than a
    retraction beyond a few millimetres.
    """
    pts = np.asarray(centres, float).reshape(-1, 2)
    if len(pts) == 0:
        return []
    pos = np.asarray(start, float).reshape(2) if start is not None else pts[0]
    walk = pts[_nearest_first(pts, pos[0], pos[1])]
    join = np.hypot(*(walk[1:] - walk[:-1]).T) <= max_link
    join[join] = links_ok(walk[:-1][join], walk[1:][join])
    cuts = np.flatnonzero(~join) + 1
    return [as_segment(s) for s in np.split(walk, cuts)]


def complete_coverage(segments, target, tool_radius: float, *, max_rounds: int = 8,
                      tolerance: float = 5e-4, context: CoverageContext | None = None) -> list[np.ndarray]:
    """Append rest passes until the tool has swept the whole target (complete coverage).

    Each missed region that fits in one tool disc gets one spot, placed as deep inside the
    tumor as possible so that little healthy tissue is swept. Larger missed regions (tendrils
    narrower than the tool, sharp corners) get a greedy set of discs, chained into tool-down
    segments wherever the move between them stays inside the tumor. Specks of the conservative
    raster adding up to less than ``tolerance`` of the target's area are left alone (the exact
    geometry almost always covers them); coverage stays above 1 - ``tolerance``.
    """
    if context is not None and not isinstance(context, CoverageContext):
        raise TypeError(f"context must be a CoverageContext or None, got {type(context).__name__}")
    segments = [as_segment(s) for s in segments if len(s)]
    ctx = context if context is not None else CoverageContext(target, tool_radius)
    grid = ctx.grid()
    grid.add(segments)
    reach = grid.r_eff - 0.75 * grid.px

    def depth_of(points: np.ndarray) -> np.ndarray:
        """Signed distance into the tumor [mm] (negative outside), from the raster."""
        col = np.clip(np.floor((points[:, 0] - grid.x0) / grid.px).astype(int), 0, grid.w - 1)
        row = np.clip(np.floor((points[:, 1] - grid.y0) / grid.px).astype(int), 0, grid.h - 1)
        return ctx.depth_map[row, col]

    allowed = tolerance * target.area / grid.px**2  # pixels that may stay unswept
    for _ in range(max_rounds):
        miss = grid.missing()
        if np.count_nonzero(miss) <= allowed:  # nothing, or specks that may stay: no need to label them
            break
        cells = cv2.findNonZero(miss.view(np.uint8)).reshape(-1, 2)  # (x, y) in raster order
        rows, cols = cells[:, 1].astype(np.int64), cells[:, 0].astype(np.int64)
        lab, areas, widths, heights = _label_cells(rows, cols, grid.h, grid.w)
        order = np.argsort(-areas)
        tail = np.cumsum(areas[order][::-1])[::-1]  # pixels in this region and all smaller ones
        todo = order[tail > allowed]
        if todo.size == 0:
            break
        by_label = np.argsort(lab, kind="stable")  # cells of each region together, in raster order
        rows, cols, lab = rows[by_label], cols[by_label], lab[by_label]
        starts, ends = np.searchsorted(lab, todo), np.searchsorted(lab, todo, side="right")
        # a region wider than a disc's diameter fits in no disc: straight to the set cover
        fits = (np.maximum(widths[todo], heights[todo]) - 1) * grid.px <= 2 * reach
        spots = _spot_centres(rows, cols, starts[fits], ends[fits], grid.x0, grid.y0, grid.px, reach,
                              _SPOT_RING, ctx.depth_map)
        spot_of = dict(zip(np.flatnonzero(fits).tolist(), spots))
        centres_all: list[np.ndarray] = []
        for i in range(len(todo)):
            spot = spot_of.get(i)
            if spot is not None and not np.isnan(spot[0]):
                centres_all.append(spot)
            else:
                sl = slice(starts[i], ends[i])
                centres_all.extend(greedy_discs(grid.centres(rows[sl], cols[sl]), reach, depth_of, grid.px))
        end = segments[-1][-1] if segments else None
        rest = _chain(centres_all, ctx.links_inside, end, 2.0 * tool_radius)
        grid.add(rest)
        segments.extend(rest)
    return segments
