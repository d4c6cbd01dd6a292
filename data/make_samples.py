"""Regenerate the sample data in data/ from the seeded default phantom.

Run: ``.venv/bin/python data/make_samples.py``. Everything it writes is deterministic.

- ``scan_default_3x3/``: a 3x3 SFE raster scan (4 mm spacing) of the default phantom on the
  simulated RAVEN II with the default error model (seed 0): PNG frames plus ``frames.json``
  with believed and true poses and intrinsics.
- ``fluorescence/``: fluorescence frames with ground truth for the segmentation notebook and
  tests: three generated 608x608 frames (T/B 1.8, 3 and 6, with reflections) and, from the
  simulated bench, a fluorescence frame over the tendril residue (T/B 2.5), the raw 800x600 VGA
  frame of the same view, and a wet colour frame. Each ``<name>.png`` has its true tumor mask
  ``<name>_truth.png``; ``index.json`` lists them.
- ``cavity_default.ply``: the point cloud ``reconstruct`` makes of the default phantom's 7x7
  scan with a perfect robot (world frame, mm, with colours), for trying the surface model and
  localization without running the simulator.
"""

import json
from pathlib import Path

import cv2
import numpy as np

from toolkit.frames import save_frames
from toolkit.imaging import SfeCalibration, make_fluorescence_image
from toolkit.sim import World
from toolkit.sim.render import Fluorescence, render_view

HERE = Path(__file__).resolve().parent


def main():
    with World(seed=0) as world:
        frames = world.scan(n=3)
    out = save_frames(frames, HERE / "scan_default_3x3")
    print(f"wrote {len(frames)} frames to {out}")
    write_fluorescence(HERE / "fluorescence")
    write_cloud(HERE / "cavity_default.ply")


def write_cloud(path: Path) -> None:
    from toolkit.reconstruction import reconstruct

    with World(seed=0, error_model=None) as world:
        rec = reconstruct(world.scan())
    rec.to_ply(path)
    print(f"wrote {len(rec.points)} points to {path}")


def _save(folder: Path, name: str, rgb: np.ndarray, truth: np.ndarray | None) -> None:
    cv2.imwrite(str(folder / f"{name}.png"), cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
    if truth is not None:
        cv2.imwrite(str(folder / f"{name}_truth.png"), truth.astype(np.uint8) * 255)


def write_fluorescence(folder: Path) -> None:
    folder.mkdir(parents=True, exist_ok=True)
    index = []
    for seed, tb in ((11, 1.8), (12, 3.0), (13, 6.0)):
        img = make_fluorescence_image(seed, tb_ratio=tb, n_reflections=3)
        name = f"generated_tb{tb:g}".replace(".", "_")
        _save(folder, name, img.rgb, img.tumor)
        index.append({"name": name, "source": f"make_fluorescence_image({seed}, tb_ratio={tb}, n_reflections=3)",
                      "tb_ratio": tb, "kind": "fluorescence"})
    with World(seed=0) as world:
        residue = world.phantom.residues[1]
        world.robot.move_to(residue.centroid + np.array([-1.0, 0.5, 10.0]))
        T = world.robot.true_sfe_pose()
        fl = Fluorescence(tb_ratio=2.5, seed=5)
        world.sfe.fluorescence = fl
        r = render_view(world.field, T, world.sfe.optics.intrinsics, fov_radius_px=world.sfe.optics.fov_radius_px,
                        fluorescence=fl)
        xy = r.points[r.hit][:, :2]
        conc = np.zeros(r.hit.shape, np.float32)
        conc[r.hit] = world.field.fluorophore_at(xy[:, 0], xy[:, 1])
        _save(folder, "sim_tendril", r.image, conc >= 0.5)
        index.append({"name": "sim_tendril", "source": "World(seed=0), Fluorescence(tb_ratio=2.5, seed=5), "
                      "10 mm above the tendril residue", "tb_ratio": 2.5, "kind": "fluorescence"})
        raw = world.capture(raw=True, fluorescence=True)
        _save(folder, "sim_tendril_raw_vga", raw.image, None)
        o = world.sfe.optics
        calibration = SfeCalibration(o.raw_intrinsics, o.rotation_rad, (100, 0), 600, o.fov_radius_px)
        index.append({"name": "sim_tendril_raw_vga", "source": "the same view as the raw 800x600 VGA frame "
                      "(World.capture(raw=True, fluorescence=True))", "tb_ratio": 2.5, "kind": "raw",
                      "calibration": calibration.to_dict()})
        colour = render_view(world.field, T, world.sfe.optics.intrinsics,
                             fov_radius_px=world.sfe.optics.fov_radius_px, wet=True)
        labels = np.zeros(colour.hit.shape, int)
        labels[colour.hit] = world.phantom.label_at(xy[:, 0], xy[:, 1])
        _save(folder, "sim_tendril_colour_wet", colour.image, labels > 0)
        index.append({"name": "sim_tendril_colour_wet", "source": "the same view in visible light, wet",
                      "tb_ratio": None, "kind": "colour"})
    (folder / "index.json").write_text(json.dumps(index, indent=2) + "\n")
    print(f"wrote {len(index)} fluorescence samples to {folder}")


if __name__ == "__main__":
    main()
