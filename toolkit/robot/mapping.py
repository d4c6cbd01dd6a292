"""The RAVEN II's ITP frames: how an increment in a packet becomes motion of an arm.

A RAVEN does not apply a packet's ``delx/dely/delz`` in the sender's frame. Upstream
``local_io.cpp`` (``teleopIntoDS1``) passes each arm's integer increment [um] to ``fromITP``
(``mapping.cpp``), which conjugates it by a fixed rotation into that arm's base frame
(``incr = ITP2Arm * incr * ITP2Arm.inverse()``: the translation becomes ``R @ d``), and then
truncates each axis to an integer micron with a C ``(int)`` cast, towards zero. The result is
added to the arm's desired position ``data1.xd``, in the arm's base frame.

The rotations, as written upstream in ``tf::Matrix3x3(r11, r12, r13, r21, ...)``:

- the default build: gold ``[[0, 0, -1], [-1, 0, 0], [0, 1, 0]]``, green
  ``[[0, 0, -1], [1, 0, 0], [0, -1, 0]]``;
- ``ORIENTATION_V`` builds: both arms ``[[0, 0, -1], [0, 1, 0], [1, 0, 0]]``, then a second
  conjugation by a rotation about z, ``GoldZ25`` (+25 degrees) for gold and ``GreenZ25``
  (-25 degrees) for green. The angle is a C ``float`` there (``float xRot_rad = -25 * d2r``),
  and so are its cosine and sine; they are kept in single precision here too.

Only in the default build is the mapping a signed permutation, exact on integers; in an
``ORIENTATION_V`` build the truncation shortens every rotated increment by up to a micron per
axis, towards zero, packet after packet.

Each arm's base frame stands somewhere in the room, so where an increment moves the tool in
the world is ``world_from_base @ base_from_itp(d)``; a client closing its loop on an external
tracker measures the product, the world-from-ITP rotation (:func:`toolkit.robot.register_itp`).

Examples
--------
>>> base_from_itp((1000, 0, 0), arm=0).tolist()          # gold, default build: ITP x -> base -y
[0, -1000, 0]
>>> base_from_itp((1000, 0, 0), arm=0, build="orientation_v").tolist()   # ITP x -> base z
[0, 0, 1000]
>>> base_from_itp((0, 0, 1000), arm=1, build="orientation_v").tolist()   # 1000 cos 25, 1000 sin 25, cut
[-906, 422, 0]
"""

from __future__ import annotations

import numpy as np

__all__ = ["BUILDS", "GOLD", "GREEN", "itp_to_base", "base_from_itp", "world_from_itp"]

BUILDS = ("default", "orientation_v")
GOLD, GREEN = 0, 1

_ITP2GOLD = np.array([[0, 0, -1], [-1, 0, 0], [0, 1, 0]], float)
_ITP2GREEN = np.array([[0, 0, -1], [1, 0, 0], [0, -1, 0]], float)
_ITP2V = np.array([[0, 0, -1], [0, 1, 0], [1, 0, 0]], float)


def _rz_float(angle_deg: float) -> np.ndarray:
    """``tf::Matrix3x3(cos a, -sin a, 0, sin a, cos a, 0, 0, 0, 1)`` with ``a`` a C float
    (mapping.cpp's ``xRot_rad``) and its cosine and sine taken in single precision."""
    a = np.float32(np.float32(angle_deg) * np.float32(np.pi / 180.0))
    c, s = float(np.cos(a, dtype=np.float32)), float(np.sin(a, dtype=np.float32))
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


_Z25 = {GOLD: _rz_float(25.0), GREEN: _rz_float(-25.0)}  # GoldZ25 = Rz(-xRot_rad), xRot_rad = -25 deg


def _check(arm, build) -> None:
    if isinstance(arm, bool) or arm not in (GOLD, GREEN):
        raise ValueError(f"arm must be 0 (gold) or 1 (green), got {arm!r}")
    if build not in BUILDS:
        raise ValueError(f"build must be one of {BUILDS}, got {build!r}")


def itp_to_base(arm: int = GOLD, build: str = "default") -> np.ndarray:
    """The 3x3 rotation ``fromITP`` applies to ``arm``'s increment in ``build`` (a copy)."""
    _check(arm, build)
    if build == "default":
        return (_ITP2GOLD if arm == GOLD else _ITP2GREEN).copy()
    return _Z25[arm] @ _ITP2V


def base_from_itp(delta_um, *, arm: int = GOLD, build: str = "default") -> np.ndarray:
    """An ITP increment (3 integers [um]) as ``fromITP`` hands it to the arm: rotated into the
    arm's base frame and truncated towards zero per axis (C ``(int)``). Integers, (3,)."""
    d = np.asarray(delta_um)
    if d.shape != (3,) or not np.all(np.isfinite(d)):
        raise ValueError(f"delta_um must be three integers [um], got {delta_um!r}")
    if not np.all(np.asarray(d, float) == np.round(np.asarray(d, float))):
        raise ValueError(f"delta_um must be whole microns (the packet carries int32), got {delta_um!r}")
    rotated = itp_to_base(arm, build) @ np.asarray(d, float)
    return np.trunc(rotated).astype(np.int64)


def world_from_itp(world_from_base, *, arm: int = GOLD, build: str = "default") -> np.ndarray:
    """The 3x3 rotation taking ``arm``'s ITP increments to world motion, for a base frame at
    ``world_from_base`` (4x4 or 3x3): what :func:`toolkit.robot.register_itp` measures."""
    W = np.asarray(world_from_base, float)
    if W.shape == (4, 4):
        W = W[:3, :3]
    if W.shape != (3, 3):
        raise ValueError(f"world_from_base must be a 4x4 pose or a 3x3 rotation, got shape {W.shape}")
    return W @ itp_to_base(arm, build)
