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

import cv2
import numpy as np
import pybullet as pb
from scipy.spatial.transform import Rotation

from ..frames import Frame
from ..geometry import look_at, rigid_transform
from ..phantom import load_phantom
from ..robot.kinematics import RavenKinematics
from ..control.scan import raster_scan
from .camera import SfeCamera
from .chessboard import Chessboard, render_chessboard
from .error_model import ErrorModel
from .raven import SimRaven, ToolAdapter
from .render import HeightField, camera_rays
from .stereo import LIGHT, MARKER_RGB, SHAFT_RGB, StereoRig
from .tissue import Tissue
from .urdf import JOINT_NAMES, joint_positions, write_raven_urdf
from .webcam import WebcamSensor, add_sensor_noise, render_objects

__all__ = ["World", "StereoCameras", "RenderedFrame"]

MM = 1e-3


class StereoCameras:
    """The webcam pair, looking at the arm's adapter markers and shaft as they really are.

    ``capture()`` waits for the next frame of the pair (``sensor.fps``, 7.5 by default: the
    robot's clock advances) and returns two :class:`RenderedFrame`. The frames
    carry no pose: the control code finds the rig by calibration (``World.stereo_tracker``).
    The cavity and the table are ray-cast once per camera; each frame adds the shaft and the
    markers in their window, then the sensor's blur, flicker and noise
    (:mod:`toolkit.sim.webcam`).
    """

    def __init__(self, rig: StereoRig, field: HeightField, robot: SimRaven, sensor: WebcamSensor | None = None):
        self.rig, self.field, self.robot = rig, field, robot
        self.sensor = WebcamSensor() if sensor is None else sensor
        self.index = -1  # the last frame taken
        self.hidden: set = set()  # markers hidden from view (a hand, a drape): tests of lost tracking
        self._backgrounds = None

    def _background(self):
        if self._backgrounds is None:
            out = []
            for pose in self.rig.poses():
                img, depth = self.rig.render_background(self.field, pose)
                if self.sensor.blur_px > 0:
                    img = cv2.GaussianBlur(img, (0, 0), self.sensor.blur_px, borderType=cv2.BORDER_REPLICATE)
                out.append((pose, img, depth))
            self._backgrounds = out
        return self._backgrounds

    def scene(self) -> tuple[np.ndarray, tuple]:
        """(spheres (M, 4): marker centres and radius, shaft (p0, p1, radius)) as they really are."""
        T = self.robot.true_tip_pose()
        markers = (T[:3, :3] @ self.robot.adapter.markers.T).T + T[:3, 3]
        spheres = np.column_stack([markers, np.full(len(markers), self.rig.marker_radius_mm)])
        spheres = spheres[[k for k in range(len(spheres)) if k not in self.hidden]]
        shaft = (T[:3, 3], T[:3, 3] - 110.0 * T[:3, 2], self.robot.adapter.suction_diameter_mm / 2)
        return spheres, shaft

    def render_pair(self, index: int) -> tuple[np.ndarray, np.ndarray]:
        """The pair of frame ``index`` at the arm's present true pose (no waiting)."""
        spheres, shaft = self.scene()
        return self._render(0, index, spheres, shaft), self._render(1, index, spheres, shaft)

    def _render(self, cam: int, index: int, spheres, shaft, window=None, windows=None):
        pose, img, depth = self._background()[cam]
        if getattr(self, "_K", (None,))[0] is not self.rig:  # the rig is frozen: its intrinsics once
            K = self.rig.intrinsics
            self._K = (self.rig, K, camera_rays(K, *self.rig.size))
        _, K, rays = self._K
        return render_objects(img, depth, rays, pose, K, spheres=spheres,
                              sphere_rgb=MARKER_RGB, shaft=shaft, shaft_rgb=SHAFT_RGB, light=LIGHT, sensor=self.sensor,
                              camera=cam, index=index, window=window, windows=windows)

    def capture(self) -> tuple["RenderedFrame", "RenderedFrame"]:
        """Wait for the next frame time and return the (left, right) pair taken then.

        The frames hold the scene as it was then and render their pixels when read: the whole
        image (``.image``), or only a window of it (``.window(r0, r1, c0, c1)``), the same pixels
        either way. A region-of-interest tracker reads windows; the whole frame costs 20x more.
        """
        fps = self.sensor.fps
        index = max(self.index + 1, int(np.ceil(self.robot.time * fps - 1e-9)))
        self.robot.wait(index / fps - self.robot.time)
        self.index = index
        spheres, shaft = self.scene()
        t = index / fps
        return (RenderedFrame(self, 0, index, t, spheres, shaft), RenderedFrame(self, 1, index, t, spheres, shaft))

    def true_markers(self) -> np.ndarray:
        """Marker centres in the world (simulation only)."""
        T = self.robot.true_tip_pose()
        return (T[:3, :3] @ self.robot.adapter.markers.T).T + T[:3, 3]


class RenderedFrame:
    """A simulated webcam frame (a :class:`~toolkit.frames.WebcamFrame` with the same fields),
    rendered when its pixels are read.

    ``image`` renders the whole frame once; ``window(r0, r1, c0, c1)`` renders only those rows
    and columns (or slices the whole frame when it was already rendered). Both give the same
    pixels: noise, blur and flicker are keyed by the pixel's place and the frame's index.
    """

    def __init__(self, cameras: StereoCameras, camera: int, index: int, timestamp: float, spheres, shaft):
        self._cameras, self._camera, self._scene = cameras, camera, (spheres, shaft)
        self.index, self.timestamp = int(index), float(timestamp)
        self._image = None
        w, h = cameras.rig.size
        self.shape = (h, w, 3)

    @property
    def image(self) -> np.ndarray:
        if self._image is None:
            self._image = self._cameras._render(self._camera, self.index, *self._scene)
        return self._image

    def window(self, r0: int, r1: int, c0: int, c1: int) -> np.ndarray:
        """Rows ``r0:r1`` and columns ``c0:c1`` of the frame (clipped to it)."""
        if self._image is not None:
            return self._image[max(r0, 0):r1, max(c0, 0):c1]
        return self._cameras._render(self._camera, self.index, *self._scene, window=(r0, r1, c0, c1))

    def windows(self, boxes) -> list[np.ndarray]:
        """``[self.window(*box) for box in boxes]``, the frame's scene set up once for them all."""
        if self._image is not None:
            return [self.window(*b) for b in boxes]
        return self._cameras._render(self._camera, self.index, *self._scene, windows=[tuple(b) for b in boxes])

    def __repr__(self) -> str:
        return f"RenderedFrame(camera={self._camera}, index={self.index}, timestamp={self.timestamp:.3f})"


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
    webcam : WebcamSensor, optional
        The webcams' noise, blur, flicker and frame rate; default ``WebcamSensor(seed=seed)``.
        ``WebcamSensor.ideal()`` gives the renderer's noise-free frames.
    tissue_drift_mm_per_min : float or (2,) array_like
        Slow tissue motion (§5.3.2: "a slight tissue motion might occur anytime"): the cavity
        wall slides in the rim plane at this speed, along world x for a number or along the
        given (x, y) velocity [mm/min]. It starts at robot time ``drift_from_s`` (settable;
        0 by default). The SFE, the ablation and pybullet's contacts see the moved tissue; the
        webcams watch the tool, and their background (the phantom holder) stays put.
        Default 0: no motion.
    """

    def __init__(self, phantom=None, *, seed: int = 0, error_model="default", wet: bool = False,
                 adapter_setup: str = "parallel", stereo_scale: float = 0.5, rcm_mm=(0.0, 0.0, 60.0),
                 webcam: WebcamSensor | None = None, tissue_drift_mm_per_min=0.0):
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
        if webcam is not None and not isinstance(webcam, WebcamSensor):
            raise TypeError(f"webcam must be a WebcamSensor or None, got {type(webcam).__name__}")
        self.stereo = StereoCameras(StereoRig(scale=stereo_scale), self.field, self.robot,
                                    WebcamSensor(seed=seed) if webcam is None else webcam)
        drift = np.asarray(tissue_drift_mm_per_min, float).reshape(-1)
        if drift.size == 1:
            drift = np.r_[drift, 0.0]
        if drift.shape != (2,) or not np.all(np.isfinite(drift)):
            raise ValueError("tissue_drift_mm_per_min must be a finite number or (x, y) velocity [mm/min], "
                             f"got {tissue_drift_mm_per_min!r}")
        self.drift_mm_per_min = drift
        self.drift_from_s = 0.0
        self.tissue = Tissue(self.phantom, offset=self.tissue_offset)
        self.sfe.tissue_offset = self.tissue_offset
        self._stereo_calibration = None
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
        """Put pybullet's arm at the true joints (when they moved)."""
        q = self.robot.true_joints
        if getattr(self, "_synced", None) == q.tobytes():
            return
        self._synced = q.tobytes()
        for name, value in zip(JOINT_NAMES, joint_positions(q)):
            pb.resetJointState(self.robot_body, self._joint_ids[name], value, physicsClientId=self.client)

    def _on_step(self, robot) -> None:
        self._sync()
        self.tissue.on_robot_step(robot)

    def pybullet_tip(self) -> np.ndarray:
        """The tip position pybullet computes for its copy of the arm [mm] (a consistency check)."""
        st = pb.getLinkState(self.robot_body, self._tip_link, computeForwardKinematics=True, physicsClientId=self.client)
        return np.asarray(st[4]) / MM

    def tissue_offset(self) -> np.ndarray:
        """How far the tissue has drifted from where the phantom defines it, now [mm] (3,)."""
        return self.tissue_offset_at(self.robot.time)

    def tissue_offset_at(self, time_s: float) -> np.ndarray:
        """How far the tissue had drifted at robot time ``time_s`` [mm] (3,) (simulation only)."""
        t = max(0.0, float(time_s) - self.drift_from_s)
        return np.r_[self.drift_mm_per_min * t / 60.0, 0.0]

    def contacts(self, *, distance_mm: float = 0.0) -> list:
        """pybullet contact points between the arm and the phantom (within ``distance_mm``)."""
        if np.any(self.drift_mm_per_min):
            pb.resetBasePositionAndOrientation(self.phantom_body, (self.tissue_offset() * MM).tolist(), [0, 0, 0, 1],
                                               physicsClientId=self.client)
        return pb.getClosestPoints(self.robot_body, self.phantom_body, distance_mm * MM, physicsClientId=self.client)

    # ---------------------------------------------------------------- the bench

    def _refresh_tissue(self) -> None:
        """Show the SFE the tissue as it now is (only when ablation changed it)."""
        if self.tissue.version != self._tissue_shown:
            self.field.texture = self.tissue.texture
            self.field.set_tumor(self.tissue.remaining)
            self._tissue_shown = self.tissue.version

    @property
    def intrinsics(self):
        """The SFE's ideal camera, as its preprocessed frames carry it (``Frame.intrinsics``)."""
        return self.sfe.optics.intrinsics

    def capture(self, *, raw: bool = False, fluorescence: bool = False) -> Frame:
        """An SFE frame now, showing the tissue as it now is."""
        self._refresh_tissue()
        return self.sfe.capture_raw(fluorescence=fluorescence) if raw else self.sfe.capture(fluorescence=fluorescence)

    def scan(self, *, n: int = 7, spacing_mm: float = 4.0, height_mm: float = 5.0, raw: bool = False,
             tracker=None) -> list[Frame]:
        """Raster the SFE over the cavity (thesis Table 6.1) and return the frames with their poses.

        The poses are the robot's belief, or with ``tracker`` (``world.stereo_tracker()``) the
        SFE poses the webcams measure (see :func:`toolkit.control.raster_scan`).
        """
        self._refresh_tissue()
        return raster_scan(self.robot, self.sfe, n=n, spacing_mm=spacing_mm, height_mm=height_mm, raw=raw,
                           tracker=tracker)

    # ---------------------------------------------------------------- stereo tracking

    #: the board on the phantom holder that registers the webcams to the world: 9 x 6 squares of
    #: 6 mm (even along one side, so its corners number one way only), lying on the rim plane
    #: z = 0, centred on the cavity's axis, squares along world x and y
    REGISTRATION_BOARD = Chessboard(squares=(9, 6), square_mm=6.0)
    WORLD_FROM_REGISTRATION_BOARD = rigid_transform(translation=(-27.0, -18.0, 0.0))

    def calibration_images(self, n: int = 12, *, seed: int | None = None) -> tuple[list, list]:
        """Chessboard views for the webcams' calibration: the board held at ``n`` random poses
        around the workspace, seen by both cameras at once (with the webcams' sensor model)."""
        rng = np.random.default_rng([self.seed if seed is None else seed, 31])
        board = self.REGISTRATION_BOARD
        rig = self.stereo.rig
        left_pose, right_pose = rig.poses()
        target = np.asarray(rig.target_mm, float)
        facing = look_at(target, 0.5 * (left_pose[:3, 3] + right_pose[:3, 3]), up=(0.0, 0.0, 1.0))  # board z -> rig
        lefts, rights = [], []
        centre = np.array([board.squares[0], board.squares[1], 0.0]) * board.square_mm / 2
        for k in range(int(n)):
            tilt = Rotation.from_rotvec(rng.uniform(-0.45, 0.45, 3) * [1.0, 1.0, 0.3]).as_matrix()
            R = facing[:3, :3] @ tilt @ np.diag([1.0, -1.0, -1.0])  # board normal back towards the cameras
            p = target + rng.uniform([-12, -10, -12], [12, 10, 12])
            pose = rigid_transform(R, p - R @ centre)
            for out, cam, wfc in ((lefts, 0, left_pose), (rights, 1, right_pose)):
                out.append(self._webcam_view(render_chessboard(board, pose, wfc, rig.intrinsics), cam, 10_000 + k))
        return lefts, rights

    def registration_images(self) -> tuple[np.ndarray, np.ndarray]:
        """Both webcams' view of the registration board at its known place (``WORLD_FROM_REGISTRATION_BOARD``)."""
        rig = self.stereo.rig
        return tuple(self._webcam_view(render_chessboard(self.REGISTRATION_BOARD, self.WORLD_FROM_REGISTRATION_BOARD,
                                                         pose, rig.intrinsics), cam, 20_000)
                     for cam, pose in enumerate(rig.poses()))

    def _webcam_view(self, grey: np.ndarray, camera: int, index: int) -> np.ndarray:
        img = np.repeat(grey[..., None], 3, axis=2).astype(np.float32)
        sensor = self.stereo.sensor
        if sensor.blur_px > 0:
            img = cv2.GaussianBlur(img, (0, 0), sensor.blur_px, borderType=cv2.BORDER_REPLICATE)
        return add_sensor_noise(img, sensor, camera, index)

    @property
    def stereo_calibration(self):
        """(StereoCalibration, world_from_stereo, registration RMS [mm]) once :meth:`stereo_tracker`
        has calibrated the webcams, else None."""
        return self._stereo_calibration

    def stereo_tracker(self, **options):
        """A :class:`toolkit.control.StereoTracker` for this bench's webcams, calibrated as a lab would.

        The pair is calibrated from :meth:`calibration_images` (``cv2.stereoCalibrate``) and
        registered to the world with the board on the phantom holder (:meth:`registration_images`):
        nothing here reads the rig's true poses. Options go to the tracker.
        """
        from ..control import StereoTracker, calibrate_stereo, register_to_world

        if self._stereo_calibration is None:
            board = self.REGISTRATION_BOARD
            calibration = calibrate_stereo(*self.calibration_images(), board.pattern_size, board.square_mm)
            # the corner grid starts at the first inner corner, one square in from the board's corner
            first_corner = self.WORLD_FROM_REGISTRATION_BOARD @ rigid_transform(
                translation=(board.square_mm, board.square_mm, 0.0))
            world_from_stereo, rms = register_to_world(calibration, *self.registration_images(), board.pattern_size,
                                                       board.square_mm, first_corner)
            self._stereo_calibration = (calibration, world_from_stereo, rms)
        calibration, world_from_stereo, _ = self._stereo_calibration
        return StereoTracker(calibration, self.robot.adapter, world_from_stereo=world_from_stereo, cameras=self.stereo,
                             **options)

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
