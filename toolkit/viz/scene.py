"""meshcat scenes: the phantom as a textured 3D mesh, residue contours, point clouds.

The scene is in millimetres under the path ``/toolkit``, which is scaled by ``SCENE_SCALE`` so
the 36 mm phantom fills meshcat's default view.

meshcat starts its server as a separate process that outlives a notebook kernel; use
:func:`open_visualizer` and :func:`close_visualizer` (or the context manager
:func:`visualizer`) so the server is stopped when you are done.
"""

from __future__ import annotations

import atexit
import contextlib
import tempfile
from pathlib import Path

import cv2
import meshcat
import meshcat.geometry as g
import numpy as np

__all__ = ["SCENE_SCALE", "open_visualizer", "close_visualizer", "visualizer", "add_phantom", "add_polyline",
           "add_points", "add_plan", "add_surface", "add_tool", "add_raven", "animate_tool", "frame_view"]

SCENE_SCALE = 0.025  # scene units per mm


def _stop(proc) -> None:
    if proc is not None and proc.poll() is None:
        proc.kill()
        proc.wait(timeout=10)


def open_visualizer(zmq_url: str | None = None) -> meshcat.Visualizer:
    """A meshcat visualizer; starts a server unless ``zmq_url`` names a running one.

    A server started here is stopped at interpreter exit at the latest.
    """
    vis = meshcat.Visualizer(zmq_url=zmq_url)
    proc = getattr(vis.window, "server_proc", None)
    if proc is not None:
        atexit.register(_stop, proc)
    vis["toolkit"].set_transform(np.diag([SCENE_SCALE, SCENE_SCALE, SCENE_SCALE, 1.0]))
    return vis


def close_visualizer(vis: meshcat.Visualizer) -> None:
    """Stop the server that :func:`open_visualizer` started (if any)."""
    _stop(getattr(vis.window, "server_proc", None))


@contextlib.contextmanager
def visualizer(zmq_url: str | None = None):
    """Context manager around :func:`open_visualizer` / :func:`close_visualizer`."""
    vis = open_visualizer(zmq_url)
    try:
        yield vis
    finally:
        close_visualizer(vis)


def add_phantom(vis: meshcat.Visualizer, phantom, *, spacing_mm: float = 0.5, texture_px: int = 720,
                contours: bool = True) -> None:
    """Add the phantom as a textured mesh (and its residue contours) under ``/toolkit/phantom``."""
    with tempfile.TemporaryDirectory() as tmp:
        obj = phantom.to_obj(tmp, spacing_mm=spacing_mm)
        png = Path(tmp) / "scene_texture.png"
        small = cv2.resize(np.ascontiguousarray(phantom.texture), (texture_px, texture_px), interpolation=cv2.INTER_AREA)
        cv2.imwrite(str(png), cv2.cvtColor(small, cv2.COLOR_RGB2BGR))
        material = g.MeshLambertMaterial(map=g.ImageTexture(image=g.PngImage.from_file(str(png))))
        vis["toolkit/phantom/wall"].set_object(g.ObjMeshGeometry.from_file(str(obj)), material)
    if contours:
        for res in phantom.residues:
            add_polyline(vis, f"toolkit/phantom/residue_{res.id}", res.contour + [0, 0, 0.05], closed=True,
                         color=0xffd700)


def add_polyline(vis: meshcat.Visualizer, path: str, points, *, closed: bool = False, color: int = 0xffffff) -> None:
    """A polyline through ``(N, 3)`` points [mm]."""
    pts = np.asarray(points, dtype=np.float64)
    if closed:
        pts = np.vstack([pts, pts[:1]])
    vis[path].set_object(g.Line(g.PointsGeometry(pts.T.astype(np.float32)), g.LineBasicMaterial(color=color)))


def add_points(vis: meshcat.Visualizer, path: str, points, *, colors=None, size_mm: float = 0.35) -> None:
    """A point cloud of ``(N, 3)`` points [mm], optionally with ``(N, 3)`` RGB colours in [0, 1].

    ``size_mm`` is each point's size in the scene's millimetres (three.js sizes points in scene
    units, whatever the parent's scale, so it is scaled by ``SCENE_SCALE`` here).
    """
    pts = np.asarray(points, dtype=np.float32)
    col = None if colors is None else np.asarray(colors, dtype=np.float32).T
    vis[path].set_object(g.Points(g.PointsGeometry(pts.T, color=col), g.PointsMaterial(size=size_mm * SCENE_SCALE)))


def add_surface(vis: meshcat.Visualizer, path: str, surface, *, spacing_mm: float = 0.5, radius_mm: float | None = None,
                color: int = 0x88aaff, opacity: float = 0.5) -> None:
    """A fitted ``Surface`` (TPS) as a translucent triangle mesh, optionally clipped to a disc."""
    X, Y, Z = surface.grid(spacing_mm)
    ny, nx = Z.shape
    verts = np.column_stack([X.ravel(), Y.ravel(), Z.ravel()]).astype(np.float32)
    idx = np.arange(nx * ny).reshape(ny, nx)
    a, b, c, d = idx[:-1, :-1].ravel(), idx[:-1, 1:].ravel(), idx[1:, :-1].ravel(), idx[1:, 1:].ravel()
    faces = np.vstack([np.column_stack([a, b, d]), np.column_stack([a, d, c])])
    if radius_mm is not None:
        r = np.hypot(verts[:, 0], verts[:, 1])
        faces = faces[(r[faces] <= radius_mm).all(axis=1)]
    faces = faces[np.isfinite(verts[faces][:, :, 2]).all(axis=1)]
    vis[path].set_object(g.TriangularMeshGeometry(verts, faces.astype(np.uint32)),
                         g.MeshLambertMaterial(color=color, opacity=opacity, transparent=opacity < 1))


PLAN_COLOURS = {"small_area": 0xff5cf4, "zigzag": 0x00e5ff, "contour_parallel": 0xffffff, "mixed": 0xff9100}


def add_plan(vis: meshcat.Visualizer, path: str, plan, *, lift_mm: float = 0.1, color: int | None = None) -> None:
    """A plan's tool-down segments on the surface (lifted slightly so they show above it)."""
    colour = PLAN_COLOURS.get(plan.pattern, 0xffffff) if color is None else color
    vis[path].delete()
    for i, seg in enumerate(plan.segments):
        pts = seg + lift_mm * plan.plane.normal
        if len(pts) == 1:
            add_points(vis, f"{path}/spot_{i}", pts, colors=np.tile(np.array([[1.0, 0.4, 0.9]]), (1, 1)), size_mm=1.0)
        else:
            add_polyline(vis, f"{path}/segment_{i}", pts, color=colour)


def add_tool(vis: meshcat.Visualizer, path: str, adapter, *, shaft_mm: float = 60.0) -> None:
    """The suction tool, the SFE beside it and the adapter's markers, in the tool frame under ``path``.

    Set ``vis[path]``'s transform to a ``world_from_tool`` pose [mm] to place it (the tool's z
    runs down the shaft to the tip at the origin); :func:`animate_tool` moves it along a run.
    """
    def along_z(length, offset):  # meshcat cylinders run along y
        T = np.eye(4)
        T[:3, :3] = [[1, 0, 0], [0, 0, -1], [0, 1, 0]]
        T[:3, 3] = offset
        return T

    r = adapter.suction_diameter_mm / 2
    vis[f"{path}/shaft"].set_object(g.Cylinder(shaft_mm, r), g.MeshLambertMaterial(color=0xb0b0b0))
    vis[f"{path}/shaft"].set_transform(along_z(shaft_mm, [0.0, 0.0, -shaft_mm / 2]))
    sfe = np.asarray(adapter.tool_from_sfe, float)
    vis[f"{path}/sfe"].set_object(g.Cylinder(shaft_mm, adapter.sfe_diameter_mm / 2), g.MeshLambertMaterial(color=0x303030))
    T = sfe @ along_z(shaft_mm, [0.0, 0.0, 0.0])
    T[:3, 3] = sfe[:3, 3] - sfe[:3, 2] * shaft_mm / 2
    vis[f"{path}/sfe"].set_transform(T)
    for k, m in enumerate(np.asarray(adapter.markers, float)):
        vis[f"{path}/marker_{k}"].set_object(g.Sphere(2.0), g.MeshLambertMaterial(color=0x2050ff))
        vis[f"{path}/marker_{k}"].set_transform(np.block([[np.eye(3), m[:, None]], [np.zeros((1, 3)), np.ones((1, 1))]]))


def _rod(vis, path: str, a, b, radius_mm: float, color: int) -> None:
    """A cylinder from ``a`` to ``b`` [mm] (meshcat cylinders run along their y axis)."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    d = b - a
    length = float(np.linalg.norm(d))
    if length < 1e-9:
        return
    y = d / length
    x = np.cross(y, [0.0, 0.0, 1.0] if abs(y[2]) < 0.9 else [1.0, 0.0, 0.0])
    x /= np.linalg.norm(x)
    T = np.eye(4)
    T[:3, :3] = np.column_stack([x, y, np.cross(x, y)])
    T[:3, 3] = (a + b) / 2
    vis[path].set_object(g.Cylinder(length, radius_mm), g.MeshLambertMaterial(color=color))
    vis[path].set_transform(T)


def add_raven(vis: meshcat.Visualizer, path: str, kinematics, q, *, radius_mm: float = 90.0,
              adapter=None) -> None:
    """One RAVEN II arm at joints ``q``: its spherical mechanism (two curved links between the
    shoulder, elbow and insertion axes, all through the remote centre of motion), the tool shaft
    through the RCM down to the wrist, and, with ``adapter``, the suction tool, the SFE and the
    markers at the tip (:func:`add_tool`).

    The links are arcs of radius ``radius_mm`` about the RCM, as on the real arm (thesis Fig. 5.1).
    """
    q = np.asarray(q, float)
    rcm = np.asarray(kinematics.rcm, float)
    shoulder, elbow, tool = kinematics.joint_axes(q)
    # the mechanism sits above the RCM, on the side away from the patient
    points = [rcm - radius_mm * a for a in (shoulder, elbow, tool)]
    vis[path].delete()
    grey, dark = 0xb8bcc4, 0x5a6070
    for name, a, b in (("link_1", shoulder, elbow), ("link_2", elbow, tool)):
        angle = np.arccos(np.clip(np.dot(a, b), -1.0, 1.0))
        ts = np.linspace(0.0, 1.0, 9)
        arc = [rcm - radius_mm * (np.sin((1 - t) * angle) * a + np.sin(t * angle) * b) / max(np.sin(angle), 1e-9)
               for t in ts]
        for k in range(len(arc) - 1):
            _rod(vis, f"{path}/{name}/{k}", arc[k], arc[k + 1], 6.0, grey)
    _rod(vis, f"{path}/base", points[0] - 40.0 * shoulder, points[0], 9.0, dark)
    for k, pt in enumerate(points):
        vis[f"{path}/joint_{k}"].set_object(g.Sphere(9.0), g.MeshLambertMaterial(color=dark))
        vis[f"{path}/joint_{k}"].set_transform(np.block([[np.eye(3), pt[:, None]], [np.zeros((1, 3)), np.ones((1, 1))]]))
    _rod(vis, f"{path}/shaft", points[2], kinematics.wrist_point(q), 2.5, 0xd0d0d0)
    vis[f"{path}/rcm"].set_object(g.Sphere(2.5), g.MeshLambertMaterial(color=0xff3030))
    vis[f"{path}/rcm"].set_transform(np.block([[np.eye(3), rcm[:, None]], [np.zeros((1, 3)), np.ones((1, 1))]]))
    if adapter is not None:
        add_tool(vis, f"{path}/tool", adapter, shaft_mm=12.0)
        vis[f"{path}/tool"].set_transform(kinematics.fk(q))


def animate_tool(vis: meshcat.Visualizer, path: str, poses, *, fps: float = 10.0, play: bool = True) -> None:
    """Animate ``vis[path]`` (see :func:`add_tool`) through ``world_from_tool`` poses [mm], one per frame."""
    from meshcat.animation import Animation

    anim = Animation(default_framerate=fps)
    for k, T in enumerate(poses):
        with anim.at_frame(vis, k) as frame:
            frame[path].set_transform(np.asarray(T, float))
    vis.set_animation(anim, play=play, repetitions=1)


def frame_view(vis: meshcat.Visualizer, target_mm, *, distance_mm: float = 30.0, elevation_rad: float = 0.9,
               azimuth_rad: float = -np.pi / 2, grid: bool = False) -> None:
    """Frame meshcat's view on ``target_mm`` (world, mm), seen from ``distance_mm`` away, looking
    down at ``elevation_rad`` from the side ``azimuth_rad`` gives (-pi/2: from world -y).

    meshcat's orbit controls turn about the scene origin, so the ``/toolkit`` frame is shifted to
    put the target there (its scale stays ``SCENE_SCALE``) and the camera is placed around it.
    """
    t = np.asarray(target_mm, float).reshape(3)
    T = np.diag([SCENE_SCALE, SCENE_SCALE, SCENE_SCALE, 1.0])
    T[:3, 3] = -SCENE_SCALE * t
    vis["toolkit"].set_transform(T)
    d = float(distance_mm) * SCENE_SCALE
    off = d * np.array([np.cos(elevation_rad) * np.cos(azimuth_rad), np.cos(elevation_rad) * np.sin(azimuth_rad),
                        np.sin(elevation_rad)])
    # the camera's position is in meshcat's y-up frame under /Cameras/default/rotated: (x, z_world, -y_world)
    vis["/Cameras/default/rotated/<object>"].set_property("position", [off[0], off[2], -off[1]])
    vis["/Grid"].set_property("visible", bool(grid))
    vis["/Axes"].set_property("visible", bool(grid))
