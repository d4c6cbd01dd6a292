"""Ray-surface intersection, thesis Algorithm 6, vectorised over every ray of a frame.

A tumor pixel's ray (eq. 4.16) starts at the camera centre p1, which is above the surface, and
reaches the rim plane z = 0 at p2. With g(p) = p_z - f(p_x, p_y), the height of a point above
the surface:

- **case B** (g(p1) and g(p2) of the same sign, Fig. 4.13b): p1 <- p2, and p2 slides along the
  ray to the height of the surface under it, z = f(p2_x, p2_y), until g changes sign or vanishes;
- **case A** (opposite signs, Fig. 4.13a): p1 and p2 close in from both sides. The thesis halves
  the bracket each time (``method="bisection"``). The default, ``"false_position"``, places the
  new point where the straight line through g(p1) and g(p2) crosses zero (the Illinois variant,
  which never stalls), so the bracket collapses in a handful of iterations instead of ~40.

Both loops are bounded. A ray that points away from the surface, leaves the surface model's
rectangle, or does not converge within ``max_iter`` comes back as NaN: misses are reported,
never invented.
"""

from __future__ import annotations

import numpy as np

from .._validate import as_finite_float, as_int, as_points

__all__ = ["intersect_rays"]


def intersect_rays(surface, origins, directions, *, max_iter: int = 60, tol_mm: float = 1e-6,
                   method: str = "false_position") -> np.ndarray:
    """Where rays ``origins + t * directions`` (t > 0) first meet the surface z = f(x, y).

    Parameters
    ----------
    surface : Surface or object with ``height(x, y)``
        The surface model (NaN outside its domain).
    origins, directions : (N, 3) array_like
        Ray starts (camera centres) and directions (any length) [mm].
    max_iter : int
        Most iterations per ray, case B and case A together.
    tol_mm : float
        Converged when |p_z - f(p_x, p_y)| < tol_mm [mm].
    method : {"false_position", "bisection"}
        Case A's update (see the module notes); "bisection" is Algorithm 6 as published.

    Returns
    -------
    (N, 3) ndarray
        Intersection points; NaN rows for rays that miss.

    Examples
    --------
    >>> class Plane:  # z = -2 everywhere
    ...     def height(self, x, y):
    ...         return np.full(np.shape(x), -2.0)
    >>> intersect_rays(Plane(), [[0.0, 0.0, 5.0], [0.0, 0.0, 5.0]], [[1.0, 0.0, -1.0], [0.0, 0.0, 1.0]]).tolist()
    [[7.0, 0.0, -2.0], [nan, nan, nan]]
    """
    o = as_points(origins, "origins", dim=3)
    d = as_points(directions, "directions", dim=3)
    if o.shape != d.shape:
        raise ValueError(f"origins and directions must have the same shape, got {o.shape} and {d.shape}")
    if method not in ("false_position", "bisection"):
        raise ValueError(f"method must be 'false_position' or 'bisection', got {method!r}")
    tol = as_finite_float(tol_mm, "tol_mm")
    max_iter = as_int(max_iter, "max_iter", min=1)
    n = len(o)
    out = np.full((n, 3), np.nan)
    if n == 0:
        return out

    def g_of(t, idx):
        p = o[idx] + t[:, None] * d[idx]
        return p[:, 2] - surface.height(p[:, 0], p[:, 1]), p

    dz = d[:, 2]
    idx = np.nonzero(dz < -1e-12)[0]  # rays that go down; the rest cannot meet the cavity
    t1 = np.zeros(len(idx))
    g1, _ = g_of(t1, idx)
    keep = np.isfinite(g1) & (g1 > 0)  # p1 must be above the surface
    idx, t1, g1 = idx[keep], t1[keep], g1[keep]
    t2 = -o[idx, 2] / dz[idx]  # p2: the ray on the rim plane z = 0
    t2 = np.maximum(t2, 1e-9)
    g2, p2 = g_of(t2, idx)

    done = np.isfinite(g2) & (np.abs(g2) < tol)
    out[idx[done]] = p2[done]
    active = np.isfinite(g2) & ~done
    idx, t1, g1, t2, g2 = idx[active], t1[active], g1[active], t2[active], g2[active]
    prev_a = np.zeros(len(idx), bool)  # Illinois bookkeeping: was the last step a case-A step?

    for _ in range(max_iter):
        if len(idx) == 0:
            break
        case_b = np.sign(g1) == np.sign(g2)
        t_new = np.empty_like(t1)
        if case_b.any():
            # slide p2 to the height of the surface under it: z = f(p2_x, p2_y) on the ray
            i = idx[case_b]
            p = o[i] + t2[case_b, None] * d[i]
            z_s = surface.height(p[:, 0], p[:, 1])
            t_new[case_b] = (z_s - o[i, 2]) / d[i, 2]
        a = ~case_b
        if a.any():
            if method == "bisection":
                t_new[a] = 0.5 * (t1[a] + t2[a])
            else:
                den = g2[a] - g1[a]
                t_fp = t2[a] - g2[a] * (t2[a] - t1[a]) / np.where(den == 0, 1.0, den)
                t_new[a] = np.where(den == 0, 0.5 * (t1[a] + t2[a]), t_fp)
        g_new, p_new = g_of(t_new, idx)
        bad = ~np.isfinite(g_new) | (t_new <= 0)
        conv = ~bad & (np.abs(g_new) < tol)
        out[idx[conv]] = p_new[conv]

        # update the pairs (case B: p1 <- p2, p2 <- new; case A: keep the bracket)
        nt1, ng1, nt2, ng2 = t1.copy(), g1.copy(), t_new, g_new
        if case_b.any():
            nt1[case_b], ng1[case_b] = t2[case_b], g2[case_b]
        if a.any():
            # the new point replaces the end with its sign; the other end is kept as p1
            same_as_2 = np.sign(g_new[a]) == np.sign(g2[a])
            keep_t = np.where(same_as_2, t1[a], t2[a])
            keep_g = np.where(same_as_2, g1[a], g2[a])
            if method == "false_position":
                # Illinois: an end kept twice in a row (p1 again, after a case-A step) counts half
                keep_g = np.where(same_as_2 & prev_a[a], 0.5 * keep_g, keep_g)
            nt1[a], ng1[a] = keep_t, keep_g
        t1, g1, t2, g2, prev_a = nt1, ng1, nt2, ng2, a
        live = ~bad & ~conv
        idx, t1, g1, t2, g2, prev_a = idx[live], t1[live], g1[live], t2[live], g2[live], prev_a[live]
    return out
