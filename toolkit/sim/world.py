"""``World``: the simulated bench, a pybullet world in DIRECT mode around the phantom.

pybullet holds the bodies. The phantom's textured mesh is a static concave body. The RAVEN II
stand-in is loaded from our own URDF (:mod:`toolkit.sim.urdf`) and follows the arm's true
joints at every motion step, so pybullet's contact queries see the arm where it really is.
The SFE and the stereo webcams render by ray casting (``toolkit.sim.render``), which is faster
than pybullet's CPU renderer for the SFE's views.

Every part is exposed by name: ``world.phantom``, ``world.robot`` (a ``SimRaven``),
``world.sfe``, ``world.stereo``, ``world.tissue`` and ``world.scan(...)``.
"""

from __future__ import annotations

import tempfile
from pathlib import Path

import numpy as np
import pybullet as pb
from scipy.spatial.transform import Rotation

from ..frames import Frame
from ..phantom import load_phantom
from ..robot.kinematics import RavenKinematics
from .camera import SfeCamera, raster_scan
from .error_model import ErrorModel
from .raven import SimRaven, ToolAdapter
from .render import HeightField
from .stereo import StereoRig
from .tissue import Tissue
from .urdf import JOINT_NAMES, joint_positions, write_raven_urdf

__all__ = ["World", "StereoCameras"]

MM = 1e-3


class StereoCameras:
    """The webcam pair, looking at the arm's adapter markers and shaft as they really are."""

    def __init__(self, rig: StereoRig, field: HeightField, robot: SimRaven):
        self.rig, self.field, self.robot = rig, field, robot

    def capture(self) -> tuple[Frame, Frame]:
        """(left, right) frames; their poses are the rig's calibrated ones (exact here)."""
        T = self.robot.true_tip_pose()
        markers = (T[:3, :3] @ self.robot.adapter.markers.T).T + T[:3, 3]
        shaft = (T[:3, 3], T[:3, 3] - 110.0 * T[:3, 2], self.robot.adapter.suction_diameter_mm / 2)
        out = []
        for pose in self.rig.poses():
            img = self.rig.render(self.field, pose, markers=markers, shaft=shaft)
            out.append(Frame(img, pose, self.rig.intrinsics, self.robot.time, pose))
        return out[0], out[1]

    def true_markers(self) -> np.ndarray:
        """Marker centres in the world (simulation only)."""
        T = self.robot.true_tip_pose()
        return (T[:3, :3] @ self.robot.adapter.markers.T).T + T[:3, 3]


class World:
    """The simulated bench around a phantom.

    Parameters
    ----------
    phantom : Phantom, optional
        Default ``load_phantom("default")``.
    seed : int
        Seeds the robot's error model and the SFE's power-up rotation.
    error_model : "default", ErrorModel or None
        "default" is ``ErrorModel(seed=seed)`` (1 to 2 mm of tip error); None is a perfect robot.
    wet : bool
        A wet cavity: specular highlights in the SFE frames.
    adapter_setup : str
        "parallel" or "angled" (thesis Fig. 6.2).
    stereo_scale : float
        Webcam resolution factor (1.0: 1280x960).
    """

    def __init__(self, phantom=None, *, seed: int = 0, error_model="default", wet: bool = False,
                 adapter_setup: str = "parallel", stereo_scale: float = 0.5, rcm_mm=(0.0, 0.0, 60.0)):
        self.phantom = load_phantom() if phantom is None else phantom
        if isinstance(error_model, str):
            if error_model != "default":
                raise ValueError(f"error_model must be 'default', an ErrorModel or None, got {error_model!r}")
            error_model = ErrorModel(seed=seed)
        elif error_model is not None and not isinstance(error_model, ErrorModel):
            raise TypeError(f"error_model must be 'default', an ErrorModel or None, got {type(error_model).__name__}")
        self.seed = seed
        kin = RavenKinematics(rcm=rcm_mm)
        self.robot = SimRaven(kin, error_model=error_model, adapter=ToolAdapter(adapter_setup))
        self.field = HeightField(self.phantom)
        from .sfe import SfeOptics

        self.sfe = SfeCamera(self.field, self.robot, optics=SfeOptics.powered_up(seed), wet=wet)
        self.stereo = StereoCameras(StereoRig(scale=stereo_scale), self.field, self.robot)
        self.tissue = Tissue(self.phantom)
        self._tissue_shown = self.tissue.version  # the field already shows the untouched tissue
        self.robot.listeners.append(self._on_step)
        self._tmp = tempfile.TemporaryDirectory(prefix="toolkit-world-")
        self.client = pb.connect(pb.DIRECT)
        self._build_bodies(kin)
        self._sync()

    # ---------------------------------------------------------------- pybullet

    def _build_bodies(self, kin: RavenKinematics) -> None:
        tmp = Path(self._tmp.name)
        obj = self.phantom.to_obj(tmp, spacing_mm=0.5)
        c = self.client
        col = pb.createCollisionShape(pb.GEOM_MESH, fileName=str(obj), meshScale=[MM] * 3,
                                      flags=pb.GEOM_FORCE_CONCAVE_TRIMESH, physicsClientId=c)
        vis = pb.createVisualShape(pb.GEOM_MESH, fileName=str(obj), meshScale=[MM] * 3, rgbaColor=[1, 1, 1, 1],
                                   physicsClientId=c)
        self.phantom_body = pb.createMultiBody(0, col, vis, physicsClientId=c)
        urdf = write_raven_urdf(tmp / "raven_ii.urdf", kin)
        quat = Rotation.from_matrix(kin.world_from_base).as_quat()
        self.robot_body = pb.loadURDF(str(urdf), basePosition=(np.asarray(kin.rcm) * MM).tolist(),
                                      baseOrientation=quat.tolist(), useFixedBase=True, physicsClientId=c)
        self._joint_ids = {pb.getJointInfo(self.robot_body, j, physicsClientId=c)[1].decode(): j
                           for j in range(pb.getNumJoints(self.robot_body, physicsClientId=c))}
        self._tip_link = self._joint_ids["tip_joint"]

    def _sync(self) -> None:
        """Put pybullet's arm at the true joints."""
        for name, value in zip(JOINT_NAMES, joint_positions(self.robot._true_q)):
            pb.resetJointState(self.robot_body, self._joint_ids[name], value, physicsClientId=self.client)

    def _on_step(self, robot) -> None:
        self._sync()
        self.tissue.on_robot_step(robot)

    def pybullet_tip(self) -> np.ndarray:
        """The tip position pybullet computes for its copy of the arm [mm] (a consistency check)."""
        st = pb.getLinkState(self.robot_body, self._tip_link, computeForwardKinematics=True, physicsClientId=self.client)
        return np.asarray(st[4]) / MM

    def contacts(self, *, distance_mm: float = 0.0) -> list:
        """pybullet contact points between the arm and the phantom (within ``distance_mm``)."""
        return pb.getClosestPoints(self.robot_body, self.phantom_body, distance_mm * MM, physicsClientId=self.client)

    # ---------------------------------------------------------------- the bench

    def _refresh_tissue(self) -> None:
        """Show the SFE the tissue as it now is (only when ablation changed it)."""
        if self.tissue.version != self._tissue_shown:
            self.field.texture = self.tissue.texture
            self.field.set_tumor(self.tissue.remaining)
            self._tissue_shown = self.tissue.version

    def capture(self, *, raw: bool = False, fluorescence: bool = False) -> Frame:
        """An SFE frame now, showing the tissue as it now is."""
        self._refresh_tissue()
        return self.sfe.capture_raw(fluorescence=fluorescence) if raw else self.sfe.capture(fluorescence=fluorescence)

    def scan(self, *, n: int = 7, spacing_mm: float = 4.0, height_mm: float = 5.0, raw: bool = False) -> list[Frame]:
        """Raster the SFE over the cavity (thesis Table 6.1) and return the frames with their poses."""
        self._refresh_tissue()
        return raster_scan(self.robot, self.sfe, n=n, spacing_mm=spacing_mm, height_mm=height_mm, raw=raw)

    def close(self) -> None:
        if self.client is not None and pb.isConnected(self.client):
            pb.disconnect(self.client)
        self.client = None
        self._tmp.cleanup()

    def __enter__(self) -> "World":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def __del__(self):
        try:
            self.close()
        except Exception:
            pass
