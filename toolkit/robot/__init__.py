"""Robots: the ``Robot`` interface, the RAVEN II ITP codec and its UDP server.

``toolkit.robot.itp`` packs and unpacks RAVEN ``u_struct`` / ``v_struct`` packets;
``toolkit.robot.server.ItpServer`` listens on loopback the way a RAVEN II does. The simulated
RAVEN (``toolkit.sim``) implements :class:`Robot`, and so will the hardware cell, whose every
increment passes the :class:`SafetyGate` first.
"""

from . import itp
from .approval import Approval, plan_digest
from .gate import SafetyGate, Verdict
from .interface import Robot
from .server import ItpServer, ServerStats

__all__ = ["Approval", "ItpServer", "Robot", "SafetyGate", "ServerStats", "Verdict", "itp", "plan_digest"]
