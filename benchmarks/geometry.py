"""Geometry core against its peers, side by side in one run.

* polygon area / perimeter / circularity (eqs. 3.2-3.3) against shapely 2;
* pinhole projection with distortion against ``cv2.projectPoints``;
* undistortion (pixel rays) against ``cv2.undistortPoints`` at matched accuracy;
* building the default phantom (texture, residues) once.

Run: ``.venv/bin/python benchmarks/geometry.py`` (or ``make bench``). Prints a table with the
ratio ``peer time / our time`` (above 1: we are faster), and the largest disagreement.
"""

from __future__ import annotations

import cv2
import numpy as np
import shapely

from _timing import best
from toolkit.geometry import (
    Intrinsics,
    circularity,
    invert_transform,
    look_at,
    pixel_rays,
    polygon_area,
    polygon_perimeter,
    project_points,
    undistort_normalized,
)
from toolkit.shapes import serrated_blob


def row(name, ours, peer, peer_name, agree):
    print(f"{name:<38} {ours * 1e3:>10.3f} {peer * 1e3:>10.3f}  {peer / ours:>7.2f}x  {peer_name:<26} {agree:.1e}")


def main():
    cv2.setNumThreads(1)
    print(f"{'task':<38} {'ours ms':>10} {'peer ms':>10}  {'ratio':>8}  {'peer':<26} max |diff|")

    for n in (100, 1000, 5000):
        poly = serrated_blob(4.0, teeth=40, seed=1, max_edge_mm=10.0)
        t = np.linspace(0, 2 * np.pi, n, endpoint=False)
        r = 4 + 0.5 * np.sin(7 * t)
        poly = np.column_stack([r * np.cos(t), r * np.sin(t)])
        t_ours, _ = best(lambda: (polygon_area(poly), polygon_perimeter(poly), circularity(poly)), repeat=7, number=50)
        ours = (polygon_area(poly), polygon_perimeter(poly), circularity(poly))

        def peer():
            p = shapely.Polygon(poly)
            a, length = p.area, p.length
            return a, length, 4 * np.pi * a / length**2

        t_peer, _ = best(peer, repeat=7, number=50)
        theirs = peer()
        row(f"area+perimeter+circularity, {n} vertices", t_ours, t_peer, "shapely.Polygon", max(abs(a - b) for a, b in zip(ours, theirs)))

    K = Intrinsics(520.0, 520.0, 299.5, 299.5, (-0.21, 0.05, 0.001, -0.0015, 0.01))
    T = look_at([1.0, 2.0, 12.0], [0.0, 0.0, -6.0])
    rng = np.random.default_rng(0)
    pts = np.column_stack([rng.uniform(-6, 6, 360_000), rng.uniform(-6, 6, 360_000), rng.uniform(-7, -5, 360_000)])
    cam_from_world = invert_transform(T)
    rvec, _ = cv2.Rodrigues(cam_from_world[:3, :3])
    t_ours, _ = best(lambda: project_points(pts, T, K), repeat=7)
    ours = project_points(pts, T, K)
    t_peer, _ = best(lambda: cv2.projectPoints(pts, rvec, cam_from_world[:3, 3], K.matrix, K.dist_coeffs), repeat=7)
    theirs = cv2.projectPoints(pts, rvec, cam_from_world[:3, 3], K.matrix, K.dist_coeffs)[0]
    row("project 360k points (600x600 frame)", t_ours, t_peer, "cv2.projectPoints", np.abs(ours - theirs.reshape(-1, 2)).max())

    px = rng.uniform(0, 600, (360_000, 2))
    norm = (px - [K.cx, K.cy]) / [K.fx, K.fy]
    crit = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-12)
    t_ours, _ = best(lambda: undistort_normalized(norm, K.distortion), repeat=3)
    ours = undistort_normalized(norm, K.distortion)
    t_peer, _ = best(lambda: cv2.undistortPoints(px.reshape(-1, 1, 2), K.matrix, K.dist_coeffs, None, None, None, crit), repeat=3)
    theirs = cv2.undistortPoints(px.reshape(-1, 1, 2), K.matrix, K.dist_coeffs, None, None, None, crit)
    ok = np.isfinite(ours).all(axis=1)
    row("undistort 360k pixels (to 1e-12)", t_ours, t_peer, "cv2.undistortPoints(iter)", np.abs(ours[ok] - theirs.reshape(-1, 2)[ok]).max())
    t_rays, _ = best(lambda: pixel_rays(px, T, K), repeat=3)
    print(f"{'pixel_rays for a 600x600 frame':<38} {t_rays * 1e3:>10.3f}")

    from toolkit.phantom import Phantom, load_phantom

    spec = load_phantom("default").spec
    t_build, _ = best(lambda: Phantom(spec), repeat=3)
    print(f"{'build the default phantom':<38} {t_build * 1e3:>10.1f}")


if __name__ == "__main__":
    main()
