"""Structure from motion with pose priors (thesis section 4.1.2, Fig. 4.2, Table 4.1).

The steps:

1. ORB features of every frame, away from the black border and from specular highlights;
2. matching of neighbouring frames (a ratio test, then a robust fundamental-matrix fit as
   validation);
3. tracks: matches chained across frames;
4. frames added in order of best triangulation: the best-matched pair first, then always the
   frame that sees the most points already triangulated, registered by PnP;
5. triangulation of every track from all its views;
6. a global bundle adjustment (:mod:`.bundle_adjust`) with the robot's believed poses as
   priors, so the model is metric and in the world frame; then every track again, with the
   refined poses.

:func:`sparse_model` does steps 1-5 and returns a :class:`SparseModel`; :func:`refine_sparse`
does step 6 and returns :class:`SparsePoints`. ``reconstruct`` chains them with the dense stage.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import cv2
import numba
import numpy as np
from llvmlite import ir
from numba.core import cgutils
from numba.extending import intrinsic
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from ..geometry import Intrinsics, invert_transform, pixel_rays, project_points
from .._threads import in_threads
from .bundle_adjust import BundleAdjustment, bundle_adjust
from .options import BundleAdjustOptions, FeatureOptions, SparseOptions

__all__ = ["SparseModel", "SparsePoints", "build_tracks", "detect_features", "feature_mask", "match_pair",
           "neighbour_pairs", "ratio_matches", "refine_sparse", "register_frames", "reprojection_errors", "sparse_model",
           "triangulate_tracks"]


# --------------------------------------------------------------------------- features


def feature_mask(image: np.ndarray, *, border_px: int, specular: bool):
    """Grey image and the mask where features may be taken: inside the field, off highlights."""
    from ..imaging import specular_mask

    rgb = image if image.ndim == 3 else np.dstack([image] * 3)
    # local contrast equalisation: frames over the steep rim are dim and flat in contrast
    grey = cv2.createCLAHE(clipLimit=3.0, tileGridSize=(8, 8)).apply(cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY))
    lit = cv2.max(cv2.max(rgb[..., 0], rgb[..., 1]), rgb[..., 2]) > 0
    field = cv2.erode(lit.astype(np.uint8), np.ones((2 * border_px + 1,) * 2, np.uint8))
    if specular:
        field[specular_mask(rgb)] = 0
    return grey, field


def detect_features(grey: np.ndarray, mask: np.ndarray, n_features: int):
    """ORB keypoints (N, 2) and descriptors (N, 32) on one pyramid level (scan frames share scale)."""
    orb = cv2.ORB_create(nfeatures=n_features, nlevels=1, fastThreshold=5, edgeThreshold=15, patchSize=15)
    kps, des = orb.detectAndCompute(grey, mask)
    if des is None:
        return np.zeros((0, 2)), np.zeros((0, 32), np.uint8)
    return np.array([k.pt for k in kps], float), des


@intrinsic
def _popcount(typingctx, x):
    """The set bits of a uint64, as one POPCNT instruction (LLVM's ctpop)."""
    def codegen(context, builder, signature, args):
        fn = cgutils.get_or_insert_function(builder.module, ir.FunctionType(ir.IntType(64), [ir.IntType(64)]),
                                            "llvm.ctpop.i64")
        return builder.call(fn, args)
    return numba.types.uint64(numba.types.uint64), codegen


@numba.njit(cache=True, nogil=True)
def _ratio_matches(a, b, ratio):
    out = np.empty((a.shape[0], 2), np.int64)
    k = 0
    for i in range(a.shape[0]):
        best, second, j_best = 1 << 30, 1 << 30, -1
        for j in range(b.shape[0]):
            d = np.int64(0)
            for w in range(a.shape[1]):
                d += np.int64(_popcount(a[i, w] ^ b[j, w]))
            if d < best:
                best, second, j_best = d, best, j
            elif d < second:
                second = d
        if best < ratio * second:
            out[k, 0], out[k, 1] = i, j_best
            k += 1
    return out[:k]


def ratio_matches(des_i: np.ndarray, des_j: np.ndarray, ratio: float) -> np.ndarray:
    """Index pairs (a, b) whose nearest binary descriptor (Hamming distance) passes Lowe's ratio test.

    The same pairs as OpenCV's ``BFMatcher(NORM_HAMMING).knnMatch(k=2)`` followed by the test
    (a tie for the nearest fails it, so the tie's order does not matter), in about a quarter of
    its time on one core: the distances are POPCNT instructions on 64-bit words.

    Examples
    --------
    >>> a = np.array([[0b1111, 0], [0, 0]], np.uint8)
    >>> b = np.array([[0b0001, 0], [0b1111, 0xFF], [0, 0b0001]], np.uint8)
    >>> ratio_matches(a, b, 0.8).tolist()  # a's row 1 is one bit from b's rows 0 and 2: a tie
    [[0, 0]]
    """
    a, b = (np.ascontiguousarray(d, np.uint8) for d in (des_i, des_j))
    if a.ndim != 2 or b.ndim != 2 or a.shape[1] != b.shape[1]:
        raise ValueError(f"des_i and des_j must be (N, B) uint8 descriptors of one length, got {a.shape} and {b.shape}")
    if len(a) == 0 or len(b) < 2:
        return np.zeros((0, 2), np.int64)
    if a.shape[1] % 8:  # whole 64-bit words
        pad = 8 - a.shape[1] % 8
        a, b = (np.pad(d, ((0, 0), (0, pad))) for d in (a, b))
    return _ratio_matches(a.view(np.uint64), b.view(np.uint64), float(ratio))


def match_pair(des_i, des_j, pts_i, pts_j, *, ratio: float, threshold_px: float):
    """Inlier match index pairs (a, b): ratio test, then a robust epipolar fit (validation)."""
    if len(des_i) < 8 or len(des_j) < 8:
        return np.zeros((0, 2), int)
    ab = ratio_matches(des_i, des_j, ratio)
    if len(ab) < 8:
        return np.zeros((0, 2), int)
    p, q = pts_i[ab[:, 0]], pts_j[ab[:, 1]]
    try:  # epipolar validation: OpenCV's USAC fundamental-matrix estimator (1 ms a pair)
        F, inl = cv2.findFundamentalMat(p, q, cv2.USAC_FAST, threshold_px, 0.999)
    except cv2.error:
        return np.zeros((0, 2), int)
    if F is None or inl is None:
        return np.zeros((0, 2), int)
    ab = ab[inl.ravel().astype(bool)]
    # one keypoint, one partner
    _, first = np.unique(ab[:, 1], return_index=True)
    return ab[np.sort(first)]


def neighbour_pairs(centres: np.ndarray, *, factor: float = 1.3):
    """Frame pairs whose camera centres are within ``factor`` x the typical neighbour spacing."""
    n = len(centres)
    if n < 2:
        return []
    d = np.linalg.norm(centres[:, None, :2] - centres[None, :, :2], axis=2)
    np.fill_diagonal(d, np.inf)
    spacing = float(np.median(d.min(axis=1)))
    i, j = np.nonzero(np.triu(d <= factor * spacing, 1))
    return list(zip(i.tolist(), j.tolist()))


# --------------------------------------------------------------------------- tracks


def build_tracks(n_kps: list, matches: dict):
    """Chain pairwise matches into tracks: (track id per observation, frame, keypoint index).

    Tracks that see one frame twice are dropped (inconsistent chains).
    """
    offsets = np.concatenate([[0], np.cumsum(n_kps)])
    rows, cols = [], []
    for (i, j), ab in matches.items():
        rows.append(offsets[i] + ab[:, 0])
        cols.append(offsets[j] + ab[:, 1])
    total = int(offsets[-1])
    if not rows:
        return np.zeros(0, int), np.zeros(0, int), np.zeros(0, int)
    r, c = np.concatenate(rows), np.concatenate(cols)
    graph = coo_matrix((np.ones(len(r)), (r, c)), shape=(total, total))
    _, label = connected_components(graph, directed=False)
    used = np.zeros(total, bool)
    used[r] = used[c] = True
    node = np.nonzero(used)[0]
    frame = np.searchsorted(offsets, node, side="right") - 1
    kp = node - offsets[frame]
    track = label[node]
    # drop tracks with two observations in one frame
    key = track.astype(np.int64) * (len(n_kps) + 1) + frame
    uniq, counts = np.unique(key, return_counts=True)
    bad_tracks = np.unique(uniq[counts > 1] // (len(n_kps) + 1))
    ok = ~np.isin(track, bad_tracks)
    track, frame, kp = track[ok], frame[ok], kp[ok]
    _, track = np.unique(track, return_inverse=True)
    return track, frame, kp


# --------------------------------------------------------------------------- geometry


def _rays(pts: np.ndarray, cam_from_world: np.ndarray, intrinsics: Intrinsics):
    """Unit ray directions in the world and the camera centre for pixels ``pts`` of one camera."""
    rays = pixel_rays(pts, invert_transform(cam_from_world), intrinsics, undistort=False)
    return rays.unit_directions, rays.origins[0]


def triangulate_tracks(track, frame, uv, poses_cw, intrinsics: Intrinsics, n_tracks: int):
    """Least-squares ray intersection (the 'midpoint' of all rays) of every track: (T, 3) points
    (NaN where the rays do not fix one) and each track's widest triangulation angle [rad]."""
    A = np.zeros((n_tracks, 3, 3))
    b = np.zeros((n_tracks, 3))
    dirs = np.zeros((len(track), 3))
    for f in np.unique(frame):
        sel = frame == f
        d, c = _rays(uv[sel], poses_cw[f], intrinsics)
        dirs[sel] = d
        M = np.eye(3)[None] - d[:, :, None] * d[:, None, :]
        np.add.at(A, track[sel], M)
        np.add.at(b, track[sel], M @ c)
    ok = np.linalg.det(A) > 1e-9
    X = np.full((n_tracks, 3), np.nan)
    X[ok] = np.linalg.solve(A[ok], b[ok][:, :, None])[:, :, 0]
    # widest triangulation angle of each track (the quality that orders the frames)
    cos_min = np.ones(n_tracks)
    ref = np.zeros((n_tracks, 3))
    first = np.unique(track, return_index=True)[1]
    ref[track[first]] = dirs[first]
    np.minimum.at(cos_min, track, np.einsum("ij,ij->i", dirs, ref[track]))
    return X, np.arccos(np.clip(cos_min, -1, 1))


def reprojection_errors(X, track, frame, uv, poses_cw, intrinsics: Intrinsics):
    """Reprojection error [px] of every observation (NaN for a point behind its camera or not
    triangulated)."""
    err = np.full(len(track), np.inf)
    for f in np.unique(frame):
        sel = frame == f
        Xf = X[track[sel]]
        p = np.full((len(Xf), 2), np.nan)
        known = np.isfinite(Xf).all(axis=1)
        if known.any():
            p[known] = project_points(Xf[known], invert_transform(poses_cw[f]), intrinsics, distort=False)
        err[sel] = np.linalg.norm(p - uv[sel], axis=1)
    return err


# --------------------------------------------------------------------------- incremental order


def register_frames(track, frame, uv, poses_cw, intrinsics: Intrinsics, matches, n_frames, *, min_angle_rad: float,
                    max_move_mm: float = np.inf, max_turn_rad: float = np.inf):
    """Frames added in order of best triangulation (Table 4.1), each registered by PnP.

    Returns the order and the updated camera_from_world poses: the priors where PnP fails, or
    where its pose is more than ``max_move_mm`` or ``max_turn_rad`` from the prior
    (:class:`~.options.SparseOptions`).
    """
    K = intrinsics.matrix
    poses = [p.copy() for p in poses_cw]
    if not matches:
        return list(range(n_frames)), poses
    (i0, j0), _ = max(matches.items(), key=lambda kv: len(kv[1]))
    order = [i0, j0]
    registered = np.zeros(n_frames, bool)
    registered[[i0, j0]] = True
    n_tracks = int(track.max()) + 1
    X = np.full((n_tracks, 3), np.nan)

    def triangulate_new():
        seen = registered[frame]
        counts = np.bincount(track[seen], minlength=n_tracks)
        todo = (counts >= 2) & np.isnan(X[:, 0])
        sel = seen & todo[track]
        if sel.any():
            Xn, angle = triangulate_tracks(track[sel], frame[sel], uv[sel], poses, intrinsics, n_tracks)
            good = todo & (angle >= min_angle_rad) & np.isfinite(Xn[:, 0])
            X[good] = Xn[good]

    triangulate_new()
    while not registered.all():
        known = np.isfinite(X[track, 0]) & ~registered[frame]
        support = np.bincount(frame[known], minlength=n_frames).astype(float)
        support[registered] = -1
        nxt = int(np.argmax(support))
        sel = known & (frame == nxt)
        if sel.sum() >= 12:
            R0, t0 = poses[nxt][:3, :3], poses[nxt][:3, 3]
            rvec, _ = cv2.Rodrigues(R0)
            ok, rvec, tvec, inl = cv2.solvePnPRansac(X[track[sel]], uv[sel], K, None, rvec.copy(), t0.reshape(3, 1).copy(),
                                                     useExtrinsicGuess=True, reprojectionError=2.0, iterationsCount=100)
            if ok and inl is not None and len(inl) >= 12:
                T = np.eye(4)
                T[:3, :3] = cv2.Rodrigues(rvec)[0]
                T[:3, 3] = tvec.ravel()
                if _within(T, poses[nxt], max_move_mm, max_turn_rad):
                    poses[nxt] = T
        registered[nxt] = True
        order.append(nxt)
        triangulate_new()
    return order, poses


def _within(a_cw, b_cw, max_move_mm: float, max_turn_rad: float) -> bool:
    """Whether camera_from_world poses ``a_cw`` and ``b_cw`` put the camera within ``max_move_mm``
    of each other and turn it by at most ``max_turn_rad``."""
    R = a_cw[:3, :3] @ b_cw[:3, :3].T
    turn = np.arccos(np.clip((np.trace(R) - 1.0) / 2.0, -1.0, 1.0))
    move = np.linalg.norm(invert_transform(a_cw)[:3, 3] - invert_transform(b_cw)[:3, 3])
    return bool(move <= max_move_mm and turn <= max_turn_rad)


# --------------------------------------------------------------------------- the stages


@dataclass(frozen=True, eq=False)
class SparseModel:
    """Steps 1-5 of the structure from motion: features, matches, tracks, registration.

    Attributes
    ----------
    intrinsics : Intrinsics
        The one (undistorted) camera of all frames.
    greys, masks : list of ndarray
        Each frame's contrast-equalised grey image and where features may be taken.
    keypoints : list of (N_i, 2) ndarray
        Each frame's ORB keypoints [px]; ``descriptors`` their (N_i, 32) descriptors.
    matches : dict
        (i, j) -> (M, 2) validated keypoint index pairs of neighbouring frames i < j.
    track, frame : (O,) int ndarray
        The track and frame of every observation; ``uv`` (O, 2) its pixel.
    order : list of int
        Frames in the order they were added (best triangulation first).
    priors_cw : list of (4, 4) ndarray
        The robot's believed ``camera_from_world`` per frame.
    poses_cw : list of (4, 4) ndarray
        ``camera_from_world`` after registration by PnP (the prior where PnP failed).
    points : (T, 3) ndarray
        Every track triangulated with ``poses_cw`` (NaN where not); ``angle`` (T,) its widest
        triangulation angle [rad].
    observed : (O,) bool ndarray
        Observations whose reprojection error is under 4 x ``max_error_px``.
    timings : dict
        Seconds per step (``features``, ``matching``, ``triangulation``).
    """

    intrinsics: Intrinsics
    greys: list = field(repr=False)
    masks: list = field(repr=False)
    keypoints: list = field(repr=False)
    descriptors: list = field(repr=False)
    matches: dict = field(repr=False)
    track: np.ndarray = field(repr=False)
    frame: np.ndarray = field(repr=False)
    uv: np.ndarray = field(repr=False)
    order: list = field(repr=False)
    priors_cw: list = field(repr=False)
    poses_cw: list = field(repr=False)
    points: np.ndarray = field(repr=False)
    angle: np.ndarray = field(repr=False)
    observed: np.ndarray = field(repr=False)
    timings: dict = field(default_factory=dict, repr=False)

    @property
    def n_tracks(self) -> int:
        return len(self.points)

    def __repr__(self) -> str:
        return (f"SparseModel({len(self.greys)} frames, {len(self.matches)} matched pairs, "
                f"{self.n_tracks} tracks, {len(self.track)} observations)")

    def ba_observations(self, ba_points: int, min_angle_deg: float) -> np.ndarray:
        """The observations bundle adjustment uses: of the ``ba_points`` longest, widest tracks
        that are triangulated, seen twice or more within the error bound, and wide enough."""
        length = np.bincount(self.track[self.observed], minlength=self.n_tracks)
        usable = (length >= 2) & (self.angle >= np.radians(min_angle_deg)) & np.isfinite(self.points[:, 0])
        ranked = np.argsort(-(length + self.angle))  # long, wide tracks first
        chosen = ranked[usable[ranked]][:ba_points]
        return np.isin(self.track, chosen) & self.observed


@dataclass(frozen=True, eq=False)
class SparsePoints:
    """Step 6: the refined poses, and every track triangulated with them.

    Attributes
    ----------
    poses_cw : list of (4, 4) ndarray
        Refined ``camera_from_world`` per frame.
    bundle : BundleAdjustment or None
        The bundle adjustment's result (None with too few observations: the registered poses
        are kept).
    all_points : (T, 3) ndarray
        Every track re-triangulated; ``good`` (T,) the ones kept (triangulated, wide enough,
        RMS reprojection error within ``max_error_px``).
    points, errors, colors : ndarray
        The kept points (K, 3), their RMS reprojection errors [px] and the RGB of their first
        view.
    timings : dict
        Seconds (``bundle_adjustment``).
    """

    poses_cw: list = field(repr=False)
    bundle: BundleAdjustment | None = field(repr=False)
    all_points: np.ndarray = field(repr=False)
    good: np.ndarray = field(repr=False)
    points: np.ndarray = field(repr=False)
    errors: np.ndarray = field(repr=False)
    colors: np.ndarray = field(repr=False)
    timings: dict = field(default_factory=dict, repr=False)

    def __repr__(self) -> str:
        med = float(np.median(self.errors)) if len(self.errors) else float("nan")
        return f"SparsePoints({len(self.points)} points, median error {med:.2f} px)"


def sparse_model(frames, features: FeatureOptions = FeatureOptions(),
                 sparse: SparseOptions = SparseOptions()) -> SparseModel:
    """Steps 1-5 on preprocessed frames that share one camera (checked by ``reconstruct``).

    Raises
    ------
    ValueError
        When no frame pair has ``features.min_matches`` validated matches.
    """
    t = {}
    t0 = time.perf_counter()
    intrinsics = frames[0].intrinsics
    n = len(frames)
    def frame_features(f):
        g, m = feature_mask(f.image, border_px=features.border_px, specular=features.specular)
        return (g, m) + detect_features(g, m, features.n_features)

    greys, masks, keypoints, descriptors = (list(c) for c in zip(*in_threads(frame_features, frames)))
    t["features"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    priors_cw = [np.linalg.inv(f.world_from_camera) for f in frames]
    centres = np.array([f.world_from_camera[:3, 3] for f in frames])
    pairs = neighbour_pairs(centres)
    found = in_threads(lambda ij: match_pair(descriptors[ij[0]], descriptors[ij[1]], keypoints[ij[0]], keypoints[ij[1]],
                                             ratio=features.ratio, threshold_px=features.ransac_px), pairs)
    matches = {ij: ab for ij, ab in zip(pairs, found) if len(ab) >= features.min_matches}
    t["matching"] = time.perf_counter() - t0
    if not matches:
        raise ValueError("frames share no validated feature matches: is the scan overlapping and textured?")

    t0 = time.perf_counter()
    track, frame, kp = build_tracks([len(p) for p in keypoints], matches)
    uv = np.array([keypoints[f][k] for f, k in zip(frame, kp)]).reshape(-1, 2)
    order, poses_cw = register_frames(track, frame, uv, priors_cw, intrinsics, matches, n,
                                      min_angle_rad=np.radians(sparse.min_angle_deg), max_move_mm=sparse.max_move_mm,
                                      max_turn_rad=np.radians(sparse.max_turn_deg))
    n_tracks = int(track.max()) + 1
    X, angle = triangulate_tracks(track, frame, uv, poses_cw, intrinsics, n_tracks)
    err = reprojection_errors(X, track, frame, uv, poses_cw, intrinsics)
    t["triangulation"] = time.perf_counter() - t0
    return SparseModel(intrinsics, greys, masks, keypoints, descriptors, matches, track, frame, uv,
                       [int(o) for o in order], priors_cw, poses_cw, X, angle, err < 4 * sparse.max_error_px, t)


def refine_sparse(model: SparseModel, frames, bundle: BundleAdjustOptions = BundleAdjustOptions(),
                  sparse: SparseOptions = SparseOptions()) -> SparsePoints:
    """Step 6: bundle adjustment of ``model`` with its pose priors, then every track again."""
    if not isinstance(model, SparseModel):
        raise TypeError(f"model must be a SparseModel, got {type(model).__name__}")
    t0 = time.perf_counter()
    track, frame, uv, intrinsics = model.track, model.frame, model.uv, model.intrinsics
    sel = model.ba_observations(bundle.ba_points, sparse.min_angle_deg)
    result = None
    poses_cw = model.poses_cw
    if sel.sum() >= 20:
        result = bundle_adjust(model.points, track[sel], frame[sel], uv[sel], model.poses_cw, model.priors_cw,
                               intrinsics.matrix, sigma_mm=bundle.prior_sigma_mm,
                               sigma_rad=np.radians(bundle.prior_sigma_deg), f_scale_px=bundle.huber_px,
                               max_iter=bundle.max_iter)
        poses_cw = result.poses_cw
    n_tracks = model.n_tracks
    X, angle = triangulate_tracks(track, frame, uv, poses_cw, intrinsics, n_tracks)
    err = reprojection_errors(X, track, frame, uv, poses_cw, intrinsics)
    rms = np.sqrt(np.bincount(track, weights=np.where(np.isfinite(err), err, 1e6) ** 2, minlength=n_tracks)
                  / np.maximum(np.bincount(track, minlength=n_tracks), 1))
    good = np.isfinite(X[:, 0]) & (angle >= np.radians(sparse.min_angle_deg)) & (rms <= sparse.max_error_px)
    first = np.unique(track, return_index=True)[1]
    colour_of = np.zeros((n_tracks, 3), np.uint8)
    colour_of[track[first]] = [frames[frame[k]].image[int(uv[k, 1]), int(uv[k, 0])] for k in first]
    return SparsePoints(poses_cw, result, X, good, X[good], rms[good], colour_of[good],
                        {"bundle_adjustment": time.perf_counter() - t0})
