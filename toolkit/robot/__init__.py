"""Robots: the ``Robot`` interface, the RAVEN II ITP codec and its UDP server.

``toolkit.robot.itp`` packs and unpacks RAVEN ``u_struct`` / ``v_struct`` packets;
``toolkit.robot.server.ItpServer`` listens on loopback the way a RAVEN II does. The simulated
RAVEN (``toolkit.sim``) implements :class:`Robot`, and so does the hardware cell,
:class:`RavenItpRobot`, whose every increment passes the :class:`SafetyGate` first;
:func:`toolkit.cell.send_plan` executes a plan on it only with a matching :class:`Approval`. A RAVEN applies
increments in each arm's own ITP frame (:mod:`toolkit.robot.mapping`); the cell converts with an
:class:`ItpRegistration`, which :func:`register_itp` measures.
"""

from . import itp, mapping
from .approval import Approval, plan_digest
from .itp_robot import RavenItpRobot, cavity_workspace
from .clock import Clock, RealClock, SimClock
from .gate import SafetyGate, Verdict
from .interface import MotionRefused, Robot, ToolPose
from .registration import ItpRegistration, NotRegistered, RegistrationFailed, fit_registration, register_itp
from .server import ItpServer, ServerStats

__all__ = ["Approval", "Clock", "ItpRegistration", "ItpServer", "MotionRefused", "NotRegistered", "RavenItpRobot",
           "RealClock", "RegistrationFailed", "Robot", "SafetyGate", "ServerStats", "SimClock", "ToolPose", "Verdict",
           "cavity_workspace", "fit_registration", "itp", "mapping", "plan_digest", "register_itp"]
