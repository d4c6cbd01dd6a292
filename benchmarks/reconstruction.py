"""Reconstruction and surface-model speed and accuracy (thesis §4.1, §4.3), in one run.

1. The surface model: ``fit_surface`` against scipy's ``RBFInterpolator(kernel=
   "thin_plate_spline")`` at equal smoothing (scipy's smoothing = 8πλ), fitting 2,000 points of
   the default phantom and evaluating on a 0.1 mm grid over the cavity. Goal: <= 0.2 s for
   fit plus evaluation, accuracy no worse than scipy's. Also ours on 20,000 points.
2. ``reconstruct`` on the default 7x7 scan (49 frames) with a perfect robot and with the
   default error model: points, RMS distance to the true surface (world frame and after the
   best rigid alignment), pose errors before and after bundle adjustment, and time per step.
   Goals: >= 20,000 points in <= 2 s, <= 0.1 mm.

3. pycolmap (SIFT, exhaustive matching, incremental mapping, with the calibrated intrinsics
   held fixed) on the same 49 frames of the default error model, aligned to the world by the
   similarity between its camera centres and the robot's believed ones. Points, accuracy and
   time side by side. pycolmap is in the ``bench`` extra (``make bench`` installs it). It runs
   single-threaded here, for a one-core comparison.

4. The pose priors (``--only priors``): trial scans taken with the stereo tracker, as the
   procedure takes them (seeds 0-6, the feature-sparse seeds up to 80, and 380). How far the
   tracked camera centres and orientations are from the truth, and each scan reconstructed with
   ``reconstruct``'s kinematic-belief priors (1 mm, 1 degree) and with the procedure's
   (``ProcedureOptions.pose_sigma_mm`` / ``pose_sigma_deg``): the worst refined camera and the
   cloud's 95th-percentile height error against the phantom's own wall.

Run: ``make bench`` or ``.venv/bin/python benchmarks/reconstruction.py [--only NAME]``.
"""

from __future__ import annotations

import time

import numpy as np
from scipy.interpolate import RBFInterpolator

from _timing import best
from toolkit.evaluation import align_to_surface
from toolkit.geometry import fit_similarity
from toolkit.phantom import load_phantom
from toolkit.reconstruction import fit_surface, reconstruct
from toolkit.sim import World


def _grid(spacing=0.1, radius=14.0):
    xs = np.arange(-radius, radius + 1e-9, spacing)
    X, Y = np.meshgrid(xs, xs)
    inside = X**2 + Y**2 < radius**2
    return X[inside], Y[inside]


def surface_benchmark():
    phantom = load_phantom()
    gx, gy = _grid()
    truth = phantom.height(gx, gy)
    print(f"Surface model: fit, then evaluate {len(gx)} points (0.1 mm grid over the cavity)")
    print(f"{'method':<38} {'fit+eval s':>10} {'RMS err mm':>11}")
    for n in (2000, 20000):
        pts = phantom.sample_surface(n, seed=1)
        pts[:, 2] += np.random.default_rng(0).normal(0, 0.02, n)

        def ours():
            return fit_surface(pts, smoothing=1.0).height(gx, gy)

        t_ours = best(ours, repeat=5)[0]
        err = np.sqrt(np.mean((ours() - truth) ** 2))
        print(f"{f'toolkit fit_surface, {n} points':<38} {t_ours:10.3f} {err:11.4f}")
        if n == 2000:
            def theirs():
                return RBFInterpolator(pts[:, :2], pts[:, 2], kernel="thin_plate_spline",
                                       smoothing=8 * np.pi)(np.column_stack([gx, gy]))

            t0 = time.perf_counter()
            z = theirs()
            t_theirs = time.perf_counter() - t0
            err_s = np.sqrt(np.mean((z - truth) ** 2))
            print(f"{f'scipy RBFInterpolator TPS, {n} points':<38} {t_theirs:10.3f} {err_s:11.4f}")
            print(f"ratio: {t_theirs / t_ours:.0f}x faster at {n} points")


def pycolmap_benchmark(frames, phantom, ours_points, ours_time):
    import tempfile
    from pathlib import Path

    import cv2

    try:
        import pycolmap
    except ImportError:
        print("\npycolmap is not installed (pip install '.[bench]'): comparison skipped")
        return
    import contextlib
    import os

    @contextlib.contextmanager
    def quiet():  # COLMAP logs every step to stderr through glog
        saved = os.dup(2)
        with open(os.devnull, "w") as null:
            os.dup2(null.fileno(), 2)
            try:
                yield
            finally:
                os.dup2(saved, 2)
                os.close(saved)

    K = frames[0].intrinsics
    with tempfile.TemporaryDirectory() as tmp, quiet():
        tmp = Path(tmp)
        (tmp / "images").mkdir()
        for k, f in enumerate(frames):
            cv2.imwrite(str(tmp / "images" / f"{k:03d}.png"), cv2.cvtColor(f.image, cv2.COLOR_RGB2BGR))
        reader = pycolmap.ImageReaderOptions()
        reader.camera_model = "PINHOLE"
        reader.camera_params = f"{K.fx},{K.fy},{K.cx},{K.cy}"
        extraction = pycolmap.FeatureExtractionOptions()
        extraction.num_threads = 1
        db = tmp / "db.db"
        t0 = time.perf_counter()
        pycolmap.extract_features(db, tmp / "images", camera_mode=pycolmap.CameraMode.SINGLE, reader_options=reader,
                                  extraction_options=extraction, device=pycolmap.Device.cpu)
        t_ext = time.perf_counter() - t0
        t0 = time.perf_counter()
        pycolmap.match_exhaustive(db, device=pycolmap.Device.cpu)
        t_match = time.perf_counter() - t0
        opts = pycolmap.IncrementalPipelineOptions()
        opts.ba_refine_focal_length = False
        opts.ba_refine_principal_point = False
        opts.ba_refine_extra_params = False
        opts.num_threads = 1
        t0 = time.perf_counter()
        maps = pycolmap.incremental_mapping(db, tmp / "images", tmp, options=opts)
        t_map = time.perf_counter() - t0
    if not maps:
        print("\npycolmap registered no model")
        return
    rec = max(maps.values(), key=lambda r: r.num_reg_images())
    names, centres = [], []
    for img in rec.images.values():
        names.append(int(Path(img.name).stem))
        centres.append(img.projection_center())
    believed = np.array([frames[k].world_from_camera[:3, 3] for k in names])
    s, R, t = fit_similarity(np.array(centres), believed)
    pts = np.array([p.xyz for p in rec.points3D.values()])
    pts = s * pts @ R.T + t
    d = phantom.surface_distance(pts)
    inside = np.isfinite(d)
    d, pts = d[inside], pts[inside]
    shape = align_to_surface(pts, phantom)[2]
    do = phantom.surface_distance(ours_points)
    so = align_to_surface(ours_points, phantom)[2]
    total = t_ext + t_match + t_map
    print(f"\nSide by side on the 49 frames of the default error model (pycolmap {pycolmap.__version__}, one thread)")
    print(f"{'':<22} {'points':>8} {'RMS world mm':>13} {'median mm':>10} {'shape RMS mm':>13} {'time s':>8}")
    print(f"{'toolkit reconstruct':<22} {len(ours_points):8d} {np.sqrt(np.mean(do**2)):13.3f} "
          f"{np.median(np.abs(do)):10.3f} {np.sqrt(np.mean(so**2)):13.3f} {ours_time:8.2f}")
    print(f"{'pycolmap (SIFT)':<22} {len(pts):8d} {np.sqrt(np.mean(d**2)):13.3f} {np.median(np.abs(d)):10.3f} "
          f"{np.sqrt(np.mean(shape**2)):13.3f} {total:8.2f}")
    print(f"pycolmap: {rec.num_reg_images()} of {len(frames)} frames registered; extraction {t_ext:.1f} s, "
          f"matching {t_match:.1f} s, mapping {t_map:.1f} s; ratio {total / ours_time:.0f}x slower, "
          f"{len(ours_points) / max(len(pts), 1):.1f}x fewer points")


def reconstruction_benchmark():
    print("\nreconstruct, default phantom, 7x7 scan (49 frames)")
    kept = None
    for label, em, tracked in (("perfect robot", None, False), ("default error model, believed poses", "default", False),
                               ("default error model, tracked poses", "default", True)):
        with World(seed=0, error_model=em) as w:
            frames = w.scan(tracker=w.stereo_tracker() if tracked else None)  # tracked: the webcams measure each pose
            phantom = w.phantom
        r = reconstruct(frames)
        total, median = best(lambda: reconstruct(frames), repeat=3)  # best of 3: the machines are shared
        d = phantom.surface_distance(r.points)
        shape = align_to_surface(r.points, phantom)[2]
        prior = np.mean([np.linalg.norm(f.world_from_camera[:3, 3] - f.true_world_from_camera[:3, 3]) for f in frames])
        refined = np.mean([np.linalg.norm(T[:3, 3] - f.true_world_from_camera[:3, 3]) for T, f in zip(r.poses, frames)])

        def rel(poses):
            errs = []
            for i in range(len(frames) - 1):
                j = i + 1
                true = np.linalg.inv(frames[i].true_world_from_camera) @ frames[j].true_world_from_camera
                est = np.linalg.inv(poses[i]) @ poses[j]
                errs.append(np.linalg.norm(est[:3, 3] - true[:3, 3]))
            return np.mean(errs)

        print(f"  {label}: {len(r.points)} points ({int(r.is_dense.sum())} dense) in {total:.2f} s (median {median:.2f}) "
              f"({', '.join(f'{k} {v:.2f}' for k, v in r.timings.items())})")
        print(f"    RMS distance to the true surface {np.sqrt(np.mean(d**2)):.3f} mm (world frame); "
              f"after the best rigid alignment {np.sqrt(np.mean(shape**2)):.3f} mm")
        print(f"    camera position error: prior {prior:.3f} mm, refined {refined:.3f} mm; relative "
              f"(consecutive frames) {rel([f.world_from_camera for f in frames]):.3f} -> {rel(r.poses):.3f} mm")
        if not tracked:
            kept = (frames, phantom, r.points, total)  # pycolmap is compared on the believed-pose scan, as before
    return kept


PRIOR_SEEDS = (0, 1, 2, 3, 4, 5, 6, 14, 30, 33, 53, 56, 59, 62, 66, 78, 80, 380, 535)


def priors_benchmark(seeds=PRIOR_SEEDS):
    """The tracked scan poses' error, and what the priors' weight makes of them (section 4), with
    the linear algebra in one thread, as in a trial's worker."""
    from scipy.spatial.transform import Rotation
    from threadpoolctl import threadpool_limits

    from toolkit.procedure import ProcedureOptions
    from toolkit.trials import TrialSpec

    options = ProcedureOptions()
    tracked = dict(prior_sigma_mm=options.pose_sigma_mm, prior_sigma_deg=options.pose_sigma_deg)
    arms = {"1 mm, 1 deg": {}, "tracked, no gate": {**tracked, "registration_sigmas": 1e4},
            f"{options.pose_sigma_mm} mm, {options.pose_sigma_deg} deg": tracked}
    print(f"\nPose priors on {len(seeds)} tracked trial scans: worst refined camera [mm] / cloud height "
          f"error p95 [mm], against the truth")
    print(f"{'seed':>5} {'tracked centre med/max':>23} {'orient. med/max deg':>20}" + "".join(f" {a:>18}" for a in arms))
    centres, turns, worst = [], [], {a: [] for a in arms}
    limit = threadpool_limits(1)
    for seed in seeds:
        with TrialSpec.from_seed(seed).world() as w:
            frames = w.scan(tracker=w.stereo_tracker())
            phantom = w.phantom
            drift = np.mean([w.tissue_offset_at(f.timestamp) for f in frames], axis=0)
        c = [f.pose_error_mm for f in frames]
        t = [np.degrees(Rotation.from_matrix(f.world_from_camera[:3, :3].T @ f.true_world_from_camera[:3, :3])
                        .magnitude()) for f in frames]
        centres += c
        turns += t
        row = f"{seed:>5} {np.median(c):>11.3f} / {max(c):.3f} {np.median(t):>12.3f} / {max(t):.3f}"
        for arm, kw in arms.items():
            r = reconstruct(frames, **kw)
            cam = max(np.linalg.norm(P[:3, 3] - f.true_world_from_camera[:3, 3]) for P, f in zip(r.poses, frames))
            err = r.points[:, 2] - phantom.height(r.points[:, 0] - drift[0], r.points[:, 1] - drift[1])
            worst[arm].append(cam)
            row += f" {cam:>8.3f} / {np.percentile(np.abs(err), 95):.3f}"
        print(row, flush=True)
    limit.unregister()
    print(f"  tracked centres over {len(centres)} frames: median {np.median(centres):.3f} mm, worst "
          f"{max(centres):.3f} mm; orientations median {np.median(turns):.3f} deg, worst {max(turns):.3f} deg")
    for arm in arms:
        print(f"  {arm}: worst refined camera over the scans {max(worst[arm]):.3f} mm")


if __name__ == "__main__":
    import argparse

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--only", choices=("surface", "reconstruction", "priors"),
                        help="one section only (default: surface, reconstruction with pycolmap, priors)")
    only = parser.parse_args().only
    if only in (None, "surface"):
        surface_benchmark()
    if only in (None, "reconstruction"):
        frames, phantom, points, seconds = reconstruction_benchmark()
        pycolmap_benchmark(frames, phantom, points, seconds)
    if only in (None, "priors"):
        priors_benchmark()
