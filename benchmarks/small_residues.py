"""The smallest residue localization reliably finds: a sweep over spot sizes on the simulated bench.

Six round spots of different sizes (Ø0.2 to Ø1.13 mm, 0.03 to 1.0 mm^2 on the wall) are painted
three at a time (a phantom holds at most three residues) on a ring 6 mm from the axis, and the
whole chain runs on them: the 7x7 SFE scan with
a perfect robot, ``reconstruct``, the TPS surface, ``segment_color`` on every frame, and
``localize_residues`` with its defaults. A spot counts as found when a localized residue's
centroid lies within 0.5 mm of it. The ring is turned to three layouts (so each size sits at
three places on the wall, from the floor to the rim's side), dry and wet: six runs.

Also printed: what the old fixed floor of 1 mm^2 (on the XY plane) would have kept, and how
many residues were found where there was none.

Run: ``.venv/bin/python benchmarks/small_residues.py``.
"""

from __future__ import annotations

import time

import numpy as np

from toolkit.imaging import segment_color
from toolkit.phantom import Phantom
from toolkit.reconstruction import fit_surface, localize_residues, reconstruct, smallest_residue_mm2
from toolkit.sim import World

AREAS_MM2 = (0.03, 0.07, 0.15, 0.3, 0.6, 1.0)  # on the wall
RING_MM = 6.0


def spec(angle: float, areas) -> dict:
    spots = []
    for k, a in enumerate(areas):
        t = angle + k * 2 * np.pi / len(areas)
        spots.append({"shape": "spot", "params": {"diameter_mm": round(float(2 * np.sqrt(a / np.pi)), 4)},
                      "center_mm": [round(float(RING_MM * np.cos(t)), 3), round(float(RING_MM * np.sin(t)), 3)],
                      "angle_rad": 0.0})
    return {"name": f"spots-{angle:.2f}", "seed": 9, "texture": {"px_per_mm": 40.0, "half_extent_mm": 18.0},
            "cavity": {"curvature_radius_mm": 20.0, "depth_mm": 7.0, "roughness_mm": 0.06}, "residues": spots}


def run(angle: float, wet: bool, areas):
    phantom = Phantom(spec(angle, areas))
    with World(phantom, seed=0, error_model=None, wet=wet) as world:
        frames = world.scan()
    rec = reconstruct(frames)
    surface = fit_surface(rec.points)
    refined = rec.refined_frames(frames)
    segs = [segment_color(f.image) for f in frames]
    found = localize_residues(refined, segs, surface)
    old = localize_residues(refined, segs, surface, min_area_mm2=1.0)
    truth = np.array([r.contour[:, :2].mean(axis=0) for r in phantom.residues])

    def hits(residues):
        cents = np.array([r.interior[:, :2].mean(axis=0) for r in residues]).reshape(-1, 2)
        if len(cents) == 0:
            return np.zeros(len(truth), bool), 0
        d = np.linalg.norm(truth[:, None] - cents[None], axis=2)
        matched = d.min(axis=1) < 0.5
        extra = int(np.sum(d.min(axis=0) >= 0.5))
        return matched, extra

    return hits(found), hits(old), smallest_residue_mm2(refined, surface)


def main():
    t0 = time.perf_counter()
    found = np.zeros(len(AREAS_MM2), int)
    old = np.zeros(len(AREAS_MM2), int)
    runs, extra, floors = 0, 0, []
    for wet in (False, True):
        for angle in (0.0, 0.7, 1.4):
            m, mo = [], []
            for half in (AREAS_MM2[::2], AREAS_MM2[1::2]):
                (m_, x), (mo_, _), floor = run(angle, wet, half)
                m.append(m_)
                mo.append(mo_)
                extra += x
                floors.append(floor)
            m = np.column_stack(m).ravel()  # back in the order of AREAS_MM2
            mo = np.column_stack(mo).ravel()
            found += m
            old += mo
            runs += 1
            print(f"{'wet' if wet else 'dry'} layout {angle:.2f} rad: found {m.astype(int).tolist()}, "
                  f"old 1 mm^2 floor {mo.astype(int).tolist()}", flush=True)
    print(f"\nspots found by localize_residues, over {runs} runs (7x7 scan, perfect robot, dry and wet):")
    print(f"{'area on the wall mm^2':>22} {'diameter mm':>12} {'found':>7} {'with the old 1 mm^2 floor':>26}")
    for a, f, o in zip(AREAS_MM2, found, old):
        print(f"{a:>22.2f} {2 * np.sqrt(a / np.pi):>12.2f} {f:>4}/{runs} {o:>23}/{runs}")
    reliable = [a for a, f in zip(AREAS_MM2, found) if f == runs]
    print(f"smallest spot found in every run: {min(reliable) if reliable else 'none'} mm^2; "
          f"residues found where there was none: {extra}")
    print(f"default smallest region kept (25 SFE pixels, at least 4 grid cells): {np.median(floors):.3f} mm^2; "
          f"{time.perf_counter() - t0:.0f} s")


if __name__ == "__main__":
    main()
