"""The simulated RAVEN II arm, with the tool adapter that carries the SFE and the suction tool.

``SimRaven`` implements :class:`toolkit.robot.Robot`. Motion is smooth and joint-space, with
per-joint speed limits, and advances simulated time. Motors follow the commanded joints
exactly. The real joints differ by the cable-driven error model, so the tip the robot
*believes* (its encoders and kinematics) is not the *true* tip (what the simulator renders and
ablates with): about 1 to 2 mm apart by default, exactly together with a perfect model.

The arm carries the tool adapter, :class:`toolkit.adapter.ToolAdapter` (thesis section 6.1.2).
"""

from __future__ import annotations

import numpy as np

from .._validate import as_points, as_positive_float
from ..adapter import ToolAdapter  # its home is hardware-neutral; the old name stays importable here
from ..robot.interface import MotionRefused, Robot
from ..robot.itp import E_STOP, INIT, PEDAL_DN, PEDAL_UP
from ..robot.kinematics import RavenKinematics
from .error_model import ErrorModel

__all__ = ["ToolAdapter", "SimRaven"]


class SimRaven(Robot):
    """One simulated RAVEN II arm carrying the tool adapter.

    Parameters
    ----------
    kinematics : RavenKinematics, optional
        Default: the RCM 60 mm above the cavity's rim.
    error_model : ErrorModel or None
        None gives a perfect robot.
    adapter : ToolAdapter, optional
    joint_speed : sequence of 5 floats
        Speed limits [rad/s, rad/s, mm/s, rad/s, rad/s].
    dt : float
        Time step [s] of motion sampling (for contact and ablation callbacks).
    """

    #: the simulated clock [s] (:attr:`toolkit.robot.Robot.time`), advanced as the arm moves and
    #: waits; an attribute here, where the interface's default is the wall clock
    time: float = 0.0

    def __init__(self, kinematics: RavenKinematics | None = None, *, error_model: ErrorModel | None = None,
                 adapter: ToolAdapter | None = None, joint_speed=(0.6, 0.6, 20.0, 2.0, 2.0), dt: float = 0.02,
                 home=(0.0, 0.0, 8.0)):
        self.kin = kinematics or RavenKinematics()
        self.model = ErrorModel.perfect() if error_model is None else error_model
        self.adapter = adapter or ToolAdapter()
        self.joint_speed = np.asarray(joint_speed, float)
        if self.joint_speed.shape != (5,) or np.any(self.joint_speed <= 0):
            raise ValueError(f"joint_speed must be 5 positive limits, got {joint_speed!r}")
        self.dt = as_positive_float(dt, "dt")
        self._cable = self.model.state()
        self.time = 0.0
        self._runlevel = PEDAL_UP
        self.listeners = []  # callables(robot) run at every motion step (ablation, contact checks)
        self.q_cmd = self._ik(home)
        self._true_q = self._cable.true_joints(self.q_cmd)
        self._stopped = False

    # ---------------------------------------------------------------- state

    @property
    def runlevel(self) -> int:
        return self._runlevel

    def set_runlevel(self, runlevel: int) -> None:
        if runlevel not in (E_STOP, INIT, PEDAL_UP, PEDAL_DN):
            raise ValueError(f"runlevel must be 0 (E_STOP), 1 (INIT), 2 (PEDAL_UP) or 3 (PEDAL_DN), got {runlevel!r}")
        self._runlevel = runlevel

    def measured_joints(self) -> np.ndarray:
        """What the encoders report (the commanded motor positions plus noise)."""
        return self._cable.measured_joints(self.q_cmd)

    def tip_pose(self) -> np.ndarray:
        """Believed ``world_from_tool`` pose (from the encoders and the kinematic model)."""
        return self.kin.fk(self.measured_joints())

    @property
    def true_joints(self) -> np.ndarray:
        """The joints where the cables really put the arm (simulation only; a copy)."""
        return self._true_q.copy()

    def true_tip_pose(self) -> np.ndarray:
        """Where the tool tip really is (simulation only)."""
        key = (self.kin, self._true_q.tobytes())
        cached = getattr(self, "_true_pose", None)
        if cached is None or cached[0][0] is not key[0] or cached[0][1] != key[1]:  # asked at every step of a wait
            cached = self._true_pose = (key, self.kin.fk(self._true_q))
        return cached[1].copy()

    def sfe_pose(self) -> np.ndarray:
        """Believed ``world_from_camera`` pose of the SFE."""
        return self.tip_pose() @ self.adapter.tool_from_sfe

    def true_sfe_pose(self) -> np.ndarray:
        """True ``world_from_camera`` pose of the SFE (simulation only)."""
        return self.true_tip_pose() @ self.adapter.tool_from_sfe

    # ---------------------------------------------------------------- motion

    def _ik(self, point) -> np.ndarray:
        q = self.kin.ik(point, roll=0.0)
        q[3] = self._map_roll(q)
        return q

    def _map_roll(self, q) -> float:
        """Tool roll that lines the SFE image up with the world like a map (x right, y up)."""
        T = self.kin.fk(np.array([q[0], q[1], q[2], 0.0, q[4]]))
        x_tool = T[:3, 0]
        z_tool = T[:3, 2]
        target = np.array([1.0, 0.0, 0.0]) - z_tool * z_tool[0]  # world x, in the plane across the tool
        angle = np.arctan2(np.dot(np.cross(x_tool, target), z_tool), np.dot(x_tool, target))
        return float(np.clip(angle, self.kin.limits.lower[3], self.kin.limits.upper[3]))

    def _drive(self, q_target: np.ndarray, min_duration: float = 0.0) -> None:
        """Joint-space motion within the speed limits (taking at least ``min_duration``), sampled every ``dt``."""
        start = self.q_cmd.copy()
        span = q_target - start
        duration = max(min_duration, float(np.max(np.abs(span) / self.joint_speed)))
        steps = max(1, int(np.ceil(duration / self.dt)))
        self._stopped = False
        for k in range(1, steps + 1):
            if self._stopped:
                return
            s = k / steps
            s = s * s * (3.0 - 2.0 * s)  # smooth start and stop
            self.q_cmd = start + s * span
            self._true_q = self._cable.true_joints(self.q_cmd)
            self.time += duration / steps
            for listener in self.listeners:
                listener(self)

    def move_to(self, point, **options) -> None:
        """Move the tool tip to a world point [mm], as the robot believes it (smooth joint motion)."""
        if self._runlevel == E_STOP:
            raise MotionRefused("robot is in E_STOP: motion refused")
        p = as_points(np.atleast_2d(point), "point", dim=3)[0]
        # aim the believed tip: the encoders see the commanded joints (plus noise), so command the IK
        self._drive(self._ik(p))

    def follow_path(self, points, *, speed_mm_s: float = 1.0, **options) -> None:
        """Follow world points (N, 3) [mm] at a Cartesian speed limit, as the robot believes them."""
        if self._runlevel == E_STOP:
            raise MotionRefused("robot is in E_STOP: motion refused")
        pts = as_points(points, "points", dim=3)
        v = as_positive_float(speed_mm_s, "speed_mm_s")
        for a, b in zip(np.vstack([self.tip_position(), pts[:-1]]), pts):
            seg = np.linalg.norm(b - a)
            n = max(1, int(np.ceil(seg / 0.25)))  # straight in Cartesian space: IK every 0.25 mm
            for k in range(1, n + 1):
                self._drive(self._ik(a + (b - a) * k / n), min_duration=seg / n / v)
                if self._stopped:
                    return

    def wait(self, seconds: float) -> None:
        """Stand still for ``seconds`` of simulated time (waiting for a camera frame, say)."""
        seconds = float(seconds)
        if seconds <= 0:
            return
        steps = max(1, int(np.ceil(seconds / self.dt)))
        for _ in range(steps):
            self.time += seconds / steps
            for listener in self.listeners:
                listener(self)

    def stop(self) -> None:
        """Stop the current motion where it is."""
        self._stopped = True

    def increment(self, arm: int, delta_mm) -> None:
        """Move the commanded tip by ``delta_mm`` [mm] (an ITP increment; the stand-in has one arm, 0)."""
        if arm != 0:
            return  # the stand-in carries the tool on the gold arm only
        target = self.kin.fk(self.q_cmd)[:3, 3] + np.asarray(delta_mm, float)
        self.q_cmd = self._ik(target)
        self._true_q = self._cable.true_joints(self.q_cmd)

    def hold(self) -> None:
        """Commanded pose := current pose (engaging the pedal); also stops any motion."""
        self._stopped = True
