"""The ``Robot`` interface: what the procedure asks of a robot, simulated or real.

Positions are world-frame millimetres; poses are 4x4 ``world_from_tool`` matrices. A robot
reports what it *believes*: the simulator knows the truth too, a real robot does not.
"""

from __future__ import annotations

import abc
import time as _time
from dataclasses import dataclass, field

import numpy as np

__all__ = ["MotionRefused", "Robot", "ToolPose"]


@dataclass(frozen=True, eq=False)
class ToolPose:
    """A tracked pose of the tool: ``world_from_tool`` at ``timestamp``, and the SFE's place on
    the tool (``tool_from_sfe``, identity when the tool carries none). Every tracker gives one;
    the stereo tracker's :class:`~toolkit.control.TrackedPose` is one with the markers it was
    fitted to and their residual.
    """

    world_from_tool: np.ndarray
    timestamp: float
    tool_from_sfe: np.ndarray = field(default_factory=lambda: np.eye(4))

    @property
    def tip(self) -> np.ndarray:
        """The tool tip in the world [mm] (a copy)."""
        return self.world_from_tool[:3, 3].copy()

    @property
    def world_from_sfe(self) -> np.ndarray:
        return self.world_from_tool @ self.tool_from_sfe


class MotionRefused(RuntimeError):
    """A robot refused a motion: its safety gate, an E-stop, lost or stale tracking, or a robot
    that does not respond. The motion stopped where it was; the message says why."""


class Robot(abc.ABC):
    """Operations the procedure needs from a robot arm carrying the SFE and the suction tool."""

    @property
    def time(self) -> float:
        """The robot's clock [s], which every executor, check and timing reads: the wall clock
        (``time.monotonic``) on a real robot; a simulated robot's own time on the bench
        (``toolkit.sim.SimRaven`` keeps it as an attribute, advanced as it moves and waits).
        The cell's links wait on a :class:`toolkit.robot.clock.Clock` that counts the same
        seconds (:class:`~toolkit.robot.SimClock` on the bench, :class:`~toolkit.robot.RealClock`
        on hardware)."""
        return _time.monotonic()

    @property
    @abc.abstractmethod
    def runlevel(self) -> int:
        """RAVEN runlevel: 0 E_STOP, 1 INIT, 2 PEDAL_UP, 3 PEDAL_DN."""

    @abc.abstractmethod
    def tip_pose(self) -> np.ndarray:
        """Believed ``world_from_tool`` pose of the tool tip (4x4, mm)."""

    def tip_position(self) -> np.ndarray:
        """Believed tool-tip position (3,) in mm."""
        return self.tip_pose()[:3, 3].copy()

    @abc.abstractmethod
    def move_to(self, point, **options) -> None:
        """Move the tool tip to a world point (mm), as the robot believes it.

        Raises :class:`MotionRefused` when the robot will not make the motion."""

    @abc.abstractmethod
    def follow_path(self, points, *, speed_mm_s: float, **options) -> None:
        """Follow a path of world points (N, 3) at a speed limit [mm/s]."""

    @abc.abstractmethod
    def stop(self) -> None:
        """Stop any motion now."""

    @abc.abstractmethod
    def increment(self, arm: int, delta_mm) -> None:
        """Move the commanded tip of ``arm`` by ``delta_mm`` (the ITP network command)."""

    @abc.abstractmethod
    def hold(self) -> None:
        """Reset the commanded pose to the current pose (on engaging the pedal)."""
