"""The cavity's 3D model from an SFE scan (thesis section 4.1.2, Fig. 4.2, Table 4.1).

``reconstruct`` chains four stages, each with a typed result and its own options object
(:mod:`.options`):

1. :func:`~.sfm.sparse_model` (:class:`~.options.FeatureOptions`, :class:`~.options.SparseOptions`):
   ORB, validated matches, tracks, frames in order of best triangulation, triangulation;
2. :func:`~.sfm.refine_sparse` (:class:`~.options.BundleAdjustOptions`): the global bundle
   adjustment of :mod:`.bundle_adjust` with the robot's poses as priors, every track again;
3. :func:`~.dense.dense_points` (:class:`~.options.DenseOptions`): neighbouring frames rectified
   with the refined poses, matched, fused on a 0.1 mm grid;
4. :func:`reject_outliers`: the final robust check.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field, replace

import numpy as np

from .._validate import as_positive_float
from ..frames import Frame
from .dense import dense_points
from .options import BundleAdjustOptions, DenseOptions, FeatureOptions, SparseOptions
from .sfm import refine_sparse, sparse_model

__all__ = ["Reconstruction", "reconstruct", "reject_outliers", "scan_footprint", "save_ply", "load_ply"]


@dataclass(frozen=True, eq=False)
class Reconstruction:
    """A metric point cloud of the cavity in the world frame.

    Attributes
    ----------
    points : (N, 3) ndarray
        World points [mm].
    colors : (N, 3) uint8 ndarray
        RGB colour of each point.
    errors : (N,) ndarray
        Reprojection error of each point [px]: RMS over the views that made it. For a dense
        point, each contributing pixel's ray point moved to the fused height, reprojected.
    poses : list of (4, 4) ndarray
        Refined ``world_from_camera`` of every frame, in input order.
    prior_poses : list of (4, 4) ndarray
        The poses the frames came with (the robot's belief).
    is_dense : (N,) bool ndarray
        True for points from dense stereo, False for triangulated feature tracks.
    order : list of int
        The order in which frames were added (best triangulation first).
    matches : dict
        (i, j) -> (K, 2, 2) matched pixel pairs [[u_i, v_i], [u_j, v_j]] of each frame pair.
    timings : dict
        Seconds per step.
    """

    points: np.ndarray
    colors: np.ndarray
    errors: np.ndarray
    poses: list
    prior_poses: list
    is_dense: np.ndarray
    order: list
    matches: dict = field(repr=False)
    timings: dict = field(default_factory=dict)

    def __repr__(self) -> str:
        return (f"Reconstruction({len(self.points)} points ({int(self.is_dense.sum())} dense), "
                f"{len(self.poses)} frames, median error {np.median(self.errors):.2f} px, "
                f"{sum(self.timings.values()):.2f} s)")

    @property
    def sparse_points(self) -> np.ndarray:
        return self.points[~self.is_dense]

    def refined_frames(self, frames) -> list:
        """``frames`` with their poses replaced by the refined ones."""
        if len(frames) != len(self.poses):
            raise ValueError(f"frames must be the {len(self.poses)} frames reconstructed, got {len(frames)}")
        return [replace(f, world_from_camera=T) for f, T in zip(frames, self.poses)]

    def to_ply(self, path):
        """Write the points and colours as PLY (open3d)."""
        return save_ply(path, self.points, self.colors)


def save_ply(path, points, colors=None):
    """Write ``points`` (N, 3) [mm] and optional uint8 ``colors`` (N, 3) as a PLY file via open3d."""
    import open3d as o3d

    from .._validate import as_points

    pts = as_points(points, "points", dim=3)
    pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(pts))
    if colors is not None:
        c = np.asarray(colors)
        if c.shape != pts.shape:
            raise ValueError(f"colors must have shape {pts.shape}, got {c.shape}")
        pc.colors = o3d.utility.Vector3dVector(c.astype(float) / (255.0 if c.dtype == np.uint8 else 1.0))
    if not o3d.io.write_point_cloud(str(path), pc):
        raise OSError(f"could not write {path}")
    return path


def load_ply(path):
    """Read a PLY point cloud: (points (N, 3), colors (N, 3) uint8 or None)."""
    import open3d as o3d

    pc = o3d.io.read_point_cloud(str(path))
    if not pc.has_points():
        raise ValueError(f"{path} holds no points (missing or not a point cloud)")
    pts = np.asarray(pc.points, float)
    cols = (np.clip(np.asarray(pc.colors) * 255.0 + 0.5, 0, 255).astype(np.uint8) if pc.has_colors() else None)
    return pts, cols


def _rc_inliers(points: np.ndarray, *, tol_mm: float, rounds: int = 2) -> np.ndarray:
    """Points that lie on the cavity: within tol (or 6 robust sigmas) of a smooth TPS surface
    through the points, refitted once without the outliers."""
    from .surface import fit_surface

    keep = np.ones(len(points), bool)
    for _ in range(rounds):
        s = fit_surface(points[keep], smoothing=1.0, spacing_mm=0.5)
        resid = points[:, 2] - s.height(points[:, 0], points[:, 1])
        resid = np.where(np.isfinite(resid), resid, np.inf)
        mad = 1.4826 * np.median(np.abs(resid[keep]))
        keep = np.abs(resid) <= max(tol_mm, 6.0 * mad)
    return keep


def scan_footprint(frames, z: float, *, margin_mm: float = 1.0):
    """The XY region the scan saw: the convex hull of every frame's image corners cast onto the
    plane at height ``z`` [mm] (for example the cloud's median height), grown by ``margin_mm``.

    A frame looking through the plane nowhere (a ray parallel to it) contributes its centre only.
    """
    import shapely
    from shapely.geometry import MultiPoint

    from ..geometry import pixel_rays

    corners = []
    for f in frames:
        h, w = f.image.shape[:2]
        px = np.array([[0, 0], [w - 1, 0], [w - 1, h - 1], [0, h - 1]], float)
        rays = pixel_rays(px, f.world_from_camera, f.intrinsics)
        dz = rays.directions[:, 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            t = (z - rays.origins[:, 2]) / dz
        ok = np.isfinite(t) & (t > 0)
        corners.append(rays.origins[ok, :2] + t[ok, None] * rays.directions[ok, :2])
        corners.append(f.world_from_camera[None, :2, 3])
    return shapely.buffer(MultiPoint(np.vstack(corners)).convex_hull, float(margin_mm))


def reject_outliers(points, *, footprint=None, support_radius_mm: float = 1.0, min_support: int = 2,
                    tol_mm: float = 0.1) -> np.ndarray:
    """Which points to keep: inside the scanned footprint, supported by neighbours, and on a smooth surface.

    Parameters
    ----------
    points : (N, 3) array_like
        The cloud [mm].
    footprint : shapely Polygon, optional
        The XY region the scan saw (:func:`scan_footprint`); points outside it are dropped.
    support_radius_mm, min_support
        A point needs at least ``min_support`` other points within ``support_radius_mm``: no
        neighbour supports a lone point, and a smooth surface fitted through the cloud would
        simply bend to it.
    tol_mm : float
        Then points farther than this (or 6 robust standard deviations) from a smooth TPS
        surface through the rest are dropped, in two rounds.

    Returns
    -------
    (N,) bool ndarray

    Examples
    --------
    >>> g = np.mgrid[0:5:0.25, 0:5:0.25].reshape(2, -1).T
    >>> cloud = np.vstack([np.column_stack([g, np.zeros(len(g))]), [[20.0, 20.0, 30.0]]])
    >>> keep = reject_outliers(cloud)
    >>> int(keep.sum()), bool(keep[-1])
    (400, False)
    """
    from .._validate import as_points

    pts = as_points(points, "points", dim=3, min_points=1)
    keep = np.ones(len(pts), bool)
    if footprint is not None:
        import shapely

        keep &= shapely.contains_xy(footprint, pts[:, 0], pts[:, 1])
    if min_support > 0 and keep.sum() > min_support:
        idx = np.flatnonzero(keep)
        keep[idx[~_supported(pts[idx], float(support_radius_mm), int(min_support))]] = False
    if keep.sum() >= 50:
        idx = np.flatnonzero(keep)
        keep[idx[~_rc_inliers(pts[idx], tol_mm=tol_mm)]] = False
    return keep


def _supported(points: np.ndarray, radius: float, min_support: int) -> np.ndarray:
    """Which points have at least ``min_support`` others within ``radius`` (a point at the radius
    counts): the (min_support + 1)-th nearest point, the point itself included, within it. The
    same as counting every point of the ball, without counting past the few it needs."""
    from scipy.spatial import cKDTree

    k = min_support + 1
    d, _ = cKDTree(points).query(points, k=k, distance_upper_bound=np.nextafter(radius, np.inf))
    return d.reshape(len(points), k)[:, -1] <= radius


def _rc_check_frames(frames) -> list:
    if isinstance(frames, (str, bytes)) or not hasattr(frames, "__len__"):
        raise TypeError(f"frames must be a list of Frame, got {type(frames).__name__}")
    frames = list(frames)
    if len(frames) < 2:
        raise ValueError(f"frames must hold at least 2 frames, got {len(frames)}")
    for k, f in enumerate(frames):
        if not isinstance(f, Frame):
            raise TypeError(f"frames[{k}] must be a Frame, got {type(f).__name__}")
    K0 = frames[0].intrinsics
    if any(f.intrinsics != K0 for f in frames):
        raise ValueError("frames must share one camera (the same intrinsics)")
    if K0.distortion and any(abs(c) > 0 for c in K0.distortion):
        raise ValueError("frames must be preprocessed (undistorted): preprocess_frame first")
    return frames


def reconstruct(frames, *, n_features: int = 1000, ratio: float = 0.8, ransac_px: float = 1.0,
                specular: bool = True, border_px: int = 8, min_angle_deg: float = 2.0,
                max_error_px: float = 2.0, prior_sigma_mm: float = 1.0, prior_sigma_deg: float = 1.0,
                registration_sigmas: float = 3.0,
                ba_points: int = 4000, dense: bool = True, dense_scale: float = 0.5, dense_block: int = 5,
                dense_stride: int = 2, cell_mm: float = 0.1, fuse_tol_mm: float = 0.08,
                min_pairs: int = 2, outlier_mm: float = 0.1) -> Reconstruction:
    """Reconstruct the cavity's surface from a scan (thesis Fig. 4.2), in the world frame.

    Parameters
    ----------
    frames : list of Frame
        Preprocessed (undistorted) SFE frames with the robot's believed poses, all from one
        camera; a raster scan (``World.scan()``) or frames loaded with ``load_frames``.
    n_features, ratio, ransac_px
        ORB features per frame, the matcher's ratio test, and the epipolar threshold [px] of
        the robust fundamental-matrix fit that validates matches.
    specular : bool
        Take features, and dense matches, only away from specular highlights (§4.1.2).
    border_px : int
        Margin kept from the black border of the circular field [px].
    min_angle_deg : float
        Tracks narrower than this triangulation angle are not triangulated.
    max_error_px : float
        Points with a larger RMS reprojection error are dropped.
    prior_sigma_mm, prior_sigma_deg : float
        Uncertainty of the believed camera positions and orientations: the weight of the pose
        priors in bundle adjustment. The defaults are for the robot's kinematic belief; pass the
        tracker's accuracy for tracked poses, as the procedure does (its ``pose_sigma_mm`` and
        ``pose_sigma_deg``).
    registration_sigmas : float
        A frame's PnP registration replaces its prior pose only within this many of the priors'
        sigmas, in position and in orientation (:class:`~.options.SparseOptions`'s
        ``max_move_mm``, ``max_turn_deg``); beyond, the frame keeps its prior. On feature-sparse
        patches PnP-RANSAC lands cameras up to 11 mm and 49 degrees off, and bundle adjustment
        started there does not come back.
    ba_points : int
        Tracks used in bundle adjustment (the longest); all are re-triangulated afterwards.
    dense : bool
        Add dense stereo points from neighbouring frames.
    dense_scale, dense_block, dense_stride
        Resolution of the stereo matching (a share of the frame), SGBM block size [px], and
        the step between the pixels turned into points.
    cell_mm, fuse_tol_mm, min_pairs
        Fusion of the dense points: grid cell [mm], how far from its cell's median height a
        point may be [mm], and from how many different stereo pairs a cell needs agreeing
        points (1 keeps what only one pair saw).
    outlier_mm : float
        Finally (:func:`reject_outliers`), points outside the scanned footprint and points
        with fewer than two neighbours within 1 mm are dropped, then points farther than this
        (or 6 robust standard deviations, whichever is more) from a smooth surface through
        the rest [mm].

    Returns
    -------
    Reconstruction

    Raises
    ------
    TypeError, ValueError
        For bad frames, and for a keyword of the wrong type or out of range: each group is
        checked by its options object (``n_features=999.7`` is a ``TypeError``, not 999).

    Notes
    -----
    The keywords are grouped into :class:`~.options.FeatureOptions` (``n_features`` to
    ``border_px``), :class:`~.options.SparseOptions` (``min_angle_deg``, ``max_error_px``),
    :class:`~.options.BundleAdjustOptions` (``prior_sigma_*``, ``ba_points``) and
    :class:`~.options.DenseOptions` (``dense`` to ``min_pairs``), and the stages are called in
    turn: :func:`~.sfm.sparse_model`, :func:`~.sfm.refine_sparse`, :func:`~.dense.dense_points`,
    :func:`reject_outliers`. Call them yourself to look between the stages.
    """
    frames = _rc_check_frames(frames)
    features = FeatureOptions(n_features=n_features, ratio=ratio, ransac_px=ransac_px, specular=specular,
                              border_px=border_px)
    bundle = BundleAdjustOptions(prior_sigma_mm=prior_sigma_mm, prior_sigma_deg=prior_sigma_deg, ba_points=ba_points)
    gate = as_positive_float(registration_sigmas, "registration_sigmas")
    sparse_options = SparseOptions(min_angle_deg=min_angle_deg, max_error_px=max_error_px,
                                   max_move_mm=gate * bundle.prior_sigma_mm, max_turn_deg=gate * bundle.prior_sigma_deg)
    dense_options = DenseOptions(dense=dense, dense_scale=dense_scale, dense_block=dense_block,
                                 dense_stride=dense_stride, cell_mm=cell_mm, fuse_tol_mm=fuse_tol_mm,
                                 min_pairs=min_pairs)
    outlier_mm = as_positive_float(outlier_mm, "outlier_mm")

    model = sparse_model(frames, features, sparse_options)
    sparse = refine_sparse(model, frames, bundle, sparse_options)
    dense_result = dense_points(model, sparse, frames, dense_options, max_error_px=sparse_options.max_error_px)
    t = {**model.timings, **sparse.timings, **dense_result.timings}

    t0 = time.perf_counter()
    points = np.vstack([sparse.points, dense_result.points])
    refined = [replace(f, world_from_camera=np.linalg.inv(T)) for f, T in zip(frames, sparse.poses_cw)]
    footprint = scan_footprint(refined, float(np.median(points[:, 2])) if len(points) else 0.0)
    keep = reject_outliers(points, footprint=footprint, tol_mm=outlier_mm)
    n_sparse = len(sparse.points)
    t["outliers"] = time.perf_counter() - t0

    pair_px = {(i, j): np.stack([model.keypoints[i][ab[:, 0]], model.keypoints[j][ab[:, 1]]], axis=1)
               for (i, j), ab in model.matches.items()}
    return Reconstruction(
        points=points[keep],
        colors=np.vstack([sparse.colors, dense_result.colors])[keep],
        errors=np.concatenate([sparse.errors, dense_result.errors])[keep],
        poses=[np.linalg.inv(T) for T in sparse.poses_cw],
        prior_poses=[f.world_from_camera.copy() for f in frames],
        is_dense=(np.arange(len(points)) >= n_sparse)[keep],
        order=list(model.order),
        matches=pair_px,
        timings=t,
    )
