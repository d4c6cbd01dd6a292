"""A fast SFE renderer: ray casting against the phantom's height field.

The SFE sees only the cavity, which is a height field z = h(x, y). So instead of rasterising
a 44k-triangle mesh (pybullet's CPU renderer needs about 87 ms for a frame the dome fills),
every pixel's ray (eq. 4.16) is intersected with the surface by Newton's method on the ray
parameter, the same ray-surface problem as thesis Algorithm 6, with bilinear lookups into a
precomputed height map and its gradient. A compiled kernel (:mod:`.raycast`, numba, parallel
over rows) casts, shades and textures each pixel in one pass.

Shading follows the SFE's own light, which comes from its tip along the view direction:
Lambertian, falling off with distance. ``wet=True`` adds the specular highlights of a wet
surface: they saturate where the surface faces the SFE (thesis Fig. 4.1).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from .._validate import as_transform
from ..geometry import Intrinsics
from ..imaging.synthetic import FluorescenceModel
from ..imaging.synthetic import fluorescence_rgb
from .raycast import cast_and_shade

__all__ = ["HeightField", "RenderResult", "render_view", "camera_rays"]


def _remap(src, mx: np.ndarray, my: np.ndarray, border: int, value) -> np.ndarray:
    """``cv2.remap`` for maps of any shape (it takes 2D maps under 32767 per side)."""
    shape = mx.shape
    if mx.ndim == 2 and max(shape) < 32767:
        return cv2.remap(src, mx, my, cv2.INTER_LINEAR, None, border, value)
    n = mx.size
    cols = 1024
    rows = max(1, -(-n // cols))
    pad = rows * cols - n
    fx = np.concatenate([mx.ravel(), np.zeros(pad, np.float32)]).reshape(rows, cols)
    fy = np.concatenate([my.ravel(), np.zeros(pad, np.float32)]).reshape(rows, cols)
    out = cv2.remap(src, fx, fy, cv2.INTER_LINEAR, None, border, value)
    return out.reshape((rows * cols,) + out.shape[2:])[:n].reshape(shape + out.shape[2:])


class HeightField:
    """The phantom's surface sampled on a regular grid, for fast bilinear lookups.

    Parameters
    ----------
    phantom : Phantom
    spacing_mm : float
        Grid spacing; the default 0.05 mm keeps the interpolation error far below the
        roughness (about 1 um).
    half_extent_mm : float
        The grid covers [-half, half]^2 (at least the texture): z = 0 outside the rim.
    """

    def __init__(self, phantom, *, spacing_mm: float = 0.05, half_extent_mm: float = 26.0):
        # wider than the texture: SFE views at the raster's edge look past it, onto the flat surround
        tx0, tx1, ty0, ty1 = phantom.texture_extent
        half = max(float(half_extent_mm), tx1, ty1)
        xmin, xmax, ymin, ymax = -half, half, -half, half
        self.spacing = float(spacing_mm)
        self.x0, self.y0 = xmin, ymin
        nx = int(np.ceil((xmax - xmin) / self.spacing)) + 1
        ny = int(np.ceil((ymax - ymin) / self.spacing)) + 1
        xs = xmin + np.arange(nx) * self.spacing
        ys = ymin + np.arange(ny) * self.spacing
        gx, gy = np.meshgrid(xs, ys)
        z = phantom.height(gx, gy)
        gy_, gx_ = np.gradient(z, self.spacing)
        # height and gradient as one 3-channel image: one remap gives all three
        self.zg = np.dstack([z, gx_, gy_]).astype(np.float32)
        self.z = self.zg[..., 0]
        self.shape = z.shape
        # texture: pixel (col, row) centres at world x = xmin + (col + 0.5) / ppm, y = ymax - (row + 0.5) / ppm
        self.texture = np.ascontiguousarray(phantom.texture)
        self.base_texture = np.ascontiguousarray(phantom.base_texture)  # reflectance seen in fluorescence mode
        self.tex_x0, self.tex_y1 = tx0, ty1
        self.ppm = phantom.px_per_mm
        self.set_tumor(phantom.labels > 0)

    def set_tumor(self, tumor: np.ndarray, *, margin_mm: float = 0.15) -> None:
        """The fluorophore map from a tumor mask on the texture grid, with diffuse margins."""
        conc = cv2.GaussianBlur(tumor.astype(np.float32), (0, 0), margin_mm * self.ppm)
        self.fluorophore = np.ascontiguousarray(conc)

    def fluorophore_at(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Fluorophore concentration in [0, 1] at world (x, y)."""
        mx = ((x - self.tex_x0) * self.ppm - 0.5).astype(np.float32)
        my = ((self.tex_y1 - y) * self.ppm - 0.5).astype(np.float32)
        return _remap(self.fluorophore, mx, my, cv2.BORDER_CONSTANT, 0.0)

    def sample(self, x: np.ndarray, y: np.ndarray):
        """Height and gradient at world (x, y) (float32 arrays of any 2D shape); NaN off the grid."""
        mx = ((x - self.x0) * (1.0 / self.spacing)).astype(np.float32)
        my = ((y - self.y0) * (1.0 / self.spacing)).astype(np.float32)
        zg = _remap(self.zg, mx, my, cv2.BORDER_CONSTANT, (np.nan, np.nan, np.nan))
        return zg[..., 0], zg[..., 1], zg[..., 2]

    def colour(self, x: np.ndarray, y: np.ndarray, *, base: bool = False) -> np.ndarray:
        """Bilinear texture colour (float32 RGB, 0..255) at world (x, y); ``base``: without the residues."""
        mx = ((x - self.tex_x0) * self.ppm - 0.5).astype(np.float32)
        my = ((self.tex_y1 - y) * self.ppm - 0.5).astype(np.float32)
        tex = self.base_texture if base else self.texture
        # beyond the texture the surround is the texture mirrored (no streaks at the edge)
        return _remap(tex, mx, my, cv2.BORDER_REFLECT_101, 0).astype(np.float32)


_RAY_CACHE: dict = {}
_DISC_CACHE: dict = {}
_ALL_CACHE: dict = {}


def _disc(intrinsics: Intrinsics, width: int, height: int, radius: float) -> np.ndarray:
    """Pixels within ``radius`` of the principal point (the SFE's circular field), cached."""
    key = (intrinsics.cx, intrinsics.cy, width, height, radius)
    disc = _DISC_CACHE.get(key)
    if disc is None:
        u, v = np.meshgrid(np.arange(width), np.arange(height))
        disc = (u - intrinsics.cx) ** 2 + (v - intrinsics.cy) ** 2 <= radius**2
        if len(_DISC_CACHE) > 8:
            _DISC_CACHE.clear()
        _DISC_CACHE[key] = disc
    return disc


def camera_rays(intrinsics: Intrinsics, width: int, height: int) -> np.ndarray:
    """Ideal pinhole ray directions in the camera frame, (H, W, 3) float32 with z = 1 (eq. 4.16)."""
    key = (intrinsics.fx, intrinsics.fy, intrinsics.cx, intrinsics.cy, width, height)
    rays = _RAY_CACHE.get(key)
    if rays is None:
        u, v = np.meshgrid(np.arange(width, dtype=np.float32), np.arange(height, dtype=np.float32))
        rays = np.dstack([(u - intrinsics.cx) / intrinsics.fx, (v - intrinsics.cy) / intrinsics.fy,
                          np.ones_like(u)]).astype(np.float32)
        if len(_RAY_CACHE) > 8:
            _RAY_CACHE.clear()
        _RAY_CACHE[key] = rays
    return rays


@dataclass(frozen=True, eq=False)
class RenderResult:
    """A rendered view: ``image`` (H, W, 3) uint8 RGB, ``depth`` (H, W) along the optical axis
    [mm] (NaN where the ray misses), ``points`` (H, W, 3) world hit points, ``hit`` (H, W) bool,
    and ``specular`` (H, W) float32, the specular intensity in [0, 1] (zero when dry)."""

    image: np.ndarray
    depth: np.ndarray
    points: np.ndarray
    hit: np.ndarray
    specular: np.ndarray


def render_view(field: HeightField, world_from_camera, intrinsics: Intrinsics, *, width: int | None = None,
                height: int | None = None, fov_radius_px: float | None = None, wet: bool = False,
                shininess: float = 1500.0, ambient: float = 0.3, reference_mm: float = 12.0,
                iterations: int = 5, rays: np.ndarray | None = None,
                fluorescence: FluorescenceModel | None = None) -> RenderResult:
    """Render what a camera at ``world_from_camera`` sees of the phantom's cavity.

    Parameters
    ----------
    field : HeightField
    world_from_camera : (4, 4) array_like
        Camera pose (OpenCV frame: z along the optical axis).
    intrinsics : Intrinsics
        Ideal pinhole intrinsics (distortion is applied elsewhere, to raw frames).
    width, height : int, optional
        Image size; default the intrinsics' own.
    fov_radius_px : float, optional
        Pixels farther than this from the principal point are black (the SFE's circular field).
    wet : bool
        Add specular highlights of a wet surface.
    shininess, ambient, reference_mm : float
        Phong exponent of the wet film; ambient light share; distance at which the SFE's light
        gives full brightness.
    iterations : int
        Newton steps along each ray (5 converge to about 10 nm on the phantom).
    rays : (H, W, 3) ndarray, optional
        Camera-frame ray per pixel (z = 1), for cameras that are not ideal pinholes (the SFE's
        raw, distorted and rotated VGA frame). Default: the ideal pinhole rays of ``intrinsics``.
    fluorescence : FluorescenceModel, optional
        Render the mmSFE's fluorescence image instead of the colour one (implies wet glare).
    """
    T = as_transform(world_from_camera, "world_from_camera")
    w = int(width or intrinsics.width or 600)
    h = int(height or intrinsics.height or 600)
    if rays is None:
        cam = camera_rays(intrinsics, w, h)
    else:
        cam = np.asarray(rays, np.float32)
        if cam.ndim != 3 or cam.shape[2] != 3:
            raise ValueError(f"rays must have shape (H, W, 3), got {cam.shape}")
        h, w = cam.shape[:2]
    if fov_radius_px is not None:
        disc = _disc(intrinsics, w, h, fov_radius_px)
    else:
        disc = _ALL_CACHE.get((h, w))
        if disc is None:
            disc = _ALL_CACHE.setdefault((h, w), np.ones((h, w), bool))
    tex = field.base_texture if fluorescence is not None else field.texture  # fluorescence shows no green paint
    colour, points, depth, hit, specular = cast_and_shade(
        np.ascontiguousarray(T[:3, 3], np.float64), np.ascontiguousarray(T[:3, :3], np.float64),
        np.ascontiguousarray(cam, np.float32), disc, field.zg, float(field.x0), float(field.y0),
        1.0 / field.spacing, tex, float(field.tex_x0), float(field.tex_y1), float(field.ppm), int(iterations),
        float(ambient), float(reference_mm), float(shininess), bool(wet and fluorescence is None),
        bool(wet or fluorescence is not None))
    if fluorescence is not None:
        conc = np.zeros((h, w), np.float32)
        if hit.any():
            xy = points[hit]
            conc[hit] = field.fluorophore_at(xy[None, :, 0], xy[None, :, 1])[0]
        image = fluorescence_rgb(colour, conc, specular, hit, fluorescence)
    else:
        image = np.clip(colour, 0, 255).astype(np.uint8)
    return RenderResult(image, depth, points, hit, specular)
