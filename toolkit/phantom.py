"""The ground-truth phantom: a surgical cavity with brain-like texture and green tumor residues.

After thesis section 6.1.1: a concave spherical cap of about 20 mm curvature radius and 7 mm
depth (a debulked cavity of ping-pong-ball size), lined with a brain image, with residues of
green lotion painted on its wall. Here the cap is centred on the world origin with its rim at
z = 0 and its deepest point at (0, 0, -7); its wall carries seeded sub-millimetre bumps; the
texture is procedural (pink-grey tissue, sulci, a branching vessel network) and is mapped onto
the surface by top-down projection, so texture pixel ``(col, row)`` covers world ``(x, y)``.

Residue shapes (see :mod:`toolkit.shapes`) are drawn in the plane tangent to the wall at their
anchor and projected along its normal onto the wall, so their outline projected back onto that
guidance plane is exactly the designed shape.

Phantom definitions are JSON files in the repository's ``phantoms/`` folder; ``load_phantom``
reads them by name and ``make_phantom`` draws random ones from a seed.
"""

from __future__ import annotations

import copy
import json
import math
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import cv2
import numpy as np
import shapely
import shapely.affinity
from scipy import ndimage
from shapely.geometry import Polygon

from ._validate import as_array, as_finite_float, as_int, as_positive_float
from .geometry import Plane
from .residue import Residue
from .shapes import SHAPES, make_shape
from .texture import blur_region, brain_texture, smooth_noise

__all__ = ["DEFAULT_PLACEMENT", "HARD_CASES", "Phantom", "Placement", "Residue", "load_phantom", "make_phantom",
           "phantom_names", "phantom_spec", "random_shape_params", "RANDOM_SHAPES", "PHANTOM_DIR"]

PHANTOM_DIR = Path(__file__).resolve().parent.parent / "phantoms"

RESIDUE_RGB = np.array([0.22, 0.80, 0.33])

_DEFAULT_CAVITY = {"curvature_radius_mm": 20.0, "depth_mm": 7.0, "roughness_mm": 0.06}
_DEFAULT_TEXTURE = {"px_per_mm": 40.0, "half_extent_mm": 18.0}
_INTERIOR_SPACING_MM = 0.2


class Phantom:
    """A cavity phantom built from a definition (see ``phantoms/default.json``).

    Use :func:`load_phantom` or :func:`make_phantom` rather than building one directly.

    Attributes
    ----------
    name : str
    seed : int
        Seeds the wall's roughness and the texture.
    spec : dict
        The definition it was built from (JSON-serialisable; ``to_json`` writes it).
    curvature_radius_mm, depth_mm, rim_radius_mm, roughness_mm : float
        The cap's sphere radius, depth below the rim, rim radius and RMS roughness [mm].
    residues : list of Residue
        Ground-truth residues, ids 1, 2, ...
    texture : (H, W, 3) uint8 ndarray
        RGB texture; row 0 is the largest world y.
    base_texture : (H, W, 3) uint8 ndarray
        The same tissue without the residues (what suction uncovers).
    labels : (H, W) int16 ndarray
        Residue id per texture pixel, 0 for healthy tissue.
    texture_extent : tuple of float
        ``(xmin, xmax, ymin, ymax)`` in mm covered by the texture.
    px_per_mm : float
        Texture resolution.
    """

    def __init__(self, spec: dict):
        spec = _normalise_spec(spec)
        self.spec = spec
        self.name = spec["name"]
        self.seed = int(spec["seed"])
        cav = spec["cavity"]
        self.curvature_radius_mm = float(cav["curvature_radius_mm"])
        self.depth_mm = float(cav["depth_mm"])
        self.roughness_mm = float(cav["roughness_mm"])
        R, d = self.curvature_radius_mm, self.depth_mm
        self._centre_z = R - d
        self.rim_radius_mm = float(np.sqrt(R**2 - (R - d) ** 2))
        self._waves = _rough_waves(np.random.default_rng([self.seed, 1]), self.roughness_mm)

        tex = spec["texture"]
        self.px_per_mm = float(tex["px_per_mm"])
        half = float(tex["half_extent_mm"])
        self.texture_extent = (-half, half, -half, half)
        self._n_px = int(round(2 * half * self.px_per_mm))

        self.residues = [self._build_residue(i + 1, r) for i, r in enumerate(spec["residues"])]
        texture = brain_texture(np.random.default_rng([self.seed, 2]), self._n_px, self.px_per_mm)
        labels = np.zeros(texture.shape[:2], np.int16)  # 0: healthy tissue; each residue paints its id
        for region in tex.get("bland_regions", []):  # feature-sparse patches (thesis trial #7)
            texture = blur_region(texture, region, self.px_per_mm, half)
        for res in self.residues:
            self._paint(labels, res)
        tumor = labels > 0
        self.base_texture = np.clip(texture * 255.0 + 0.5, 0, 255).astype(np.uint8)  # the tissue under the residues
        self.base_texture.setflags(write=False)
        mottle = 1.0 + 0.06 * smooth_noise(np.random.default_rng([self.seed, 3]), labels.shape, 0.4 * self.px_per_mm)
        green = RESIDUE_RGB[None, :] * mottle[tumor][:, None]
        texture[tumor] = 0.85 * green + 0.15 * texture[tumor]
        self.texture = np.clip(texture * 255.0 + 0.5, 0, 255).astype(np.uint8)
        self.labels = labels
        self.texture.setflags(write=False)
        self.labels.setflags(write=False)

    # ---------------------------------------------------------------- surface

    def __repr__(self) -> str:
        return (f"Phantom(name={self.name!r}, seed={self.seed}, residues={len(self.residues)}, "
                f"R={self.curvature_radius_mm} mm, depth={self.depth_mm} mm)")

    def height(self, x, y) -> np.ndarray:
        """Surface height z [mm] at world ``(x, y)`` [mm]; 0 outside the rim. Vectorised, broadcasts.

        Examples
        --------
        >>> p = load_phantom()
        >>> bool(abs(p.height(0.0, 0.0) + 7.0) < 0.3), float(p.height(20.0, 0.0))
        (True, 0.0)
        """
        x, y = _xy(x, y)
        if x.size == 1:  # one point (the tool tip at each motion step): the same sum, without array overhead
            return np.full(x.shape, self._height_at(float(x.flat[0]), float(y.flat[0])))
        z, _, _ = self._surface(x, y, gradient=False)
        return z

    def _height_at(self, x: float, y: float) -> float:
        """:meth:`_surface`'s height at one point, in Python floats."""
        R, rr = self.curvature_radius_mm, self.rim_radius_mm
        r2 = x * x + y * y
        if not r2 < rr * rr:
            return 0.0
        cap = self._centre_z - math.sqrt(max(R * R - r2, 1e-12))
        t = min(max((math.sqrt(r2) - 0.8 * rr) / (0.2 * rr), 0.0), 1.0)
        rough = 0.0
        for kx, ky, phase, amp in self._waves:
            rough += amp * math.sin(kx * x + ky * y + phase)
        return cap + (1.0 - t * t * (3.0 - 2.0 * t)) * rough

    def normal(self, x, y) -> np.ndarray:
        """Unit surface normal ``(..., 3)`` at world ``(x, y)``, pointing up out of the tissue."""
        x, y = _xy(x, y)
        _, gx, gy = self._surface(x, y, gradient=True)
        n = np.stack([-gx, -gy, np.ones_like(gx)], axis=-1)
        return n / np.linalg.norm(n, axis=-1, keepdims=True)

    def surface_distance(self, points) -> np.ndarray:
        """Signed distance of world points ``(N, 3)`` to the cavity wall [mm], positive above.

        The vertical offset to the wall times the normal's z component: exact for a plane, and
        within 1e-3 of the true distance for offsets under 0.2 mm on this wall.
        """
        p = as_array(points, "points")
        if p.ndim != 2 or p.shape[1] != 3:
            raise ValueError(f"points must have shape (N, 3), got {p.shape}")
        n = self.normal(p[:, 0], p[:, 1])
        return (p[:, 2] - self.height(p[:, 0], p[:, 1])) * n[:, 2]

    def is_inside_rim(self, x, y) -> np.ndarray:
        """True where world ``(x, y)`` lies inside the cavity's rim."""
        x, y = _xy(x, y)
        return x * x + y * y < self.rim_radius_mm**2

    def _surface(self, x, y, *, gradient: bool):
        """Height (and its gradient) of the rough spherical cap."""
        R, rr = self.curvature_radius_mm, self.rim_radius_mm
        r2 = x * x + y * y
        inside = r2 < rr * rr
        if x.size > 1024 and not inside.all():  # a grid around the cavity: the waves only where they count
            out = [np.zeros_like(x), None, None] if not gradient else [np.zeros_like(x) for _ in range(3)]
            for o, v in zip(out, self._surface(x[inside], y[inside], gradient=gradient)):
                if o is not None:
                    o[inside] = v
            return tuple(out)
        root = np.sqrt(np.maximum(R * R - np.where(inside, r2, 0.0), 1e-12))
        cap = self._centre_z - root
        r = np.sqrt(r2)
        t = np.clip((r - 0.8 * rr) / (0.2 * rr), 0.0, 1.0)
        taper = 1.0 - t * t * (3.0 - 2.0 * t)
        rough = np.zeros_like(x)
        rx = np.zeros_like(x) if gradient else None
        ry = np.zeros_like(x) if gradient else None
        for kx, ky, phase, amp in self._waves:
            arg = kx * x + ky * y + phase
            rough += amp * np.sin(arg)
            if gradient:
                c = amp * np.cos(arg)
                rx += c * kx
                ry += c * ky
        z = np.where(inside, cap + taper * rough, 0.0)
        if not gradient:
            return z, None, None
        dtaper = -6.0 * t * (1.0 - t) / (0.2 * rr)
        with np.errstate(invalid="ignore", divide="ignore"):
            ux = np.where(r > 0, x / r, 0.0)
            uy = np.where(r > 0, y / r, 0.0)
        gx = x / root + taper * rx + rough * dtaper * ux
        gy = y / root + taper * ry + rough * dtaper * uy
        return z, np.where(inside, gx, 0.0), np.where(inside, gy, 0.0)

    def sample_surface(self, n: int, *, seed: int | None = None) -> np.ndarray:
        """``n`` points ``(n, 3)`` spread uniformly by area over the cavity wall (inside the rim).

        Examples
        --------
        >>> pts = load_phantom().sample_surface(1000, seed=0)
        >>> pts.shape, bool(np.all(pts[:, 2] <= 1e-9))
        ((1000, 3), True)
        """
        n = as_int(n, "n", min=1)
        rng = np.random.default_rng(self.seed if seed is None else seed)
        rr = self.rim_radius_mm
        # area element sqrt(1 + |grad z|^2) is largest at the rim; bound it generously
        bound = 1.05 * np.sqrt(1.0 + (rr / (self._centre_z + 1e-9)) ** 2) + 0.5
        out = []
        have = 0
        while have < n:
            m = 2 * (n - have) + 64
            r = rr * np.sqrt(rng.random(m))
            a = rng.random(m) * 2 * np.pi
            x, y = r * np.cos(a), r * np.sin(a)
            _, gx, gy = self._surface(x, y, gradient=True)
            keep = rng.random(m) * bound < np.sqrt(1.0 + gx * gx + gy * gy)
            x, y = x[keep], y[keep]
            out.append(np.column_stack([x, y, self.height(x, y)]))
            have += x.shape[0]
        return np.vstack(out)[:n]

    # ---------------------------------------------------------------- residues

    def _build_residue(self, rid: int, spec: dict) -> Residue:
        outline = make_shape(spec["shape"], **spec.get("params", {}))
        angle = float(spec.get("angle_rad", 0.0))
        c, s = np.cos(angle), np.sin(angle)
        outline = outline @ np.array([[c, s], [-s, c]])
        x0, y0 = (float(v) for v in spec["center_mm"])
        anchor = np.array([x0, y0, float(self.height(x0, y0))])
        plane = Plane.from_point_normal(anchor, self.normal(x0, y0))
        contour = self._lift_along_normal(plane, outline)
        poly2d = Polygon(outline)
        xmin, ymin, xmax, ymax = poly2d.bounds
        gx, gy = np.meshgrid(np.arange(xmin, xmax, _INTERIOR_SPACING_MM), np.arange(ymin, ymax, _INTERIOR_SPACING_MM))
        inside = shapely.contains_xy(poly2d, gx, gy)
        interior = self._lift_along_normal(plane, np.column_stack([gx[inside], gy[inside]]))
        residue = Residue(rid, contour, interior, normal=plane.normal, label=spec["shape"])
        r = np.hypot(contour[:, 0], contour[:, 1])
        if r.max() >= self.rim_radius_mm - 0.25:
            raise ValueError(
                f"residue {rid} ({spec['shape']} at {spec['center_mm']}) reaches the rim "
                f"(r = {r.max():.2f} mm, rim at {self.rim_radius_mm:.2f} mm): move it inwards"
            )
        return residue

    def _lift_along_normal(self, plane: Plane, uv: np.ndarray) -> np.ndarray:
        """Project plane points onto the wall along the plane normal (Newton on the ray parameter)."""
        if len(uv) == 0:
            return np.empty((0, 3))
        p0 = plane.world_from_plane(uv)
        n = plane.normal
        t = np.zeros(len(p0))
        for _ in range(30):
            p = p0 + t[:, None] * n
            z, gx, gy = self._surface(p[:, 0], p[:, 1], gradient=True)
            g = p[:, 2] - z
            dg = n[2] - (gx * n[0] + gy * n[1])
            step = g / dg
            t -= step
            if np.max(np.abs(step)) < 1e-10:
                break
        p = p0 + t[:, None] * n
        p[:, 2] = self.height(p[:, 0], p[:, 1])
        return p

    def label_at(self, x, y) -> np.ndarray:
        """Residue id (0 for healthy tissue) of the texture pixel under world ``(x, y)``."""
        x, y = _xy(x, y)
        col, row = self.texture_pixel(x, y)
        col = np.clip(np.floor(col + 0.5).astype(int), 0, self._n_px - 1)
        row = np.clip(np.floor(row + 0.5).astype(int), 0, self._n_px - 1)
        return self.labels[row, col]

    # ---------------------------------------------------------------- texture mapping

    def texture_pixel(self, x, y):
        """Continuous texture pixel coordinates ``(col, row)`` (pixel centres at integers) of world
        ``(x, y)``: the texture's rows run down world y, from ``ymax``."""
        xmin, _, _, ymax = self.texture_extent
        return (x - xmin) * self.px_per_mm - 0.5, (ymax - y) * self.px_per_mm - 0.5

    def texture_pixel_centre(self, rows, cols):
        """World ``(x, y)`` of the centres of texture pixels ``(rows, cols)``: the inverse of
        :meth:`texture_pixel`."""
        xmin, _, _, ymax = self.texture_extent
        return xmin + (np.asarray(cols) + 0.5) / self.px_per_mm, ymax - (np.asarray(rows) + 0.5) / self.px_per_mm

    def _paint(self, labels: np.ndarray, res: Residue) -> None:
        """Label the texture pixels whose centres lie inside the residue's XY outline."""
        poly = Polygon(res.polygon)
        xmin, ymin, xmax, ymax = poly.bounds
        tx0, _, _, ty1 = self.texture_extent
        c0 = max(0, int(np.floor((xmin - tx0) * self.px_per_mm)))
        c1 = min(self._n_px, int(np.ceil((xmax - tx0) * self.px_per_mm)) + 1)
        r0 = max(0, int(np.floor((ty1 - ymax) * self.px_per_mm)))
        r1 = min(self._n_px, int(np.ceil((ty1 - ymin) * self.px_per_mm)) + 1)
        cols, rows = np.meshgrid(np.arange(c0, c1), np.arange(r0, r1))
        x = tx0 + (cols + 0.5) / self.px_per_mm
        y = ty1 - (rows + 0.5) / self.px_per_mm
        inside = shapely.contains_xy(poly, x, y)
        labels[rows[inside], cols[inside]] = res.id

    def uv_from_xy(self, x, y) -> np.ndarray:
        """OBJ texture coordinates ``(..., 2)`` in [0, 1] (v up) of world ``(x, y)``."""
        x, y = _xy(x, y)
        xmin, xmax, ymin, ymax = self.texture_extent
        return np.stack([(x - xmin) / (xmax - xmin), (y - ymin) / (ymax - ymin)], axis=-1)

    def sample_texture(self, x, y) -> np.ndarray:
        """Bilinearly sampled RGB colour ``(..., 3)`` in [0, 255] at world ``(x, y)``."""
        x, y = _xy(x, y)
        col, row = self.texture_pixel(x, y)
        coords = np.stack([row.ravel(), col.ravel()])
        chans = [ndimage.map_coordinates(self.texture[..., c], coords, order=1, mode="nearest") for c in range(3)]
        return np.stack(chans, axis=-1).reshape(*x.shape, 3).astype(np.float64)

    # ---------------------------------------------------------------- mesh export

    def mesh(self, *, spacing_mm: float = 0.25):
        """Triangle mesh of the wall and its flat surroundings over the texture extent.

        Returns
        -------
        vertices : (V, 3) ndarray [mm]
        faces : (F, 3) int ndarray
            Counter-clockwise seen from above (normals point up, out of the tissue).
        uvs : (V, 2) ndarray
            Texture coordinates in [0, 1].
        """
        step = as_positive_float(spacing_mm, "spacing_mm")
        xmin, xmax, ymin, ymax = self.texture_extent
        nx = int(np.ceil((xmax - xmin) / step)) + 1
        xs = np.linspace(xmin, xmax, nx)
        ys = np.linspace(ymin, ymax, nx)
        gx, gy = np.meshgrid(xs, ys)  # row i: y = ys[i]
        vertices = np.column_stack([gx.ravel(), gy.ravel(), self.height(gx, gy).ravel()])
        uvs = self.uv_from_xy(gx.ravel(), gy.ravel())
        idx = np.arange(nx * nx).reshape(nx, nx)
        a, b = idx[:-1, :-1].ravel(), idx[:-1, 1:].ravel()
        c, d = idx[1:, 1:].ravel(), idx[1:, :-1].ravel()
        faces = np.vstack([np.column_stack([a, b, c]), np.column_stack([a, c, d])])
        return vertices, faces, uvs

    def to_obj(self, directory, *, spacing_mm: float = 0.25) -> Path:
        """Write ``<name>.obj`` (mm), ``<name>.mtl`` and ``<name>_texture.png`` into ``directory``.

        Returns the path of the OBJ file. Renderers that work in metres (pybullet) scale the
        mesh by 1e-3 when loading it.
        """
        out = Path(directory)
        out.mkdir(parents=True, exist_ok=True)
        vertices, faces, uvs = self.mesh(spacing_mm=spacing_mm)
        stem = self.name
        png = out / f"{stem}_texture.png"
        if not cv2.imwrite(str(png), cv2.cvtColor(np.ascontiguousarray(self.texture), cv2.COLOR_RGB2BGR)):
            raise OSError(f"could not write {png}")
        (out / f"{stem}.mtl").write_text(
            f"newmtl {stem}\nKa 1 1 1\nKd 1 1 1\nKs 0 0 0\nd 1\nillum 1\nmap_Kd {png.name}\n"
        )
        f1 = faces + 1
        lines = [f"# {self!r}; units: mm", f"mtllib {stem}.mtl", f"o {stem}"]
        lines += [f"v {x:.5f} {y:.5f} {z:.5f}" for x, y, z in vertices]
        lines += [f"vt {u:.6f} {v:.6f}" for u, v in uvs]
        lines.append(f"usemtl {stem}")
        lines += [f"f {a}/{a} {b}/{b} {c}/{c}" for a, b, c in f1]
        path = out / f"{stem}.obj"
        path.write_text("\n".join(lines) + "\n")
        return path

    def to_json(self, path) -> Path:
        """Write the phantom's definition, from which :func:`load_phantom` rebuilds it exactly."""
        p = Path(path)
        p.write_text(json.dumps(self.spec, indent=2) + "\n")
        return p


# -------------------------------------------------------------------- helpers


def _xy(x, y):
    x = as_array(x, "x")
    y = as_array(y, "y")
    try:
        x, y = np.broadcast_arrays(x, y)
    except ValueError:
        raise ValueError(f"x and y must broadcast together, got shapes {x.shape} and {y.shape}") from None
    if not (np.all(np.isfinite(x)) and np.all(np.isfinite(y))):
        raise ValueError("x and y must be finite, got NaN or inf")
    return x.astype(np.float64, copy=False), y.astype(np.float64, copy=False)


def _rough_waves(rng: np.random.Generator, rms_mm: float, n_waves: int = 32):
    """Random plane waves (wavelengths 1.2-5 mm) whose sum has the given RMS height."""
    if rms_mm == 0:
        return []
    wavelength = rng.uniform(1.2, 5.0, n_waves)
    heading = rng.uniform(0, 2 * np.pi, n_waves)
    k = 2 * np.pi / wavelength
    amp = rng.normal(0, 1, n_waves)
    amp *= rms_mm / np.sqrt(np.sum(amp**2) / 2.0)
    phase = rng.uniform(0, 2 * np.pi, n_waves)
    return [(float(k[i] * np.cos(heading[i])), float(k[i] * np.sin(heading[i])), float(phase[i]), float(amp[i]))
            for i in range(n_waves)]


def _normalise_spec(spec: dict) -> dict:
    """Validate a phantom definition and fill in its defaults; return a deep copy."""
    if not isinstance(spec, dict):
        raise TypeError(f"spec must be a dict, got {type(spec).__name__}")
    out = copy.deepcopy(spec)
    out.setdefault("name", "phantom")
    out.setdefault("seed", 0)
    out.setdefault("description", "")
    out["cavity"] = {**_DEFAULT_CAVITY, **out.get("cavity", {})}
    out["texture"] = {**_DEFAULT_TEXTURE, **out.get("texture", {})}
    cav = out["cavity"]
    R = as_positive_float(cav["curvature_radius_mm"], "cavity.curvature_radius_mm")
    d = as_positive_float(cav["depth_mm"], "cavity.depth_mm")
    if d >= R:
        raise ValueError(f"cavity.depth_mm must be < curvature_radius_mm (a cap, not more than a hemisphere), got {d} >= {R}")
    rough = as_finite_float(cav["roughness_mm"], "cavity.roughness_mm")
    if not 0 <= rough < 0.5:
        raise ValueError(f"cavity.roughness_mm must be in [0, 0.5) (sub-millimetre bumps), got {rough}")
    as_positive_float(out["texture"]["px_per_mm"], "texture.px_per_mm")
    for k, region in enumerate(out["texture"].get("bland_regions", [])):
        try:
            _ = [float(v) for v in region["center_mm"]], as_positive_float(region["radius_mm"], "radius_mm")
        except (KeyError, TypeError, ValueError):
            raise ValueError(f"texture.bland_regions[{k}] must be {{'center_mm': [x, y], 'radius_mm': r > 0}}, "
                             f"got {region!r}") from None
    rim = np.sqrt(R**2 - (R - d) ** 2)
    half = as_positive_float(out["texture"]["half_extent_mm"], "texture.half_extent_mm")
    if half < rim:
        raise ValueError(f"texture.half_extent_mm must cover the rim ({rim:.2f} mm), got {half}")
    residues = out.setdefault("residues", [])
    if not isinstance(residues, list) or not 1 <= len(residues) <= 3:
        raise ValueError(f"residues must be a list of 1 to 3 residues, got {residues!r:.80}")
    for i, r in enumerate(residues):
        if not isinstance(r, dict) or "shape" not in r or "center_mm" not in r:
            raise ValueError(f"residues[{i}] must be a dict with 'shape' and 'center_mm', got {r!r:.80}")
        if r["shape"] not in SHAPES:
            raise ValueError(f"residues[{i}].shape must be one of {sorted(SHAPES)}, got {r['shape']!r}")
    return out


# -------------------------------------------------------------------- public constructors


def phantom_names() -> list[str]:
    """Names of the phantom definitions shipped in ``phantoms/``."""
    return sorted(p.stem for p in PHANTOM_DIR.glob("*.json"))


@lru_cache(maxsize=8)
def _cached(spec_text: str) -> Phantom:
    return Phantom(json.loads(spec_text))


def load_phantom(name: str = "default") -> Phantom:
    """Load a phantom by name from ``phantoms/`` or from a path to a JSON definition.

    Phantoms are immutable (their arrays are read-only), so repeated loads share one object.

    Examples
    --------
    >>> p = load_phantom("default")
    >>> [r.label for r in p.residues]
    ['dot', 'tendril_blob']
    """
    if not isinstance(name, (str, Path)):
        raise TypeError(f"name must be a str or Path, got {type(name).__name__}")
    path = Path(name)
    if path.suffix != ".json":
        path = PHANTOM_DIR / f"{name}.json"
    if not path.is_file():
        raise ValueError(f"name must be one of {phantom_names()} or a path to a .json definition, got {str(name)!r}")
    try:
        spec = json.loads(path.read_text())
    except json.JSONDecodeError as exc:
        raise ValueError(f"{path} is not JSON: {exc}") from None
    if not isinstance(spec, dict):
        raise ValueError(f"{path}: a phantom definition is a JSON object, got a {type(spec).__name__}")
    spec.setdefault("name", path.stem)
    return _cached(json.dumps(spec, sort_keys=True))


RANDOM_SHAPES = _RANDOM_SHAPES = ("dot", "ellipse", "serrated_blob", "star", "tendril_blob", "spot")


def random_shape_params(rng: np.random.Generator, shape: str) -> dict:
    """Random parameters for a residue of ``shape`` (one of the random shapes), from ``rng``."""
    if shape == "dot":
        return {"diameter_mm": round(float(rng.uniform(4.0, 7.0)), 3)}
    if shape == "spot":
        return {"diameter_mm": round(float(rng.uniform(1.0, 2.6)), 3)}
    if shape == "ellipse":
        return {"a_mm": round(float(rng.uniform(2.5, 5.0)), 3), "b_mm": round(float(rng.uniform(1.2, 2.4)), 3)}
    if shape == "star":
        ro = float(rng.uniform(3.0, 5.0))
        return {"n_points": int(rng.integers(4, 8)), "r_outer_mm": round(ro, 3),
                "r_inner_mm": round(ro * float(rng.uniform(0.35, 0.6)), 3)}
    if shape == "serrated_blob":
        return {"radius_mm": round(float(rng.uniform(2.5, 4.0)), 3), "teeth": int(rng.integers(10, 21)),
                "depth": round(float(rng.uniform(0.1, 0.3)), 3), "seed": int(rng.integers(2**31))}
    if shape == "tendril_blob":
        return {"radius_mm": round(float(rng.uniform(1.8, 3.0)), 3), "n_tendrils": int(rng.integers(1, 5)),
                "tendril_length_mm": round(float(rng.uniform(2.0, 5.0)), 3),
                "tendril_width_mm": round(float(rng.uniform(0.6, 1.5)), 3), "seed": int(rng.integers(2**31))}
    raise ValueError(f"shape must be one of {_RANDOM_SHAPES}, got {shape!r}")


#: the hard cases a placement can make (the trials draw them, §6.2.4): a residue on a washed-out
#: patch that covers it, a small residue beside a big one, two close together, one near the rim
HARD_CASES = ("feature-sparse", "small next to big", "two close", "near the rim")


@dataclass(frozen=True)
class Placement:
    """Where :func:`make_phantom` puts the residues on the cavity's wall.

    Attributes
    ----------
    reach : float
        Every residue lies within this share of the rim radius.
    gap_mm : float
        The residues' outlines stay at least this far apart [mm].
    rule : str
        How a place is drawn. ``"fit"``: the centre where the whole residue fits within
        ``reach`` (drawn at once, so residues keep off the edge of that disc); ``"draw"``: the
        centre anywhere within ``reach``, drawn again while the residue reaches beyond it.
    hard_case : str
        One of :data:`HARD_CASES`, or "" for none.
    rim_reach : (float, float)
        For "near the rim": the residue reaches out to between these shares of the rim radius.
    bland_chance : float
        The chance of a washed-out patch anywhere on the wall (feature-sparse texture).
    stream : int
        The random stream of the seed: ``default_rng([seed, stream])``.
    strict : bool
        A residue that finds no place is an error (True), or the phantom has fewer (False).

    Examples
    --------
    >>> p = make_phantom(4, placement=Placement(reach=0.85, gap_mm=1.5, rule="draw", hard_case="two close"))
    >>> len(p.residues) >= 2
    True
    """

    reach: float = 0.72
    gap_mm: float = 3.0
    rule: str = "fit"
    hard_case: str = ""
    rim_reach: tuple = (0.90, 0.95)
    bland_chance: float = 0.0
    stream: int = 0
    strict: bool = True

    def __post_init__(self):
        reach = as_positive_float(self.reach, "reach")
        if reach > 1:
            raise ValueError(f"reach must be in (0, 1] (a share of the rim radius), got {reach}")
        as_positive_float(self.gap_mm, "gap_mm")
        if self.rule not in ("fit", "draw"):
            raise ValueError(f"rule must be 'fit' or 'draw', got {self.rule!r}")
        if self.hard_case not in HARD_CASES + ("",):
            raise ValueError(f"hard_case must be one of {HARD_CASES} or '', got {self.hard_case!r}")
        if isinstance(self.rim_reach, str) or np.ndim(self.rim_reach) != 1 or len(self.rim_reach) != 2:
            raise ValueError(f"rim_reach must be two shares (lo, hi), got {self.rim_reach!r}")
        lo, hi = (as_finite_float(v, "rim_reach") for v in self.rim_reach)
        if not 0 < lo <= hi <= 1:
            raise ValueError(f"rim_reach must be two shares 0 < lo <= hi <= 1, got {self.rim_reach!r}")
        chance = as_finite_float(self.bland_chance, "bland_chance")
        if not 0 <= chance <= 1:
            raise ValueError(f"bland_chance must be in [0, 1], got {chance}")
        as_int(self.stream, "stream", min=0)


#: the placement of :func:`make_phantom` by default
DEFAULT_PLACEMENT = Placement()


class _Placer:
    """The residues placed so far on one phantom, and the ways of placing the next."""

    def __init__(self, rng, rim: float, placement: Placement, pool):
        self.rng, self.rim, self.p, self.pool = rng, rim, placement, pool
        self.placed: list = []  # the residues' outlines, where they are
        self.footprints: list = []  # the same grown by half the gap (the "fit" rule's test)
        self.residues: list = []

    def draw_shape(self, shape=None):
        rng = self.rng
        s = shape or self.pool[int(rng.integers(len(self.pool)))]
        params = random_shape_params(rng, s)
        angle = float(rng.uniform(0, 2 * np.pi))
        return s, params, angle, _outline(s, params, angle)

    def _keep(self, shape, params, angle, centre, poly, footprint=None):
        self.placed.append(poly)
        if footprint is None and self.p.rule == "fit":
            footprint = poly.buffer(self.p.gap_mm / 2)
        self.footprints.append(footprint)
        self.residues.append({"shape": shape, "params": params, "center_mm": [round(float(c), 3) for c in centre],
                              "angle_rad": round(float(angle), 4)})

    def put(self, shape, params, angle, centre, gap=None, limit=None) -> bool:
        """Place the residue at ``centre`` if it lies within ``limit`` (of the rim) and ``gap``
        from the others (the "draw" rule's test)."""
        gap = self.p.gap_mm if gap is None else gap
        limit = self.p.reach if limit is None else limit
        poly = shapely.affinity.translate(_outline(shape, params, angle), *centre)
        far = float(np.max(np.hypot(*np.asarray(poly.exterior.coords).T)))
        if far > limit * self.rim or any(poly.buffer(gap - 1e-6).intersects(o) for o in self.placed):
            return False
        self._keep(shape, params, angle, centre, poly)
        return True

    def anywhere(self, shape=None, room=None, attempts: int = 400) -> bool:
        """One residue (of ``shape``, or drawn) somewhere within ``room`` of the rim."""
        rng, rim = self.rng, self.rim
        room = self.p.reach if room is None else room
        for _ in range(attempts):
            s, params, angle, outline = self.draw_shape(shape)
            if self.p.rule == "draw":
                r, a = room * rim * np.sqrt(rng.random()), rng.uniform(0, 2 * np.pi)
                if self.put(s, params, angle, (r * np.cos(a), r * np.sin(a))):
                    return True
                continue
            reach = float(np.max(np.hypot(*np.asarray(outline.exterior.coords).T)))
            limit = room * rim - reach
            if limit <= 0:
                continue
            r = limit * np.sqrt(rng.random())
            a = rng.uniform(0, 2 * np.pi)
            centre = (round(float(r * np.cos(a)), 3), round(float(r * np.sin(a)), 3))
            footprint = shapely.affinity.translate(outline.buffer(self.p.gap_mm / 2), *centre)
            if all(not footprint.intersects(o) for o in self.footprints):
                self._keep(s, params, angle, centre, shapely.affinity.translate(outline, *centre), footprint)
                return True
        return False

    def beside(self, shape, gap_range) -> bool:
        """A residue of ``shape`` placed ``gap_range`` mm from the first one."""
        rng, base = self.rng, self.placed[0]
        for _ in range(400):
            params, angle = random_shape_params(rng, shape), float(rng.uniform(0, 2 * np.pi))
            poly = _outline(shape, params, angle)
            gap = float(rng.uniform(*gap_range))
            a = rng.uniform(0, 2 * np.pi)
            direction = np.array([np.cos(a), np.sin(a)])
            c0 = np.array(base.centroid.coords[0])
            for t in np.linspace(0.0, 15.0, 151):  # slide out until the gap is reached
                c = c0 + t * direction
                moved = shapely.affinity.translate(poly, *c)
                if moved.distance(base) >= gap:
                    if self.put(shape, params, angle, c, gap=min(gap, self.p.gap_mm) - 0.05):
                        return True
                    break
        return False

    def near_rim(self) -> bool:
        """One residue reaching out to between ``rim_reach`` of the rim radius."""
        rng, rim, (lo, hi) = self.rng, self.rim, self.p.rim_reach
        for _ in range(400):
            s, params, angle, poly = self.draw_shape()
            a = rng.uniform(0, 2 * np.pi)
            direction = np.array([np.cos(a), np.sin(a)])
            want = float(rng.uniform(lo, hi)) * rim
            far_along = float(np.max(np.asarray(poly.exterior.coords) @ direction))  # its extent outwards
            c = (want - far_along) * direction
            moved = shapely.affinity.translate(poly, *c)
            far = float(np.max(np.hypot(*np.asarray(moved.exterior.coords).T)))
            if want - far_along > 0 and lo * rim <= far <= hi * rim and self.put(s, params, angle, tuple(c), limit=hi):
                return True
        return False

    def bland_patches(self) -> list:
        """The washed-out patches: over one residue ("feature-sparse"), and one anywhere by chance."""
        rng, rim, bland = self.rng, self.rim, []
        if self.p.hard_case == "feature-sparse":  # the trial #7 case: one residue on a patch that covers it
            k = int(rng.integers(len(self.residues)))
            c = self.residues[k]["center_mm"]
            extent = float(np.max(np.hypot(*(np.asarray(self.placed[k].exterior.coords) - c).T)))
            bland.append({"center_mm": c, "radius_mm": round(max(float(rng.uniform(4.0, 6.0)), extent + 1.0), 3)})
        if self.p.bland_chance > 0 and rng.random() < self.p.bland_chance:
            r, a = self.p.reach * rim * np.sqrt(rng.random()), rng.uniform(0, 2 * np.pi)
            bland.append({"center_mm": [round(float(r * np.cos(a)), 3), round(float(r * np.sin(a)), 3)],
                          "radius_mm": round(float(rng.uniform(2.0, 4.0)), 3)})
        return bland


def _outline(shape, params, angle):
    return shapely.affinity.rotate(Polygon(make_shape(shape, **params)), angle, origin=(0, 0), use_radians=True)


def phantom_spec(seed: int, *, n_residues: int | None = None, shapes=None, placement: Placement = DEFAULT_PLACEMENT,
                 name: str | None = None, description: str | None = None,
                 curvature_radius_mm: float = _DEFAULT_CAVITY["curvature_radius_mm"],
                 depth_mm: float = _DEFAULT_CAVITY["depth_mm"], roughness_mm: float = _DEFAULT_CAVITY["roughness_mm"],
                 texture_px_per_mm: float = _DEFAULT_TEXTURE["px_per_mm"]) -> dict:
    """The definition (a JSON-able dict, as in ``phantoms/``) of :func:`make_phantom`'s phantom."""
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)):
        raise TypeError(f"seed must be an int, got {type(seed).__name__}")
    if not isinstance(placement, Placement):
        raise TypeError(f"placement must be a Placement, got {type(placement).__name__}")
    rng = np.random.default_rng([int(seed), int(placement.stream)])
    if n_residues is None:
        n_residues = int(rng.integers(1, 4))
    if isinstance(n_residues, bool) or not isinstance(n_residues, (int, np.integer)) or not 1 <= n_residues <= 3:
        raise ValueError(f"n_residues must be 1, 2 or 3, got {n_residues!r}")
    pool = tuple(_RANDOM_SHAPES if shapes is None else shapes)
    for s in pool:
        if s not in _RANDOM_SHAPES:
            raise ValueError(f"shapes must be drawn from {_RANDOM_SHAPES}, got {s!r}")
    R = as_positive_float(curvature_radius_mm, "curvature_radius_mm")
    d = as_positive_float(depth_mm, "depth_mm")
    if d >= R:
        raise ValueError(f"depth_mm must be < curvature_radius_mm, got {d} >= {R}")
    rim = float(np.sqrt(R**2 - (R - d) ** 2))
    at = _Placer(rng, rim, placement, pool)
    hard, n = placement.hard_case, n_residues
    if hard == "near the rim":
        at.near_rim()
    elif hard == "small next to big":
        for _ in range(5):
            if at.anywhere(shape=("dot", "ellipse", "serrated_blob")[int(rng.integers(3))], room=0.6):
                break
        at.beside("spot", (0.5, 2.0))
        n = max(n, 2)
    elif hard == "two close":
        at.anywhere(room=0.6)
        at.beside(pool[int(rng.integers(len(pool)))], (1.0, 2.0))
        n = max(n, 2)
    while len(at.residues) < n:
        if not at.anywhere():
            if placement.strict:
                raise RuntimeError(f"could not place residue {len(at.residues) + 1} of {n} (seed {seed})")
            break
    texture = {"px_per_mm": float(texture_px_per_mm), "half_extent_mm": max(_DEFAULT_TEXTURE["half_extent_mm"],
                                                                           rim + 2.5)}
    if placement.bland_chance > 0 or hard == "feature-sparse":
        texture["bland_regions"] = at.bland_patches()
    return {
        "name": name or f"random-{int(seed)}",
        "description": description or f"random phantom drawn by make_phantom(seed={int(seed)})",
        "seed": int(seed),
        "cavity": {"curvature_radius_mm": R, "depth_mm": d, "roughness_mm": float(roughness_mm)},
        "texture": texture,
        "residues": at.residues,
    }


def make_phantom(seed: int, *, n_residues: int | None = None, shapes=None, placement: Placement = DEFAULT_PLACEMENT,
                 name: str | None = None, curvature_radius_mm: float = _DEFAULT_CAVITY["curvature_radius_mm"],
                 depth_mm: float = _DEFAULT_CAVITY["depth_mm"], roughness_mm: float = _DEFAULT_CAVITY["roughness_mm"],
                 texture_px_per_mm: float = _DEFAULT_TEXTURE["px_per_mm"]) -> Phantom:
    """A random phantom: 1 to 3 residues of random shapes, placed apart inside the rim.

    Parameters
    ----------
    seed : int
        Seeds everything; the same seed gives an identical phantom.
    n_residues : int, optional
        1, 2 or 3; random when omitted (a hard case with two residues has at least two).
    shapes : sequence of str, optional
        Shapes to draw from (default: dot, ellipse, serrated_blob, star, tendril_blob, spot).
    placement : Placement
        Where the residues go (:class:`Placement`): by default each wholly within 72 % of the
        rim radius and 3 mm from the others; the trials place theirs within 85 %, 1.5 mm apart,
        with their hard cases (:data:`HARD_CASES`).
    name : str, optional
        Defaults to ``"random-<seed>"``.
    curvature_radius_mm, depth_mm, roughness_mm, texture_px_per_mm : float
        Cavity and texture parameters.

    Examples
    --------
    >>> p = make_phantom(3)
    >>> 1 <= len(p.residues) <= 3
    True
    """
    return Phantom(phantom_spec(seed, n_residues=n_residues, shapes=shapes, placement=placement, name=name,
                                curvature_radius_mm=curvature_radius_mm, depth_mm=depth_mm, roughness_mm=roughness_mm,
                                texture_px_per_mm=texture_px_per_mm))
