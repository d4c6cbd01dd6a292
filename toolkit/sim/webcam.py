"""What a Logitech-class webcam makes of the scene: the fast marker pass and the sensor (thesis §5.2.2, §6.2.3).

The cavity and the table do not move during a procedure, so each webcam's view of them is
ray-cast once (:func:`~toolkit.sim.render.render_view`) and kept with its depth. A frame then
only adds what moves, the tool shaft (a cylinder) and the adapter's markers (spheres), in one
compiled pass over the pixels of the window they cover, nearest along each ray winning, the
cavity wall included. The markers' edges are anti-aliased analytically (the share of each
pixel a ball covers), as a sensor integrates light over its pixels: point-sampled edges
would put a pixel staircase into every centroid. The sensor follows:

- **blur**: a Gaussian of ``blur_px`` (the lens and the Bayer demosaic), applied to the window;
- **exposure flicker**: one gain per frame, normal around 1 with ``flicker`` std (mains light);
- **sensor noise**: per pixel and channel, near-normal with ``noise_dn`` std, drawn by a
  counter-based hash so frames are reproducible from (seed, camera, frame index) on any machine
  and any thread count;
- **timing**: frames come at ``fps`` (7.5 for the QuickCam at full resolution); a capture waits
  for the next frame.

The defaults are tuned so that the tracker with its filtering off sees Table 5.1's noise on a
stationary marker, read as the band the samples stay in: about +-0.05 mm across the view and
+-0.2 to 0.3 mm along it (``benchmarks/control.py``, part 1). At 20 grey levels of noise the
markers are lost now and then, so the band cannot be read as one standard deviation.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import cv2
import numba
import numpy as np

__all__ = ["WebcamSensor", "render_objects", "add_sensor_noise"]


@dataclass(frozen=True)
class WebcamSensor:
    """The webcam's sensor model.

    Attributes
    ----------
    noise_dn : float
        Std of the per-pixel sensor noise [grey levels of 255].
    blur_px : float
        Std of the optical blur [px].
    flicker : float
        Std of the per-frame exposure gain around 1.
    fps : float
        Frame rate [1/s].
    seed : int
    """

    noise_dn: float = 16.0
    blur_px: float = 0.8
    flicker: float = 0.02
    fps: float = 7.5
    seed: int = 0

    def __post_init__(self):
        for name in ("noise_dn", "blur_px", "flicker"):
            if not np.isfinite(getattr(self, name)) or getattr(self, name) < 0:
                raise ValueError(f"{name} must be a finite number >= 0, got {getattr(self, name)!r}")
        if not np.isfinite(self.fps) or self.fps <= 0:
            raise ValueError(f"fps must be > 0, got {self.fps!r}")

    @classmethod
    def ideal(cls) -> "WebcamSensor":
        """No noise, no blur, no flicker (the renderer's own frames)."""
        return cls(0.0, 0.0, 0.0)

    def gain(self, camera: int, index: int) -> float:
        if self.flicker == 0:
            return 1.0
        return _wc_gain(self.seed, camera, index, self.flicker)

    def noise_key(self, camera: int, index: int) -> int:
        """The counter key of frame ``index``'s noise."""
        return _wc_key(self.seed, camera, index)


@functools.lru_cache(maxsize=64)  # a frame read window by window asks for the same frame's draws again
def _wc_gain(seed: int, camera: int, index: int, flicker: float) -> float:
    return float(1.0 + flicker * np.random.default_rng([seed, camera, index, 7]).standard_normal())


@functools.lru_cache(maxsize=64)
def _wc_key(seed: int, camera: int, index: int) -> int:
    return int(np.random.default_rng([seed, camera, index, 8]).integers(0, 2**62))


@numba.njit(inline="always")
def _wc_hash(x):
    """splitmix64: a well-mixed 64-bit integer from a counter."""
    x = (x + np.uint64(0x9E3779B97F4A7C15)) & np.uint64(0xFFFFFFFFFFFFFFFF)
    x = ((x ^ (x >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)) & np.uint64(0xFFFFFFFFFFFFFFFF)
    x = ((x ^ (x >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)) & np.uint64(0xFFFFFFFFFFFFFFFF)
    return x ^ (x >> np.uint64(31))


@numba.njit(parallel=True, cache=True)
def _wc_noise(image, sigma, key, row0, col0, width):
    """Add zero-mean noise of std ``sigma`` and round to uint8.

    ``image`` is the window of the frame at ``(row0, col0)``, of a frame ``width`` pixels wide:
    each value is keyed by its place in the whole frame, so a window's noise is the whole
    frame's noise there. Each value's 64-bit hash gives four 16-bit uniforms; their centred
    sum (Irwin-Hall, four terms) is close to normal, within +-3.5 std: one hash per value
    instead of Box-Muller's two, a logarithm and a cosine.
    """
    h, w, c = image.shape
    out = np.empty((h, w, c), np.uint8)
    scale = sigma * np.sqrt(3.0) / 65536.0  # the sum of four U(0, 1) has variance 1/3
    mask = np.uint64(0xFFFF)
    for i in numba.prange(h):
        for j in range(w):
            for k in range(c):
                x = _wc_hash(np.uint64(((i + row0) * width + j + col0) * c + k) + key)
                total = (float(x & mask) + float((x >> np.uint64(16)) & mask) + float((x >> np.uint64(32)) & mask)
                         + float(x >> np.uint64(48)))
                v = image[i, j, k] + scale * (total - 131070.0) + 0.5
                out[i, j, k] = 0 if v < 0.0 else (255 if v >= 255.0 else np.uint8(v))
    return out


@numba.njit(parallel=True, cache=True)
def _wc_objects(image, depth, cam, R, origin, spheres, sphere_rgb, p0, p1, shaft_r, shaft_rgb, light,
                r0, r1, c0, c1, fx, row0, col0, boxes):
    """Ray-cast the shaft and the spheres over frame rows r0:r1, cols c0:c1 into ``image``
    (float32, in place), the window of the frame at ``(row0, col0)``. Sphere m is only tried
    in its pixel box ``boxes[m]`` (r0, r1, c0, c1), which must hold every pixel it touches."""
    axis = p1 - p0
    length = np.sqrt(axis[0] ** 2 + axis[1] ** 2 + axis[2] ** 2)
    a_hat = axis / max(length, 1e-12)
    for i in numba.prange(r0, r1):
        for j in range(c0, c1):
            dc = cam[i, j]
            d0 = R[0, 0] * dc[0] + R[0, 1] * dc[1] + R[0, 2] * dc[2]
            d1 = R[1, 0] * dc[0] + R[1, 1] * dc[1] + R[1, 2] * dc[2]
            d2 = R[2, 0] * dc[0] + R[2, 1] * dc[1] + R[2, 2] * dc[2]
            best = depth[i, j]
            cr, cg, cb = -1.0, 0.0, 0.0
            if length > 0 and shaft_r > 0:
                da = d0 * a_hat[0] + d1 * a_hat[1] + d2 * a_hat[2]
                q0, q1, q2 = origin[0] - p0[0], origin[1] - p0[1], origin[2] - p0[2]
                qa = q0 * a_hat[0] + q1 * a_hat[1] + q2 * a_hat[2]
                e0, e1, e2 = d0 - da * a_hat[0], d1 - da * a_hat[1], d2 - da * a_hat[2]
                f0, f1, f2 = q0 - qa * a_hat[0], q1 - qa * a_hat[1], q2 - qa * a_hat[2]
                a = e0 * e0 + e1 * e1 + e2 * e2
                b = 2.0 * (e0 * f0 + e1 * f1 + e2 * f2)
                cc = f0 * f0 + f1 * f1 + f2 * f2 - shaft_r * shaft_r
                disc = b * b - 4.0 * a * cc
                if disc >= 0 and a > 0:
                    t = (-b - np.sqrt(disc)) / (2.0 * a)
                    s = qa + t * da
                    if 0 < t < best and 0.0 <= s <= length:
                        n0 = (f0 + t * e0) / shaft_r
                        n1 = (f1 + t * e1) / shaft_r
                        n2 = (f2 + t * e2) / shaft_r
                        lam = n0 * light[0] + n1 * light[1] + n2 * light[2]
                        shade = 0.45 + 0.55 * max(0.0, lam)
                        best = t
                        cr, cg, cb = shaft_rgb[0] * shade, shaft_rgb[1] * shade, shaft_rgb[2] * shade
            ii, jj = i - row0, j - col0
            cur_r, cur_g, cur_b = image[ii, jj, 0], image[ii, jj, 1], image[ii, jj, 2]
            if cr >= 0:
                cur_r, cur_g, cur_b = cr, cg, cb
            for m in range(spheres.shape[0]):
                if i < boxes[m, 0] or i >= boxes[m, 1] or j < boxes[m, 2] or j >= boxes[m, 3]:
                    continue
                # analytic anti-aliasing: the share of the pixel the ball covers follows from how far
                # the ray passes from its silhouette, in pixels (a camera integrates over the pixel)
                o0, o1, o2 = origin[0] - spheres[m, 0], origin[1] - spheres[m, 1], origin[2] - spheres[m, 2]
                rad = spheres[m, 3]
                a = d0 * d0 + d1 * d1 + d2 * d2
                b = 2.0 * (d0 * o0 + d1 * o1 + d2 * o2)
                tc = -b / (2.0 * a)  # closest approach to the centre (the depth, as rays have z = 1)
                if tc <= 0 or tc >= best:
                    continue
                x0, x1, x2 = o0 + tc * d0, o1 + tc * d1, o2 + tc * d2
                dist = np.sqrt(x0 * x0 + x1 * x1 + x2 * x2)
                cover = (rad - dist) * fx / tc + 0.5
                if cover <= 0:
                    continue
                cover = min(cover, 1.0)
                cc = o0 * o0 + o1 * o1 + o2 * o2 - rad * rad
                disc = b * b - 4.0 * a * cc
                if disc >= 0:
                    t = (-b - np.sqrt(disc)) / (2.0 * a)
                    n0, n1, n2 = (o0 + t * d0) / rad, (o1 + t * d1) / rad, (o2 + t * d2) / rad
                else:  # just outside the silhouette: the limb's normal
                    n0, n1, n2 = x0 / dist, x1 / dist, x2 / dist
                lam = n0 * light[0] + n1 * light[1] + n2 * light[2]
                shade = 0.5 + 0.5 * max(0.0, lam)
                cr = cover * sphere_rgb[0] * shade + (1.0 - cover) * cur_r
                cg = cover * sphere_rgb[1] * shade + (1.0 - cover) * cur_g
                cb = cover * sphere_rgb[2] * shade + (1.0 - cover) * cur_b
                cur_r, cur_g, cur_b = cr, cg, cb
                best = tc
            if cr >= 0:
                image[ii, jj, 0] = cr
                image[ii, jj, 1] = cg
                image[ii, jj, 2] = cb


def _sphere_boxes(spheres_cam: np.ndarray, K, w: int, h: int) -> np.ndarray:
    """Per sphere (camera frame: centre, radius), the pixel box (r0, r1, c0, c1) that holds every
    pixel it touches (:func:`_wc_objects`' coverage reaches half a pixel past the silhouette):
    the projected corners of a cube around it, a pixel wider. The whole frame for a sphere
    that reaches behind the camera."""
    s = np.asarray(spheres_cam, float).reshape(-1, 4)
    pad = s[:, 3] + 0.5 * (s[:, 2] + s[:, 3]) / min(K.fx, K.fy) + 1e-6  # the half-pixel of coverage, far side
    corners = s[:, None, :3] + pad[:, None, None] * _CUBE[None]  # (M, 8, 3)
    z = np.maximum(corners[..., 2], 1e-3)
    u = K.fx * corners[..., 0] / z + K.cx
    v = K.fy * corners[..., 1] / z + K.cy
    boxes = np.column_stack([np.floor(v.min(1)) - 1, np.ceil(v.max(1)) + 2, np.floor(u.min(1)) - 1,
                             np.ceil(u.max(1)) + 2]).astype(np.int64)
    boxes[corners[..., 2].min(1) <= 1e-3] = (0, h, 0, w)
    return boxes


_CUBE = np.array([[a, b, c] for a in (-1.0, 1.0) for b in (-1.0, 1.0) for c in (-1.0, 1.0)])


def _window(points_cam: np.ndarray, pad_mm: np.ndarray, K, w: int, h: int, margin: int):
    """Pixel box (r0, r1, c0, c1) around camera-frame points grown by ``pad_mm`` each."""
    z = np.maximum(points_cam[:, 2], 1e-3)
    u = K.fx * points_cam[:, 0] / z + K.cx
    v = K.fy * points_cam[:, 1] / z + K.cy
    pr = np.maximum(K.fx, K.fy) * pad_mm / z + margin
    c0 = int(np.clip(np.floor((u - pr).min()), 0, w))
    c1 = int(np.clip(np.ceil((u + pr).max()) + 1, 0, w))
    r0 = int(np.clip(np.floor((v - pr).min()), 0, h))
    r1 = int(np.clip(np.ceil((v + pr).max()) + 1, 0, h))
    return r0, r1, c0, c1


def render_objects(background: np.ndarray, depth: np.ndarray, cam_rays: np.ndarray, world_from_camera, K, *,
                   spheres: np.ndarray, sphere_rgb, shaft, shaft_rgb, light, sensor: WebcamSensor,
                   camera: int = 0, index: int = 0, window=None, windows=None):
    """One webcam frame: the objects drawn over the cached ``background``, then the sensor.

    Parameters
    ----------
    background : (H, W, 3) float32
        The static scene as ray-cast once.
    depth : (H, W) float64
        Its depth along the optical axis [mm] (inf where nothing is hit).
    cam_rays : (H, W, 3) float32
        Camera-frame rays with z = 1 (so the ray parameter is the depth along the axis).
    spheres : (M, 4)
        Marker centres (world, mm) and radii.
    shaft : (p0, p1, radius)
    sensor : WebcamSensor
    camera, index : int
        Which camera and which frame: they key the flicker and the noise.
    window : (r0, r1, c0, c1), optional
        Render only these rows and columns of the frame (what a region-of-interest tracker
        reads). The pixels are the whole frame's there: the objects are drawn and blurred over
        the window grown by the blur's reach, and the noise is keyed by each pixel's place in
        the frame.
    windows : list of (r0, r1, c0, c1), optional
        Several windows of the same frame at once (the scene is set up once): a list of
        images, each the same pixels as its own ``window=`` call.
    """
    h, w = background.shape[:2]
    T = np.asarray(world_from_camera, float)
    R, o = np.ascontiguousarray(T[:3, :3]), np.ascontiguousarray(T[:3, 3])
    p0, p1, shaft_r = np.asarray(shaft[0], float), np.asarray(shaft[1], float), float(shaft[2])
    sph = np.ascontiguousarray(np.asarray(spheres, float).reshape(-1, 4))
    # the objects' window: everything they can cover, plus room for the blur
    pts = np.vstack([sph[:, :3], p0, p1])
    pads = np.r_[sph[:, 3], shaft_r, shaft_r]
    cam_pts = (pts - o) @ R
    margin = int(np.ceil(3 * sensor.blur_px)) + 2
    scene = (R, o, sph, np.asarray(sphere_rgb, float), p0, p1, shaft_r, np.asarray(shaft_rgb, float),
             np.asarray(light, float), float(K.fx), _window(cam_pts, pads, K, w, h, margin),
             _sphere_boxes(np.column_stack([cam_pts[:len(sph)], sph[:, 3]]), K, w, h))
    if windows is not None:
        return [_render_window(background, depth, cam_rays, scene, _clip_window(W, h, w), sensor, camera, index)
                for W in windows]
    W0 = (0, h, 0, w) if window is None else _clip_window(window, h, w)
    return _render_window(background, depth, cam_rays, scene, W0, sensor, camera, index)


def _render_window(background, depth, cam_rays, scene, W0, sensor, camera, index) -> np.ndarray:
    """Rows W0[0]:W0[1], columns W0[2]:W0[3] of the frame whose objects ``scene`` describes."""
    h, w = background.shape[:2]
    R, o, sph, sphere_rgb, p0, p1, shaft_r, shaft_rgb, light, fx, (r0, r1, c0, c1), boxes = scene
    # what is drawn: the asked window grown by the blur kernel's reach (OpenCV's float kernel
    # reaches 4 std), so that the blur inside the asked window sees what the whole frame's does
    reach = int(np.ceil(4 * sensor.blur_px)) + 1 if sensor.blur_px > 0 else 0
    e0, e1 = max(W0[0] - reach, 0), min(W0[1] + reach, h)
    f0, f1 = max(W0[2] - reach, 0), min(W0[3] + reach, w)
    image = background[e0:e1, f0:f1].copy()
    d0, d1, g0, g1 = max(r0, e0), min(r1, e1), max(c0, f0), min(c1, f1)  # the objects' window in it
    if d1 > d0 and g1 > g0:
        _wc_objects(image, depth, cam_rays, R, o, sph, sphere_rgb, p0, p1, shaft_r, shaft_rgb, light,
                    d0, d1, g0, g1, fx, e0, f0, boxes)
        if sensor.blur_px > 0:
            win = image[d0 - e0:d1 - e0, g0 - f0:g1 - f0]
            image[d0 - e0:d1 - e0, g0 - f0:g1 - f0] = cv2.GaussianBlur(win, (0, 0), sensor.blur_px,
                                                                       borderType=cv2.BORDER_REPLICATE)
    image = image[W0[0] - e0:W0[1] - e0, W0[2] - f0:W0[3] - f0]
    return add_sensor_noise(image, sensor, camera, index, origin=(W0[0], W0[2]), width=w)


def _clip_window(window, h: int, w: int) -> tuple[int, int, int, int]:
    try:
        r0, r1, c0, c1 = (int(v) for v in window)
    except (TypeError, ValueError):
        raise TypeError(f"window must be (r0, r1, c0, c1) integers, got {window!r}") from None
    r0, r1, c0, c1 = max(r0, 0), min(r1, h), max(c0, 0), min(c1, w)
    if r1 <= r0 or c1 <= c0:
        raise ValueError(f"window must cover part of the {w}x{h} frame, got {tuple(window)}")
    return r0, r1, c0, c1


def add_sensor_noise(image: np.ndarray, sensor: WebcamSensor, camera: int = 0, index: int = 0, *,
                     origin=(0, 0), width: int | None = None) -> np.ndarray:
    """The frame's exposure gain and sensor noise on a float32 (H, W, 3) image, rounded to uint8.

    ``image`` may be changed in place. For a window of a frame, ``origin`` is its (row, column)
    in the frame and ``width`` the frame's width: the noise is then the frame's own there.
    """
    gain = sensor.gain(camera, index)
    if gain != 1.0:
        image *= gain
    if sensor.noise_dn > 0:
        key = np.uint64(sensor.noise_key(camera, index))
        w = image.shape[1] if width is None else int(width)
        return _wc_noise(np.ascontiguousarray(image, np.float32), float(sensor.noise_dn), key,
                         int(origin[0]), int(origin[1]), w)
    return np.clip(image + 0.5, 0, 255).astype(np.uint8)
