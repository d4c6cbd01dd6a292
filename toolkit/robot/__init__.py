"""Robots: the ``Robot`` interface, the RAVEN II ITP codec and its UDP server.

``toolkit.robot.itp`` packs and unpacks RAVEN ``u_struct`` / ``v_struct`` packets;
``toolkit.robot.server.ItpServer`` listens on loopback the way a RAVEN II does. The simulated
RAVEN (``toolkit.sim``) implements :class:`Robot`, and so does the hardware cell,
:class:`RavenItpRobot`, whose every increment passes the :class:`SafetyGate` first;
:func:`send_plan` executes a plan on it only with a matching :class:`Approval`.
"""

from . import itp
from .approval import Approval, plan_digest
from .cell import NotApproved, RavenItpRobot, cavity_workspace, send_plan
from .clock import RealClock, SimClock
from .gate import SafetyGate, Verdict
from .interface import MotionRefused, Robot, ToolPose
from .server import ItpServer, ServerStats

__all__ = ["Approval", "ItpServer", "MotionRefused", "NotApproved", "RavenItpRobot", "RealClock", "Robot",
           "SafetyGate", "ServerStats", "SimClock", "ToolPose", "Verdict", "cavity_workspace", "itp", "plan_digest", "send_plan"]
