"""Our own RAVEN II URDF, generated from the same constants as :mod:`toolkit.robot.kinematics`.

The chain matches ``RavenKinematics.fk`` joint for joint:

- ``shoulder``: revolute about the base's z (the shoulder axis);
- ``elbow``: revolute, its axis 75 degrees from the shoulder axis;
- ``insertion``: prismatic along the tool axis, 52 degrees from the elbow axis, through the RCM;
- ``roll``: revolute about the tool axis;
- ``wrist``: revolute about the tool frame's x axis, with a fixed ``tip`` link ``wrist_mm``
  beyond it.

pybullet works in metres, so this module is where the arm's millimetres become metres.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..robot.kinematics import RAVEN_ALPHA_1, RAVEN_ALPHA_2, RavenKinematics

__all__ = ["raven_urdf", "write_raven_urdf", "JOINT_NAMES"]

JOINT_NAMES = ("shoulder", "elbow", "insertion", "roll", "wrist")
MM = 1e-3


def _cyl(length_m: float, radius_m: float, z_m: float, rgba: str) -> str:
    return (f'<visual><origin xyz="0 0 {z_m:.6f}"/><geometry><cylinder length="{length_m:.6f}" radius="{radius_m:.6f}"/>'
            f'</geometry><material name="m{rgba.replace(" ", "_")}"><color rgba="{rgba}"/></material></visual>'
            f'<collision><origin xyz="0 0 {z_m:.6f}"/><geometry><cylinder length="{length_m:.6f}" radius="{radius_m:.6f}"/>'
            f'</geometry></collision>')


def _inertial() -> str:
    return '<inertial><mass value="0.05"/><inertia ixx="1e-5" ixy="0" ixz="0" iyy="1e-5" iyz="0" izz="1e-5"/></inertial>'


def raven_urdf(kinematics: RavenKinematics | None = None, *, shaft_mm: float = 150.0, tool_radius_mm: float = 1.15) -> str:
    """The URDF text of one arm (the base frame at the RCM; place it with the base pose)."""
    kin = kinematics or RavenKinematics()
    lo, hi = kin.limits.lower, kin.limits.upper
    grey, dark, steel = "0.55 0.55 0.6 1", "0.25 0.25 0.3 1", "0.8 0.8 0.82 1"
    links = [
        f'<link name="base">{_inertial()}{_cyl(0.04, 0.012, 0.06, dark)}</link>',
        f'<link name="link1">{_inertial()}{_cyl(0.06, 0.006, 0.05, grey)}</link>',
        f'<link name="link2">{_inertial()}{_cyl(0.06, 0.006, 0.05, grey)}</link>',
        # the shaft: from the wrist back up through the RCM
        f'<link name="shaft">{_inertial()}{_cyl(shaft_mm * MM, tool_radius_mm * MM, -shaft_mm * MM / 2, steel)}</link>',
        f'<link name="rolled">{_inertial()}</link>',
        f'<link name="wrist_link">{_inertial()}{_cyl(kin.wrist_mm * MM, tool_radius_mm * MM, kin.wrist_mm * MM / 2, steel)}</link>',
        f'<link name="tip">{_inertial()}</link>',
    ]
    joints = [
        ("shoulder", "revolute", "base", "link1", "0 0 0", "0 0 1", lo[0], hi[0]),
        ("elbow", "revolute", "link1", "link2", f"{RAVEN_ALPHA_1:.12f} 0 0", "0 0 1", lo[1], hi[1]),
        ("insertion", "prismatic", "link2", "shaft", f"{RAVEN_ALPHA_2:.12f} 0 0", "0 0 1", lo[2] * MM, hi[2] * MM),
        ("roll", "revolute", "shaft", "rolled", "0 0 0", "0 0 1", lo[3], hi[3]),
        ("wrist", "revolute", "rolled", "wrist_link", "0 0 0", "1 0 0", lo[4], hi[4]),
    ]
    jtext = [
        f'<joint name="{n}" type="{t}"><parent link="{p}"/><child link="{c}"/><origin xyz="0 0 0" rpy="{rpy}"/>'
        f'<axis xyz="{axis}"/><limit lower="{a:.9f}" upper="{b:.9f}" effort="10" velocity="1"/></joint>'
        for n, t, p, c, rpy, axis, a, b in joints
    ]
    jtext.append(f'<joint name="tip_joint" type="fixed"><parent link="wrist_link"/><child link="tip"/>'
                 f'<origin xyz="0 0 {kin.wrist_mm * MM:.6f}"/></joint>')
    return '<?xml version="1.0"?>\n<robot name="raven_ii_stand_in">\n' + "\n".join(links + jtext) + "\n</robot>\n"


def write_raven_urdf(path, kinematics: RavenKinematics | None = None, **kwargs) -> Path:
    p = Path(path)
    p.write_text(raven_urdf(kinematics, **kwargs))
    return p


def joint_positions(q) -> list[float]:
    """Our joint vector (rad, rad, mm, rad, rad) as pybullet's (rad, rad, m, rad, rad)."""
    q = np.asarray(q, float)
    return [q[0], q[1], q[2] * MM, q[3], q[4]]
