"""The compiled per-pixel kernel of the SFE renderer: ray casting, shading and texturing in one pass.

Each pixel's ray (eq. 4.16) is intersected with the height field by Newton's method on the ray
parameter, starting on the rim plane z = 0 (the ray-surface problem of thesis Algorithm 6).
Then the surface is shaded by the SFE's own light (Lambertian with a distance falloff, plus
the specular glints of a wet film) and the texture is sampled bilinearly. One parallel loop
over the rows does it all, with no temporary images: this is what makes a 600x600 frame cost
a few milliseconds instead of the 50 of the vectorised version.
"""

from __future__ import annotations

import math

import numba
import numpy as np

__all__ = ["cast_and_shade"]


@numba.njit(inline="always", error_model="numpy")
def _rc_bilinear_zg(zg, mx, my):
    """Height and gradient at grid coordinates (mx, my); NaN off the grid (a constant NaN border)."""
    h, w = zg.shape[0], zg.shape[1]
    if not (mx >= 0.0 and my >= 0.0):
        return np.nan, np.nan, np.nan
    i, j = int(my), int(mx)
    if i + 1 >= h or j + 1 >= w:
        return np.nan, np.nan, np.nan
    fy, fx = my - i, mx - j
    w00, w01, w10, w11 = (1 - fy) * (1 - fx), (1 - fy) * fx, fy * (1 - fx), fy * fx
    z = w00 * zg[i, j, 0] + w01 * zg[i, j + 1, 0] + w10 * zg[i + 1, j, 0] + w11 * zg[i + 1, j + 1, 0]
    gx = w00 * zg[i, j, 1] + w01 * zg[i, j + 1, 1] + w10 * zg[i + 1, j, 1] + w11 * zg[i + 1, j + 1, 1]
    gy = w00 * zg[i, j, 2] + w01 * zg[i, j + 1, 2] + w10 * zg[i + 1, j, 2] + w11 * zg[i + 1, j + 1, 2]
    return z, gx, gy


@numba.njit(inline="always", error_model="numpy")
def _rc_reflect(i, n):
    """OpenCV's BORDER_REFLECT_101 index."""
    if n == 1:
        return 0
    period = 2 * n - 2
    i = i % period
    if i < 0:
        i += period
    return i if i < n else period - i


@numba.njit(parallel=True, cache=True, error_model="numpy")
def cast_and_shade(origin, R, cam, disc, zg, grid_x0, grid_y0, inv_spacing, tex, tex_x0, tex_y1, ppm,
                   iterations, ambient, reference_mm, shininess, wet_glint, want_specular):
    """Render one view.

    Parameters
    ----------
    origin : (3,) float64
        Camera centre in the world [mm].
    R : (3, 3) float64
        ``world_from_camera`` rotation.
    cam : (H, W, 3) float32
        Camera-frame ray per pixel (z = 1).
    disc : (H, W) bool
        Pixels inside the field of view.
    zg : (Ny, Nx, 3) float32
        Height field: height, d/dx, d/dy on a grid starting at (grid_x0, grid_y0).
    tex : (Ty, Tx, 3) uint8
        Texture; pixel (col, row) centre at x = tex_x0 + (col + 0.5) / ppm, y = tex_y1 - (row + 0.5) / ppm.
    iterations : int
        At most this many Newton steps per ray. A ray starts where it meets the tangent plane
        of its row neighbour's hit, so most converge (steps below 10 nm) in one or two.
    ambient, reference_mm, shininess : float
        Shading (see ``render_view``).
    wet_glint : bool
        Add the specular glint to the colour (a wet frame).
    want_specular : bool
        Compute the specular intensity (wet and fluorescence frames).

    Returns
    -------
    colour : (H, W, 3) float32
        Shaded colour, 0 where the ray misses (not clipped).
    xyz : (H, W, 3) float32
        The hit point in the world [mm]; NaN where the ray misses.
    t : (H, W) float32
        Ray parameter of the hit (depth along the optical axis) [mm]; NaN where the ray misses.
    hit : (H, W) bool
    specular : (H, W) float32
    """
    h, w = cam.shape[0], cam.shape[1]
    ty, tx = tex.shape[0], tex.shape[1]
    colour = np.zeros((h, w, 3), np.float32)
    xyz = np.empty((h, w, 3), np.float32)
    tout = np.empty((h, w), np.float32)
    hit = np.zeros((h, w), np.bool_)
    specular = np.zeros((h, w), np.float32)
    o0, o1, o2 = origin[0], origin[1], origin[2]
    glint_floor = 1.0 - 25.0 / shininess
    for r in numba.prange(h):
        have_prev = False  # the last hit in this row, and the wall's tangent plane there
        px_ = py_ = pz_ = pgx = pgy = 0.0
        for c in range(w):
            tout[r, c] = np.nan
            xyz[r, c, 0] = np.nan
            xyz[r, c, 1] = np.nan
            xyz[r, c, 2] = np.nan
            if not disc[r, c]:
                have_prev = False
                continue
            cx, cy, cz = cam[r, c, 0], cam[r, c, 1], cam[r, c, 2]
            dx = R[0, 0] * cx + R[0, 1] * cy + R[0, 2] * cz
            dy = R[1, 0] * cx + R[1, 1] * cy + R[1, 2] * cz
            dz = R[2, 0] * cx + R[2, 1] * cy + R[2, 2] * cz
            if not dz < -1e-6:
                have_prev = False
                continue
            t = o2 / -dz  # start on the rim plane z = 0 ...
            if have_prev:  # ... or where the ray meets the neighbour's tangent plane: one step for free
                den = dz - (pgx * dx + pgy * dy)
                if den < -1e-4:
                    t = (pz_ + pgx * (o0 - px_) + pgy * (o1 - py_) - o2) / den
            ok = False
            g = dg = step = 0.0
            zs = gx = gy = 0.0
            for _ in range(iterations):
                zs, gx, gy = _rc_bilinear_zg(zg, (o0 + t * dx - grid_x0) * inv_spacing,
                                             (o1 + t * dy - grid_y0) * inv_spacing)
                if zs != zs:
                    ok = False
                    break
                ok = True
                g = o2 + t * dz - zs
                dg = dz - (gx * dx + gy * dy)
                step = -g / dg if dg < -1e-4 else 0.0
                step = min(max(step, -2.0), 5.0)
                t += step
                if abs(step) < 1e-5:  # converged to 10 nm (the float32 height field resolves about 1 nm)
                    break
            have_prev = False
            if not ok:
                continue
            if abs(step) >= 1e-5:  # not converged: look the surface up where the ray ended
                zs, gx, gy = _rc_bilinear_zg(zg, (o0 + t * dx - grid_x0) * inv_spacing,
                                             (o1 + t * dy - grid_y0) * inv_spacing)
                if zs != zs:
                    continue
                gap = o2 + t * dz - zs
            else:  # the last lookup was 10 nm away: its linearisation gives the remaining gap
                gap = g + dg * step
            x, y, z = o0 + t * dx, o1 + t * dy, o2 + t * dz
            if not (t > 0 and abs(gap) < 1e-2):
                continue
            have_prev = True
            px_, py_, pz_, pgx, pgy = x, y, z, gx, gy
            hit[r, c] = True
            xyz[r, c, 0] = x
            xyz[r, c, 1] = y
            xyz[r, c, 2] = z
            tout[r, c] = t
            # the SFE's light comes from its tip, along the ray
            norm_n = math.sqrt(gx * gx + gy * gy + 1.0)
            length = math.sqrt(dx * dx + dy * dy + dz * dz)
            cos_i = min(max((gx * dx + gy * dy - dz) / (norm_n * length), 0.0), 1.0)
            falloff = min(max((reference_mm / max(t * length, 1e-3)) ** 2, 0.0), 1.5)
            shade = ambient + (1.0 - ambient) * cos_i * falloff
            spec = 0.0
            if want_specular and cos_i > glint_floor:
                spec = cos_i ** shininess
                specular[r, c] = spec
            # bilinear texture sample, mirrored beyond the texture
            mx = (x - tex_x0) * ppm - 0.5
            my = (tex_y1 - y) * ppm - 0.5
            j0, i0 = int(math.floor(mx)), int(math.floor(my))
            fx, fy = mx - j0, my - i0
            ja, jb = _rc_reflect(j0, tx), _rc_reflect(j0 + 1, tx)
            ia, ib = _rc_reflect(i0, ty), _rc_reflect(i0 + 1, ty)
            for k in range(3):
                v = ((1 - fy) * ((1 - fx) * tex[ia, ja, k] + fx * tex[ia, jb, k])
                     + fy * ((1 - fx) * tex[ib, ja, k] + fx * tex[ib, jb, k]))
                v *= shade
                if wet_glint:
                    v += 350.0 * spec
                colour[r, c, k] = v
    return colour, xyz, tout, hit, specular
