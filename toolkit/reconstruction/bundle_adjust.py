"""Global bundle adjustment with soft pose priors (thesis section 4.1.2, Fig. 4.2).

Levenberg-Marquardt with analytic Jacobians on the Schur complement, Huber-robust. The robot's
believed camera poses enter as priors, so the model stays metric and in the world frame.
Checked against scipy's ``least_squares`` on the same problem (``tests/test_reconstruction.py``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np
from scipy.spatial.transform import Rotation

from .._validate import as_int, as_positive_float

__all__ = ["BundleAdjustment", "bundle_adjust"]


@dataclass(frozen=True, eq=False)
class BundleAdjustment:
    """The result of :func:`bundle_adjust`.

    Attributes
    ----------
    poses_cw : list of (4, 4) ndarray
        Refined ``camera_from_world`` of every camera.
    points : (T, 3) ndarray
        The points, refined where they were observed (the others as given).
    iterations : int
    initial_cost, final_cost : float
        Half the sum of squared (Huber) residuals, reprojection and priors.
    rms_px : float
        RMS reprojection error of the observations after refinement [px].
    """

    poses_cw: list
    points: np.ndarray
    iterations: int
    initial_cost: float
    final_cost: float
    rms_px: float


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


def _skew(v: np.ndarray) -> np.ndarray:
    """[v]x for every row of v: (N, 3) -> (N, 3, 3)."""
    z = np.zeros(len(v))
    return np.stack([np.stack([z, -v[:, 2], v[:, 1]], 1), np.stack([v[:, 2], z, -v[:, 0]], 1),
                     np.stack([-v[:, 1], v[:, 0], z], 1)], 1)


def bundle_adjust(points, track, frame, uv, poses_cw, priors_cw, K, *, sigma_mm: float, sigma_rad: float,
                  f_scale_px: float = 1.0, max_iter: int = 15) -> BundleAdjustment:
    """Global bundle adjustment with soft pose priors: Levenberg-Marquardt on the Schur complement.

    Residuals: every observation's reprojection error [px] (Huber-weighted beyond
    ``f_scale_px``), and per camera its centre's offset from the believed one over
    ``sigma_mm`` and its rotation's over ``sigma_rad``. Cameras update on the left,
    R <- exp([dw]x) R; with analytic Jacobians, the reduced camera system is small (6 per
    frame) and each iteration costs a few milliseconds.

    Parameters
    ----------
    points : (T, 3) ndarray
        Initial points; ``track`` indexes them.
    track, frame : (M,) int ndarray
        Point and camera of every observation.
    uv : (M, 2) ndarray
        Observed pixels (undistorted).
    poses_cw, priors_cw : list of (4, 4) ndarray
        Initial and believed ``camera_from_world`` per camera.
    K : (3, 3) ndarray
        Pinhole camera matrix shared by all cameras.
    sigma_mm, sigma_rad : float
        Uncertainty of the believed camera centres [mm] and orientations [rad].
    f_scale_px : float
        Huber threshold of the reprojection residuals [px].
    max_iter : int
    """
    sigma_mm = as_positive_float(sigma_mm, "sigma_mm")
    sigma_rad = as_positive_float(sigma_rad, "sigma_rad")
    f_scale_px = as_positive_float(f_scale_px, "f_scale_px")
    max_iter = as_int(max_iter, "max_iter", min=1)
    X = np.asarray(points, float)
    track, frame = np.asarray(track), np.asarray(frame)
    if len(track) == 0 or len(track) != len(frame) or len(track) != len(uv):
        raise ValueError(f"track, frame and uv must be non-empty and of one length, got {len(track)}, "
                         f"{len(frame)} and {len(uv)}")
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
        JC = np.concatenate([-(Rt @ _skew(t)), -Rt], axis=2) / sigma_mm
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
    return BundleAdjustment(poses, Xo, it, start, current, float(np.sqrt(np.mean(np.sum(r**2, axis=1)))))
