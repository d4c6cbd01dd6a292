"""RAVEN II arm kinematics: a spherical remote-centre-of-motion mechanism, in the world frame (mm).

The published constants: the shoulder and elbow axes meet at 75 degrees, the elbow and
insertion axes at 52 degrees, and all three meet at the remote centre of motion (RCM). Then
come the tool insertion (prismatic, along the tool axis), the tool roll about the shaft, and a
wrist of about 13 mm. The joint limits are shoulder 0..90 degrees and elbow 45..135 degrees;
insertion, roll and wrist are limited as set below.

Joint vector ``q = (shoulder, elbow, insertion, roll, wrist)`` in (rad, rad, mm, rad, rad).
``insertion`` is the distance from the RCM to the wrist along the shaft. The shaft therefore
always passes through the RCM: that is the mechanism's invariant.

The arm is mounted so that the tool pointing straight down (world -z) is the middle of the
shoulder and elbow ranges; the RCM sits above the cavity.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .._validate import as_array, as_vector3
from ..geometry import rotation_about

__all__ = ["RavenKinematics", "JointLimits", "RAVEN_ALPHA_1", "RAVEN_ALPHA_2", "RAVEN_WRIST_MM"]

RAVEN_ALPHA_1 = np.radians(75.0)  # shoulder axis -> elbow axis
RAVEN_ALPHA_2 = np.radians(52.0)  # elbow axis -> insertion axis
RAVEN_WRIST_MM = 13.0


@dataclass(frozen=True)
class JointLimits:
    """Lower and upper limits of (shoulder, elbow, insertion, roll, wrist) in (rad, rad, mm, rad, rad)."""

    lower: tuple = (0.0, np.radians(45.0), 20.0, -np.pi, -np.radians(80.0))
    upper: tuple = (np.radians(90.0), np.radians(135.0), 120.0, np.pi, np.radians(80.0))

    def contains(self, q, *, tol: float = 1e-9) -> bool:
        q = np.asarray(q, float)
        return bool(np.all(q >= np.asarray(self.lower) - tol) and np.all(q <= np.asarray(self.upper) + tol))

    def violations(self, q) -> list[str]:
        names = ("shoulder", "elbow", "insertion", "roll", "wrist")
        units = ("deg", "deg", "mm", "deg", "deg")
        out = []
        for i, (v, lo, hi) in enumerate(zip(q, self.lower, self.upper)):
            if not lo - 1e-9 <= v <= hi + 1e-9:
                conv = np.degrees if units[i] == "deg" else (lambda x: x)
                out.append(f"{names[i]} {conv(v):.2f} {units[i]} outside [{conv(lo):.2f}, {conv(hi):.2f}]")
        return out


def _rx(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def _rz(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


@dataclass(frozen=True, eq=False)
class RavenKinematics:
    """Forward and inverse kinematics of one RAVEN II arm.

    Parameters
    ----------
    rcm : (3,) array_like
        Remote centre of motion in the world [mm].
    limits : JointLimits
    wrist_mm : float
        Wrist length: from the wrist joint to the tool tip [mm].

    Examples
    --------
    >>> kin = RavenKinematics(rcm=(0.0, 0.0, 60.0))
    >>> q = kin.ik([2.0, -3.0, -5.0])
    >>> np.round(kin.fk(q)[:3, 3], 9).tolist()
    [2.0, -3.0, -5.0]
    """

    rcm: tuple = (0.0, 0.0, 60.0)
    limits: JointLimits = field(default_factory=JointLimits)
    wrist_mm: float = RAVEN_WRIST_MM

    def __post_init__(self):
        r = as_vector3(self.rcm, "rcm")  # [mm]
        object.__setattr__(self, "rcm", tuple(float(v) for v in r))
        # mount: the mid-range tool direction points straight down (world -z)
        mid = self._axis_local(0.5 * (self.limits.lower[0] + self.limits.upper[0]),
                               0.5 * (self.limits.lower[1] + self.limits.upper[1]))
        down = np.array([0.0, 0.0, -1.0])
        axis = np.cross(mid, down)
        angle = np.arctan2(np.linalg.norm(axis), np.dot(mid, down))
        base = rotation_about(axis, angle) if np.linalg.norm(axis) > 1e-12 else np.eye(3)
        object.__setattr__(self, "world_from_base", base)

    # ---------------------------------------------------------------- the spherical mechanism

    @staticmethod
    def _axis_local(shoulder: float, elbow: float) -> np.ndarray:
        """Tool-axis direction in the base frame (shoulder axis = base z)."""
        return _rz(shoulder) @ _rx(RAVEN_ALPHA_1) @ _rz(elbow) @ _rx(RAVEN_ALPHA_2) @ np.array([0.0, 0.0, 1.0])

    def _frame_local(self, shoulder: float, elbow: float, roll: float) -> np.ndarray:
        """Rotation of the tool shaft frame (z along the shaft, into the patient) in the base frame."""
        return _rz(shoulder) @ _rx(RAVEN_ALPHA_1) @ _rz(elbow) @ _rx(RAVEN_ALPHA_2) @ _rz(roll)

    def shaft_direction(self, q) -> np.ndarray:
        """Unit direction of the shaft (from the RCM into the patient) in the world."""
        q = self._q(q)
        return self.world_from_base @ self._axis_local(q[0], q[1])

    def joint_axes(self, q) -> tuple:
        """The spherical mechanism's three axes through the RCM, as world unit vectors: shoulder,
        elbow and insertion (the shaft, pointing into the patient)."""
        q = self._q(q)
        B = self.world_from_base
        return (B @ np.array([0.0, 0.0, 1.0]), B @ _rz(q[0]) @ _rx(RAVEN_ALPHA_1) @ np.array([0.0, 0.0, 1.0]),
                self.shaft_direction(q))

    def fk(self, q) -> np.ndarray:
        """Pose ``world_from_tool`` (4x4, mm) of the tool tip for joints ``q``.

        The tool frame's z axis points along the tool (into the patient); the tip is
        ``wrist_mm`` beyond the wrist joint, bent by the wrist angle about the tool frame's x.
        """
        q = self._q(q)
        shaft = self.world_from_base @ self._frame_local(q[0], q[1], q[3])
        wrist_point = np.asarray(self.rcm) + q[2] * shaft[:, 2]
        tool = shaft @ _rx(q[4])
        T = np.eye(4)
        T[:3, :3] = tool
        T[:3, 3] = wrist_point + self.wrist_mm * tool[:, 2]
        return T

    def wrist_point(self, q) -> np.ndarray:
        """World position of the wrist joint (the shaft's end) [mm]."""
        q = self._q(q)
        return np.asarray(self.rcm) + q[2] * self.shaft_direction(q)

    def ik(self, point, *, roll: float = 0.0, wrist: float = 0.0) -> np.ndarray:
        """Joints that put the tool tip at a world point [mm], with a given roll and wrist angle.

        Raises ``ValueError`` naming the violated limits when the point is out of reach.
        """
        p = as_vector3(point, "point")  # [mm]
        try:
            q = self._ik_unchecked(p, float(roll), float(wrist))
        except ValueError as exc:
            if "coincide" in str(exc):
                raise
            raise ValueError(f"point {np.round(p, 3).tolist()} is out of reach: {exc}") from None
        bad = self.limits.violations(q)
        if bad:
            raise ValueError(f"point {np.round(p, 3).tolist()} is out of reach: {'; '.join(bad)}")
        return q

    def _ik_unchecked(self, p: np.ndarray, roll: float, wrist: float) -> np.ndarray:
        if abs(wrist) < 1e-15:
            v = p - np.asarray(self.rcm)
            dist = np.linalg.norm(v)
            if dist < 1e-9:
                raise ValueError("point must not coincide with the remote centre of motion")
            u = v / dist
            q = self._ik_direction(u, roll)
            return np.array([q[0], q[1], dist - self.wrist_mm, roll, 0.0])
        # with a bent wrist the tip is off the shaft: iterate on the shaft direction (converges fast)
        q = self._ik_unchecked(p, roll, 0.0)
        for _ in range(50):
            q[4] = wrist
            err = p - self.fk(q)[:3, 3]
            if np.linalg.norm(err) < 1e-10:
                break
            target = self.wrist_point(q) + err  # move the wrist point by the tip error
            v = target - np.asarray(self.rcm)
            q[:2] = self._ik_direction(v / np.linalg.norm(v), roll)
            q[2] = np.linalg.norm(v)
        return q

    def _ik_direction(self, u_world: np.ndarray, roll: float) -> np.ndarray:
        """Shoulder and elbow angles giving a world shaft direction (closed form)."""
        u = self.world_from_base.T @ u_world
        a1, a2 = RAVEN_ALPHA_1, RAVEN_ALPHA_2
        cos_elbow = (np.cos(a1) * np.cos(a2) - u[2]) / (np.sin(a1) * np.sin(a2))
        if abs(cos_elbow) > 1 + 1e-12:
            raise ValueError("direction is outside the mechanism's reachable cone")
        elbow = float(np.arccos(np.clip(cos_elbow, -1.0, 1.0)))  # the positive branch (elbow 45..135 deg)
        w = _rx(a1) @ _rz(elbow) @ _rx(a2) @ np.array([0.0, 0.0, 1.0])
        shoulder = float(np.arctan2(u[1], u[0]) - np.arctan2(w[1], w[0]))
        shoulder = (shoulder + np.pi) % (2 * np.pi) - np.pi
        return np.array([shoulder, elbow])

    def rcm_distance(self, q) -> float:
        """Distance [mm] from the RCM to the shaft's line: 0 for every configuration (the invariant)."""
        q = self._q(q)
        d = self.shaft_direction(q)
        v = self.wrist_point(q) - np.asarray(self.rcm)
        return float(np.linalg.norm(v - np.dot(v, d) * d))

    def _q(self, q) -> np.ndarray:
        arr = as_array(q, "q").reshape(-1)
        if arr.shape != (5,) or not np.all(np.isfinite(arr)):
            raise ValueError(f"q must be 5 finite joint values (shoulder, elbow, insertion, roll, wrist), got {q!r}")
        return arr
