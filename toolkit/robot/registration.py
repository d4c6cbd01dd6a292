"""The cell's frames: which way an ITP increment moves the tool in the world, measured.

A RAVEN II applies each arm's ``delx/dely/delz`` in that arm's base frame, through a fixed
rotation (:mod:`toolkit.robot.mapping`), and the base frame stands somewhere in the room. The
cell closes its loop on a tracker in the world frame, so before it may move an arm it must know
the rotation from that arm's ITP frame to the world: an :class:`ItpRegistration`.

:func:`~toolkit.robot.bringup.register_itp` measures it from nothing but the workspace. It opens the link for its own
probes only, and the cell is left disarmed afterwards. From where the tracker sees the tool,
it checks that a ball of the probes' reach, allowing the largest gain it accepts, lies inside
the gate's workspace and clear of every forbidden zone. It then sends small, slow increments
along each ITP axis, both ways. Before each measured leg it sends a short preload in the same
direction, which takes up the cables' backlash so the leg measures the mechanism and not the
dead band. Every packet passes the gate. The tracker watches every probe while it moves and
stops it if the tip leaves the ball. The tracked legs ``(itp, world)`` give the linear map by
least squares; its nearest rotation (SVD, determinant +1) is the registration and its mean
singular value the scale. The residual is the RMS misfit of the legs [mm].

A world motion that is a mirror image of the ITP frame (determinant < 0: a flipped tracker
axis), or an axis along which the tool did not move (a swapped arm, a robot not engaged), is
refused with a message that says which.

Examples
--------
>>> import numpy as np
>>> reg = ItpRegistration(np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]]))
>>> reg.world_from_itp((1.0, 0.0, 0.0)).round(3).tolist()       # ITP x moves the tool along world y
[0.0, 1.0, 0.0]
>>> d_um, step = reg.packet(np.array([0.0, 0.0105, -0.002]))     # a world step [mm] as a packet
>>> d_um.tolist(), step.round(4).tolist()
([10, 0, -2], [0.0, 0.01, -0.002])
"""

from __future__ import annotations

import datetime as _dt
import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .._validate import as_positive_float
from .mapping import BUILDS, itp_to_base

__all__ = ["ItpRegistration", "NotRegistered", "RegistrationFailed", "fit_registration"]


class NotRegistered(PermissionError):
    """The cell has no ITP registration: it does not know which way its increments move the tool."""


class RegistrationFailed(RuntimeError):
    """The probes did not give a usable registration (the message says what was seen)."""


def _rotation(R, name="rotation") -> np.ndarray:
    try:
        R = np.asarray(R, float)
    except (TypeError, ValueError):
        raise TypeError(f"{name} must be a 3x3 rotation matrix, got {type(R).__name__}") from None
    if R.shape != (3, 3) or not np.all(np.isfinite(R)):
        raise ValueError(f"{name} must be a finite 3x3 rotation (world from ITP), got shape {R.shape}")
    if not np.allclose(R.T @ R, np.eye(3), atol=1e-6) or np.linalg.det(R) < 0:
        raise ValueError(f"{name} must be a rotation (orthonormal, determinant +1), got {R.round(4).tolist()}")
    return R.copy()


@dataclass(frozen=True, eq=False)
class ItpRegistration:
    """The world-from-ITP rotation of one arm: ITP increment -> world motion.

    Parameters
    ----------
    rotation : (3, 3) array_like
        ``world_motion = scale * rotation @ itp_increment``.
    scale : float
        World millimetres per ITP millimetre, as measured (1 for a calibrated arm; a cable's
        gain error shows here, and so do packets lost while probing, which make it smaller).
        The cell never predicts a packet's motion with less than 1 (:meth:`packet`): a tool
        that moves more than the gate believes could pass it.
    residual_mm : float
        RMS misfit of the probe legs [mm] (NaN when not measured).
    when : str
        ISO 8601 time it was measured or made.
    probes : int
        Measured probe legs.
    arm : int
        0 gold, 1 green.
    build : str
        The RAVEN's build ("default" or "orientation_v"), so that the cell predicts upstream's
        truncation of the rotated increment (:mod:`toolkit.robot.mapping`).
    source : str
        "measured", or where it came from.
    """

    rotation: np.ndarray
    scale: float = 1.0
    residual_mm: float = float("nan")
    when: str = ""
    probes: int = 0
    arm: int = 0
    build: str = "default"
    source: str = "given"
    _inverse: np.ndarray = field(init=False, repr=False)

    def __post_init__(self):
        object.__setattr__(self, "rotation", _rotation(self.rotation))
        object.__setattr__(self, "scale", as_positive_float(self.scale, "scale"))
        if isinstance(self.arm, bool) or self.arm not in (0, 1):
            raise ValueError(f"arm must be 0 (gold) or 1 (green), got {self.arm!r}")
        if self.build not in BUILDS:
            raise ValueError(f"build must be one of {BUILDS}, got {self.build!r}")
        if not self.when:
            object.__setattr__(self, "when", _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"))
        object.__setattr__(self, "residual_mm", float(self.residual_mm))
        object.__setattr__(self, "probes", int(self.probes))
        object.__setattr__(self, "_inverse", self.rotation.T / self.step_scale)

    @classmethod
    def of_base(cls, world_from_base, *, arm: int = 0, build: str = "default", scale: float = 1.0,
                source: str = "the bench's own placement") -> "ItpRegistration":
        """The exact registration of an arm whose base frame is known (a bench that knows its
        own placement; a real cell measures it with :func:`register_itp`)."""
        W = np.eye(3) if world_from_base is None else np.asarray(world_from_base, float)
        W = W[:3, :3] if W.shape == (4, 4) else W
        return cls(_rotation(W, "world_from_base") @ itp_to_base(arm, build), scale=scale, residual_mm=0.0, arm=arm,
                   build=build, source=source)

    @property
    def step_scale(self) -> float:
        """The scale the cell predicts with: the measured one, but never below 1. Lost packets
        can only shorten a probe, so a scale below 1 may be the link's, not the arm's; and an arm
        that moves less than predicted only arrives later, while one that moves more than
        predicted would be ahead of the gate's point."""
        return max(1.0, self.scale)

    def world_from_itp(self, delta_itp_mm) -> np.ndarray:
        """World motion [mm] of an ITP increment [mm], as the cell predicts it (:attr:`step_scale`)."""
        return self.step_scale * self.rotation @ np.asarray(delta_itp_mm, float).reshape(3)

    def itp_from_world(self, delta_world_mm) -> np.ndarray:
        """The ITP increment [mm] that moves the tool by ``delta_world_mm`` (not rounded)."""
        return self._inverse @ np.asarray(delta_world_mm, float).reshape(3)

    def packet(self, step_world_mm) -> tuple[np.ndarray, np.ndarray]:
        """``(delta_um, carried)``: the packet's increment for a world step (whole microns,
        each ITP axis cut towards zero), and the world step it carries once the RAVEN has
        rotated it into the base frame and cut that to whole microns too (``fromITP``). Never
        longer than the step asked for."""
        v = self.itp_from_world(step_world_mm) * 1000.0
        d_um = np.trunc(v + 1e-6 * np.sign(v)).astype(np.int64)  # the nudge: 10.4999999 um from 0.0105 mm is 10
        M = itp_to_base(self.arm, self.build)
        base_um = np.trunc(M @ d_um.astype(float))  # upstream's (int) after the rotation
        carried = self.step_scale * (self.rotation @ M.T) @ base_um / 1000.0
        return d_um, carried

    def to_dict(self) -> dict:
        return {"rotation": self.rotation.tolist(), "scale": self.scale, "residual_mm": self.residual_mm,
                "when": self.when, "probes": self.probes, "arm": self.arm, "build": self.build, "source": self.source}

    @classmethod
    def from_dict(cls, data: dict) -> "ItpRegistration":
        if not isinstance(data, dict) or "rotation" not in data:
            raise ValueError(f"an ITP registration must be a dict with a 'rotation', got {type(data).__name__}")
        known = {"rotation", "scale", "residual_mm", "when", "probes", "arm", "build", "source"}
        extra = set(data) - known
        if extra:
            raise ValueError(f"an ITP registration has no field(s) {sorted(extra)}")
        return cls(**data)

    def save(self, path) -> Path:
        path = Path(path)
        path.write_text(json.dumps(self.to_dict(), indent=1))
        return path

    @classmethod
    def load(cls, path) -> "ItpRegistration":
        """A registration saved with :meth:`save` (ValueError naming the file otherwise)."""
        try:
            data = json.loads(Path(path).read_text())
            reg = cls.from_dict(data)
        except (TypeError, ValueError, KeyError) as exc:  # JSONDecodeError is a ValueError
            raise ValueError(f"{path} is not an ITP registration file: {exc}") from None
        return reg if reg.source.startswith("file") else _with(reg, source=f"file {Path(path).name} ({reg.source})")

    def angle_to(self, other: "ItpRegistration | np.ndarray") -> float:
        """Angle [rad] between this rotation and another."""
        R = other.rotation if isinstance(other, ItpRegistration) else _rotation(other, "other")
        c = (np.trace(self.rotation.T @ R) - 1.0) / 2.0
        return float(np.arccos(np.clip(c, -1.0, 1.0)))

    def __repr__(self) -> str:
        return (f"ItpRegistration(arm={self.arm}, build={self.build!r}, scale={self.scale:.4f}, "
                f"residual={self.residual_mm:.3f} mm, probes={self.probes}, {self.source}, {self.when})")


def _with(reg: ItpRegistration, **changes) -> ItpRegistration:
    d = reg.to_dict()
    d.update(changes)
    return ItpRegistration(**d)


def fit_registration(legs_itp, legs_world, *, arm: int = 0, build: str = "default",
                     min_axis_ratio: float = 0.4) -> ItpRegistration:
    """The registration that best explains probe legs: ``legs_world ~ scale * R @ legs_itp``.

    Parameters
    ----------
    legs_itp, legs_world : (N, 3) array_like
        Each leg's commanded ITP increment and tracked world displacement [mm]; the ITP legs
        must span all three axes.
    min_axis_ratio : float
        The smallest singular value of the fitted map over the largest: below it the tool
        did not move along some ITP axis, and the fit is refused.

    Examples
    --------
    >>> legs = np.vstack([np.eye(3), -np.eye(3)]) * 1.5
    >>> R = np.array([[0.0, 0.0, -1.0], [-1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
    >>> reg = fit_registration(legs, 1.25 * legs @ R.T)
    >>> np.allclose(reg.rotation, R), round(reg.scale, 3), round(reg.residual_mm, 6)
    (True, 1.25, 0.0)
    """
    D = np.asarray(legs_itp, float).reshape(-1, 3)
    W = np.asarray(legs_world, float).reshape(-1, 3)
    if D.shape != W.shape or len(D) < 3:
        raise ValueError(f"legs_itp and legs_world must be (N >= 3, 3) of the same shape, got {D.shape}, {W.shape}")
    if np.linalg.matrix_rank(D, tol=1e-9) < 3:
        raise ValueError("legs_itp must span the three ITP axes")
    A = np.linalg.lstsq(D, W, rcond=None)[0].T  # W ~ D @ A.T
    U, S, Vt = np.linalg.svd(A)
    if np.linalg.det(A) < 0:
        raise RegistrationFailed(
            f"the tracked motion is a mirror image of the ITP frame (determinant {np.linalg.det(A):.3g}): an axis is "
            "reversed (a tracker axis flipped, or the increments' signs): not a rotation, refused")
    ratio = S[-1] / S[0] if S[0] > 0 else 0.0
    if S[0] < 1e-6 or ratio < min_axis_ratio:
        weak = Vt[-1]
        axis = "xyz"[int(np.argmax(np.abs(weak)))]
        raise RegistrationFailed(
            f"the tool hardly moved along ITP {axis} (gains {np.round(S, 3).tolist()}, ratio {ratio:.2f} < "
            f"{min_axis_ratio}): the wrong arm, a robot not engaged, or a tracker that does not see it; refused")
    R = U @ Vt
    scale = float(S.mean())
    residual = float(np.sqrt(np.mean(np.sum((W - scale * D @ R.T) ** 2, axis=1))))
    return ItpRegistration(R, scale=scale, residual_mm=residual, probes=len(D), arm=arm, build=build,
                           source="measured")
