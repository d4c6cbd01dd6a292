"""Robots: the ``Robot`` interface, the RAVEN II ITP codec and the driver that speaks it.

``toolkit.robot.itp`` packs and unpacks RAVEN ``u_struct`` / ``v_struct`` packets (the
stand-in RAVEN that listens for them is a test rig, :class:`toolkit.bench.ItpServer`). The simulated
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
from .bringup import register_itp
from .registration import ItpRegistration, NotRegistered, RegistrationFailed, fit_registration

def __getattr__(name):
    # ItpServer's address as issue 27 named it (it lives with the test rigs, toolkit.bench): resolved
    # on first use, so importing toolkit.robot never imports the bench
    if name in ("ItpServer", "ServerStats"):
        from ..bench import server

        return getattr(server, name)
    raise AttributeError(f"module 'toolkit.robot' has no attribute {name!r}")


__all__ = ["Approval", "Clock", "ItpRegistration", "MotionRefused", "NotRegistered", "RavenItpRobot",
           "RealClock", "RegistrationFailed", "Robot", "SafetyGate", "SimClock", "ToolPose", "Verdict",
           "cavity_workspace", "fit_registration", "itp", "mapping", "plan_digest", "register_itp"]
