"""SFE rendering rate: our height-field ray caster against pybullet's CPU renderer, in one run.

Both render the default phantom from the same pose, 12 mm above the Ø6.35 mm dot, at 600x600
with the SFE's 60 degree field. pybullet's TinyRenderer (DIRECT mode, no GPU) rasterises the
phantom's textured mesh, exported as an OBJ at 0.25 mm spacing (about 42k triangles). Ours
intersects every pixel's ray with the height field (thesis Algorithm 6's problem) and
samples the texture, in one compiled pass (numba, parallel over rows). Goal: a median <= 35 ms
per frame (the procedure renders thousands). It also reports how much faster than real time
the bench runs: a scan, and the execution of a plan with pybullet sync and ablation at every
motion step. Run: ``.venv/bin/python benchmarks/sim.py``.
"""

from __future__ import annotations

import tempfile
import time

import numpy as np
import pybullet as pb

from _timing import best
from toolkit.geometry import Intrinsics, look_at
from toolkit.phantom import load_phantom
from toolkit.sim.render import HeightField, render_view


def main():
    phantom = load_phantom()
    K = Intrinsics(520.0, 520.0, 299.5, 299.5, width=600, height=600)
    target = phantom.residues[0].centroid
    eye = target + np.array([0.0, 0.0, 12.0])
    T = look_at(eye, target)

    t0 = time.perf_counter()
    field = HeightField(phantom)
    t_field = time.perf_counter() - t0
    ours_dry = best(lambda: render_view(field, T, K, fov_radius_px=300), repeat=10)
    ours_wet = best(lambda: render_view(field, T, K, fov_radius_px=300, wet=True), repeat=10)

    client = pb.connect(pb.DIRECT)
    try:
        with tempfile.TemporaryDirectory() as tmp:
            obj = phantom.to_obj(tmp, spacing_mm=0.25)
            vis = pb.createVisualShape(pb.GEOM_MESH, fileName=str(obj), meshScale=[1e-3] * 3,
                                       rgbaColor=[1, 1, 1, 1], physicsClientId=client)
            body = pb.createMultiBody(baseVisualShapeIndex=vis, physicsClientId=client)
            tex = pb.loadTexture(str(obj.parent / f"{phantom.name}_texture.png"), physicsClientId=client)
            pb.changeVisualShape(body, -1, textureUniqueId=tex, physicsClientId=client)
            view = pb.computeViewMatrix((eye * 1e-3).tolist(), (target * 1e-3).tolist(), [0, 1, 0])
            fov = float(np.degrees(2 * np.arctan(300 / 520.0)))
            proj = pb.computeProjectionMatrixFOV(fov, 1.0, 0.001, 0.1)

            def peer():
                pb.getCameraImage(600, 600, view, proj, renderer=pb.ER_TINY_RENDERER, physicsClientId=client)

            theirs = best(peer, repeat=10)
    finally:
        pb.disconnect(client)

    print(f"height field built once per phantom: {t_field * 1e3:.0f} ms")
    print(f"{'renderer (600x600)':<44} {'best ms':>8} {'median ms':>10} {'ratio':>7}")
    for name, (b, m) in [("ours, dry", ours_dry), ("ours, wet (specular highlights)", ours_wet),
                         ("pybullet TinyRenderer, textured mesh", theirs)]:
        print(f"{name:<44} {b * 1e3:>8.1f} {m * 1e3:>10.1f} {theirs[0] / b:>6.2f}x")
    print("ratio = pybullet time / this renderer's time (best of 10); goal: median <= 35 ms")
    step_rates(phantom)


def step_rates(phantom):
    """Simulation speed: robot time against wall time, with pybullet sync and ablation every step."""
    from toolkit.planning import plan_residue
    from toolkit.sim import World

    with World(phantom, seed=0) as world:
        robot = world.robot
        t0, s0 = time.perf_counter(), robot.time
        frames = world.scan()
        scan_wall, scan_sim = time.perf_counter() - t0, robot.time - s0
        dot = phantom.residues[0]
        plan = plan_residue(dot.contour, np.vstack([dot.interior, phantom.sample_surface(30000, seed=0)]),
                            patterns=["contour_parallel"])[0]
        steps = [0]
        robot.listeners.append(lambda r: steps.__setitem__(0, steps[0] + 1))
        t0, s0 = time.perf_counter(), robot.time
        for seg in plan.segments:
            path = seg + 0.5 * plan.plane.normal
            robot.move_to(path[0] + [0, 0, 3.0])
            robot.follow_path(path, speed_mm_s=1.0)
        exec_wall, exec_sim = time.perf_counter() - t0, robot.time - s0
    print(f"\n{'simulation':<44} {'robot s':>8} {'wall s':>8} {'faster than real time':>22}")
    print(f"{'7x7 scan (49 SFE frames rendered)':<44} {scan_sim:>8.1f} {scan_wall:>8.2f} {scan_sim / scan_wall:>21.1f}x")
    print(f"{'ablating the dot (' + str(steps[0]) + ' motion steps, pybullet + tissue)':<44} {exec_sim:>8.1f} "
          f"{exec_wall:>8.2f} {exec_sim / exec_wall:>21.1f}x  ({steps[0] / exec_wall:,.0f} steps/s)")
    assert len(frames) == 49


if __name__ == "__main__":
    main()
