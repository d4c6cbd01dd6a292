"""Structure from motion with pose priors (thesis section 4.1.2, Fig. 4.2, Table 4.1).

The steps:

1. ORB features of every frame, away from the black border and from specular highlights;
2. matching of neighbouring frames (a ratio test, then a robust fundamental-matrix fit as
   validation);
3. tracks: matches chained across frames;
4. frames added in order of best triangulation: the best-matched pair first, then always the
   frame that sees the most points already triangulated, registered by PnP;
5. triangulation of every track from all its views;
6. a global bundle adjustment (Levenberg-Marquardt with analytic Jacobians on the Schur
   complement, Huber-robust). The robot's believed poses enter as priors, so the model is
   metric and in the world frame.
"""

from __future__ import annotations

import cv2
import numba
import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial.transform import Rotation

__all__ = []  # internal: the public entry point is toolkit.reconstruction.reconstruct


# --------------------------------------------------------------------------- features


def _sfm_masks(image: np.ndarray, *, border_px: int, specular: bool):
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


def _sfm_detect(grey: np.ndarray, mask: np.ndarray, n_features: int):
    """ORB keypoints (N, 2) and descriptors (N, 32) on one pyramid level (scan frames share scale)."""
    orb = cv2.ORB_create(nfeatures=n_features, nlevels=1, fastThreshold=5, edgeThreshold=15, patchSize=15)
    kps, des = orb.detectAndCompute(grey, mask)
    if des is None:
        return np.zeros((0, 2)), np.zeros((0, 32), np.uint8)
    return np.array([k.pt for k in kps], float), des


def _sfm_match(des_i, des_j, pts_i, pts_j, K: np.ndarray, *, ratio: float, threshold_px: float):
    """Inlier match index pairs (a, b): ratio test, then a robust epipolar fit (validation)."""
    if len(des_i) < 8 or len(des_j) < 8:
        return np.zeros((0, 2), int)
    knn = cv2.BFMatcher(cv2.NORM_HAMMING).knnMatch(des_i, des_j, k=2)
    pairs = [(m.queryIdx, m.trainIdx) for m, *rest in knn if rest and m.distance < ratio * rest[0].distance]
    if len(pairs) < 8:
        return np.zeros((0, 2), int)
    ab = np.array(pairs, int)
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


def _sfm_neighbour_pairs(centres: np.ndarray, *, factor: float = 1.3):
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


def _sfm_tracks(n_kps: list, matches: dict):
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


def _sfm_rays(pts: np.ndarray, cam_from_world: np.ndarray, K: np.ndarray):
    """Unit ray directions in the world and camera centres for pixels ``pts`` of one camera."""
    R, t = cam_from_world[:3, :3], cam_from_world[:3, 3]
    xy = np.column_stack([(pts[:, 0] - K[0, 2]) / K[0, 0], (pts[:, 1] - K[1, 2]) / K[1, 1], np.ones(len(pts))])
    d = xy @ R  # R^T x
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    return d, -R.T @ t


def _sfm_triangulate(track, frame, uv, poses_cw, K, n_tracks):
    """Least-squares ray intersection (the 'midpoint' of all rays) of every track; (P, 3) and angle."""
    A = np.zeros((n_tracks, 3, 3))
    b = np.zeros((n_tracks, 3))
    dirs = np.zeros((len(track), 3))
    for f in np.unique(frame):
        sel = frame == f
        d, c = _sfm_rays(uv[sel], poses_cw[f], K)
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


def _sfm_project(X: np.ndarray, cam_from_world: np.ndarray, K: np.ndarray) -> np.ndarray:
    Xc = X @ cam_from_world[:3, :3].T + cam_from_world[:3, 3]
    return np.column_stack([K[0, 0] * Xc[:, 0] / Xc[:, 2] + K[0, 2], K[1, 1] * Xc[:, 1] / Xc[:, 2] + K[1, 2]])


def _sfm_errors(X, track, frame, uv, poses_cw, K):
    """Reprojection error [px] of every observation."""
    err = np.full(len(track), np.inf)
    for f in np.unique(frame):
        sel = frame == f
        p = _sfm_project(X[track[sel]], poses_cw[f], K)
        err[sel] = np.linalg.norm(p - uv[sel], axis=1)
    return err


# --------------------------------------------------------------------------- incremental order


def _sfm_register(track, frame, uv, poses_cw, K, matches, n_frames, *, min_angle_rad: float):
    """Frames added in order of best triangulation (Table 4.1), each registered by PnP.

    Returns the order and the updated camera_from_world poses (priors where PnP fails).
    """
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
            Xn, angle = _sfm_triangulate(track[sel], frame[sel], uv[sel], poses, K, n_tracks)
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
                poses[nxt] = T
        registered[nxt] = True
        order.append(nxt)
        triangulate_new()
    return order, poses


# --------------------------------------------------------------------------- bundle adjustment


@numba.njit(cache=True)
def _ba_linearize(R, t, P, frame, ti, uv, fx, fy, cx, cy, f_scale, n_cam, n_pts):
    """Gauss-Newton blocks of the reprojection terms (Huber-IRLS weighted): Hcc, bc, Hpp, bp, Hcp."""
    n = len(frame)
    Hcc = np.zeros((n_cam, 6, 6))
    bc = np.zeros((n_cam, 6))
    Hpp = np.zeros((n_pts, 3, 3))
    bp = np.zeros((n_pts, 3))
    Hcp = np.zeros((n, 6, 3))
    Jc = np.zeros((2, 6))
    Jp = np.zeros((2, 3))
    for k in range(n):
        c, q = frame[k], ti[k]
        X = np.empty(3)
        for i in range(3):
            X[i] = R[c, i, 0] * P[q, 0] + R[c, i, 1] * P[q, 1] + R[c, i, 2] * P[q, 2]
        x, y, z = X[0] + t[c, 0], X[1] + t[c, 1], X[2] + t[c, 2]
        if z <= 1e-3:
            continue  # behind the camera: no gradient (a fixed penalty in the cost)
        ru = fx * x / z + cx - uv[k, 0]
        rv = fy * y / z + cy - uv[k, 1]
        a = np.sqrt(ru * ru + rv * rv)
        w = 1.0 if a <= f_scale else f_scale / a
        # d(pi)/d(Xc)
        j00, j02 = fx / z, -fx * x / (z * z)
        j11, j12 = fy / z, -fy * y / (z * z)
        # d(Xc)/d(dw) = -[R X]x ;  columns: dw0, dw1, dw2
        # -[v]x = [[0, v2, -v1], [-v2, 0, v0], [v1, -v0, 0]]
        v0, v1, v2 = X[0], X[1], X[2]
        Jc[0, 0] = j02 * v1
        Jc[0, 1] = j00 * v2 - j02 * v0
        Jc[0, 2] = -j00 * v1
        Jc[1, 0] = -j11 * v2 + j12 * v1
        Jc[1, 1] = -j12 * v0
        Jc[1, 2] = j11 * v0
        Jc[0, 3], Jc[0, 4], Jc[0, 5] = j00, 0.0, j02
        Jc[1, 3], Jc[1, 4], Jc[1, 5] = 0.0, j11, j12
        for i in range(3):
            Jp[0, i] = j00 * R[c, 0, i] + j02 * R[c, 2, i]
            Jp[1, i] = j11 * R[c, 1, i] + j12 * R[c, 2, i]
        for i in range(6):
            bc[c, i] -= w * (Jc[0, i] * ru + Jc[1, i] * rv)
            for j in range(6):
                Hcc[c, i, j] += w * (Jc[0, i] * Jc[0, j] + Jc[1, i] * Jc[1, j])
            for j in range(3):
                Hcp[k, i, j] = w * (Jc[0, i] * Jp[0, j] + Jc[1, i] * Jp[1, j])
        for i in range(3):
            bp[q, i] -= w * (Jp[0, i] * ru + Jp[1, i] * rv)
            for j in range(3):
                Hpp[q, i, j] += w * (Jp[0, i] * Jp[0, j] + Jp[1, i] * Jp[1, j])
    return Hcc, bc, Hpp, bp, Hcp


@numba.njit(cache=True)
def _ba_schur(Hcc_d, bc, Hpp_inv, bp, Hcp, frame, by_pt, pt_starts, n_cam):
    """The reduced camera system S dc = rhs: S = Hcc - sum Hcp Hpp^-1 Hpc over shared points."""
    S = np.zeros((6 * n_cam, 6 * n_cam))
    rhs = np.zeros(6 * n_cam)
    for c in range(n_cam):
        for i in range(6):
            rhs[6 * c + i] = bc[c, i]
            for j in range(6):
                S[6 * c + i, 6 * c + j] = Hcc_d[c, i, j]
    n_pts = len(pt_starts) - 1
    Y = np.zeros((6, 3))
    for q in range(n_pts):
        Hi = Hpp_inv[q]
        for ia in range(pt_starts[q], pt_starts[q + 1]):
            a = by_pt[ia]
            ca = frame[a]
            for i in range(6):
                for j in range(3):
                    Y[i, j] = Hcp[a, i, 0] * Hi[0, j] + Hcp[a, i, 1] * Hi[1, j] + Hcp[a, i, 2] * Hi[2, j]
            for i in range(6):
                rhs[6 * ca + i] -= Y[i, 0] * bp[q, 0] + Y[i, 1] * bp[q, 1] + Y[i, 2] * bp[q, 2]
            for ib in range(pt_starts[q], pt_starts[q + 1]):
                b = by_pt[ib]
                cb = frame[b]
                for i in range(6):
                    for j in range(6):
                        S[6 * ca + i, 6 * cb + j] -= Y[i, 0] * Hcp[b, j, 0] + Y[i, 1] * Hcp[b, j, 1] + Y[i, 2] * Hcp[b, j, 2]
    return S, rhs


def _sfm_skew(v: np.ndarray) -> np.ndarray:
    """[v]x for every row of v: (N, 3) -> (N, 3, 3)."""
    z = np.zeros(len(v))
    return np.stack([np.stack([z, -v[:, 2], v[:, 1]], 1), np.stack([v[:, 2], z, -v[:, 0]], 1),
                     np.stack([-v[:, 1], v[:, 0], z], 1)], 1)


def _sfm_bundle_adjust(X, track, frame, uv, poses_cw, priors_cw, K, *, sigma_mm: float, sigma_rad: float,
                       f_scale_px: float, max_iter: int = 15):
    """Global bundle adjustment with soft pose priors: Levenberg-Marquardt on the Schur complement.

    Residuals: every observation's reprojection error [px] (Huber-weighted beyond
    ``f_scale_px``), and per camera its centre's offset from the believed one over
    ``sigma_mm`` and its rotation's over ``sigma_rad``. Cameras update on the left,
    R <- exp([dw]x) R; with analytic Jacobians, the reduced camera system is small (6 per
    frame) and each iteration costs a few milliseconds.

    Returns refined camera_from_world poses, points, and a summary dict.
    """
    n_cam = len(poses_cw)
    pts_idx = np.unique(track)
    remap = -np.ones(int(track.max()) + 1, int)
    remap[pts_idx] = np.arange(len(pts_idx))
    ti = remap[track]
    n_pts, n_obs = len(pts_idx), len(track)
    R = np.array([T[:3, :3] for T in poses_cw])
    t = np.array([T[:3, 3] for T in poses_cw])
    P = X[pts_idx].copy()
    R0 = np.array([T[:3, :3] for T in priors_cw])
    C0 = np.array([-T[:3, :3].T @ T[:3, 3] for T in priors_cw])
    fx, fy, cx, cy = K[0, 0], K[1, 1], K[0, 2], K[1, 2]

    def evaluate(R, t, P):
        Xc = np.einsum("nij,nj->ni", R[frame], P[ti]) + t[frame]
        z = Xc[:, 2]
        front = z > 1e-3
        zs = np.where(front, z, 1.0)
        proj = np.column_stack([fx * Xc[:, 0] / zs + cx, fy * Xc[:, 1] / zs + cy])
        r = np.where(front[:, None], proj - uv, 50.0)  # behind the camera: a fixed, large error
        C = -np.einsum("nji,nj->ni", R, t)
        rc = (C - C0) / sigma_mm
        rr = Rotation.from_matrix(np.einsum("nij,nkj->nik", R, R0)).as_rotvec() / sigma_rad
        return r, rc, rr

    def cost(r, rc, rr):
        a = np.linalg.norm(r, axis=1)
        huber = np.where(a <= f_scale_px, 0.5 * a * a, f_scale_px * (a - 0.5 * f_scale_px))
        return float(huber.sum() + 0.5 * (rc**2).sum() + 0.5 * (rr**2).sum())

    # fixed sparsity: the observations of each point, built once
    by_pt = np.argsort(ti, kind="stable")
    pt_starts = np.searchsorted(ti[by_pt], np.arange(n_pts))
    pt_bounds = np.concatenate([pt_starts, [n_obs]])

    r, rc, rr = evaluate(R, t, P)
    current = cost(r, rc, rr)
    start = current
    lam = 1e-3
    it = 0
    eye3, eye6 = np.eye(3), np.eye(6)
    for it in range(1, max_iter + 1):
        Hcc, bc, Hpp, bp, Hcp = _ba_linearize(R, t, P, frame, ti, uv, fx, fy, cx, cy, f_scale_px, n_cam, n_pts)
        # priors: dC/d(dw) = -R^T [t]x, dC/dt = -R^T; d(log R R0^T)/d(dw) ~ I
        Rt = np.transpose(R, (0, 2, 1))
        JC = np.concatenate([-(Rt @ _sfm_skew(t)), -Rt], axis=2) / sigma_mm
        JR = np.concatenate([np.broadcast_to(eye3, (n_cam, 3, 3)), np.zeros((n_cam, 3, 3))], axis=2) / sigma_rad
        JCT, JRT = np.transpose(JC, (0, 2, 1)), np.transpose(JR, (0, 2, 1))
        Hcc = Hcc + JCT @ JC + JRT @ JR
        bc = bc - (JCT @ rc[:, :, None])[:, :, 0] - (JRT @ rr[:, :, None])[:, :, 0]

        improved = False
        for _ in range(8):  # Levenberg-Marquardt: raise the damping until the cost falls
            Hpp_d = Hpp + (lam * np.einsum("nii->ni", Hpp) + 1e-9)[:, :, None] * eye3
            Hpp_inv = np.linalg.inv(Hpp_d)
            Hcc_d = Hcc + (lam * np.einsum("nii->ni", Hcc))[:, :, None] * eye6
            S, rhs = _ba_schur(Hcc_d, bc, Hpp_inv, bp, Hcp, frame, by_pt, pt_bounds, n_cam)
            try:
                dc = np.linalg.solve(S, rhs).reshape(n_cam, 6)
            except np.linalg.LinAlgError:
                lam *= 10
                continue
            Hpc_dc = (np.transpose(Hcp, (0, 2, 1)) @ dc[frame][:, :, None])[:, :, 0]
            rhs_p = bp - np.add.reduceat(Hpc_dc[by_pt], pt_starts, axis=0)
            dp = (Hpp_inv @ rhs_p[:, :, None])[:, :, 0]
            R_new = Rotation.from_rotvec(dc[:, :3]).as_matrix() @ R
            t_new, P_new = t + dc[:, 3:], P + dp
            r_n, rc_n, rr_n = evaluate(R_new, t_new, P_new)
            new = cost(r_n, rc_n, rr_n)
            if new < current:
                step = float(np.abs(dc).max())
                R, t, P, r, rc, rr = R_new, t_new, P_new, r_n, rc_n, rr_n
                improved = current - new > 1e-6 * current and step > 1e-8
                current = new
                lam = max(lam / 3.0, 1e-7)
                break
            lam *= 5.0
        if not improved:
            break
    poses = []
    for c in range(n_cam):
        T = np.eye(4)
        T[:3, :3], T[:3, 3] = R[c], t[c]
        poses.append(T)
    Xo = X.copy()
    Xo[pts_idx] = P
    return poses, Xo, {"iterations": it, "initial_cost": start, "final_cost": current,
                       "rms_px": float(np.sqrt(np.mean(np.sum(r**2, axis=1))))}
