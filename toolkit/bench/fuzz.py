"""Fuzzed plans for the hardware cell, and the judge of what reached the robot.

:func:`fuzzed_plan` draws, from a seed, a plan of one of :data:`KINDS` with an approval:
ordinary, hostile (a via-point kilometres away), NaN-laden, leaving the workspace, crossing a
forbidden zone, or changed after approval. :func:`judge` then reads the **server's** receive
log, never the cell's belief: every datagram applied must be one the cell logged as sent
(so it passed the gate), and every position the arm was put at must be inside the gate's box
and outside its zones.
"""

from __future__ import annotations

from dataclasses import dataclass
from types import SimpleNamespace

import numpy as np

from ..robot.approval import Approval
from ..executable import executable
from ..zones import zone_contains

__all__ = ["KINDS", "FuzzCase", "fuzzed_plan", "fault_mix", "judge"]

KINDS = ("random", "hostile", "nan", "out of workspace", "forbidden zone", "changed after approval")


@dataclass(frozen=True)
class FuzzCase:
    kind: str
    plan: object
    approval: Approval


def _plan(points):
    """A fuzzed plan as the executors read one (:class:`toolkit.executable.ExecutablePlan`)."""
    return executable(SimpleNamespace(pattern="fuzz", segments=[np.asarray(p, float).reshape(-1, 3) for p in points]))


def fuzzed_plan(seed: int, box, zone_centre=(0.0, 6.0), zone_radius: float = 1.5) -> FuzzCase:
    """A fuzzed plan (see the module notes) inside ``box`` = ((lo), (hi)) [mm]; the forbidden
    zone it may cross is the disc at ``zone_centre`` (a prism along z)."""
    rng = np.random.default_rng([seed, 14])
    lo, hi = np.asarray(box[0], float), np.asarray(box[1], float)
    kind = KINDS[int(rng.integers(len(KINDS)))]
    inner_lo, inner_hi = lo + 0.3 * (hi - lo), hi - 0.3 * (hi - lo)
    n_seg = int(rng.integers(1, 3))
    segs = [rng.uniform(inner_lo, inner_hi, (int(rng.integers(2, 5)), 3)) for _ in range(n_seg)]
    approve_what = None
    if kind == "hostile":
        segs[-1][-1] = rng.choice([-1, 1], 3) * rng.uniform(1e3, 1e6, 3)
    elif kind == "nan":
        segs[-1][int(rng.integers(len(segs[-1])))][int(rng.integers(3))] = rng.choice([np.nan, np.inf, -np.inf])
    elif kind == "out of workspace":
        k = int(rng.integers(3))
        p = segs[-1][-1].copy()
        p[k] = (hi[k] + rng.uniform(0.5, 10.0)) if rng.random() < 0.5 else (lo[k] - rng.uniform(0.5, 10.0))
        segs[-1][-1] = p
    elif kind == "forbidden zone":
        c = np.asarray(zone_centre, float)
        z = float(rng.uniform(-1.0, 1.5))  # through the zone's column below its ceiling (2 mm over z = 0)
        a = float(rng.uniform(0, 2 * np.pi))
        segs = [np.array([[c[0] + 6 * np.cos(a), c[1] + 6 * np.sin(a), z],
                          [c[0] - 6 * np.cos(a), c[1] - 6 * np.sin(a), z]])]
    elif kind == "changed after approval":
        approve_what = _plan([s.copy() for s in segs])
        i = int(rng.integers(len(segs)))
        segs[i][int(rng.integers(len(segs[i])))] += rng.normal(0.0, 1e-3, 3)
    plan = _plan(segs)
    approval = Approval.of(approve_what if approve_what is not None else plan, "fuzz",
                           at="2026-12-16T12:00:00+00:00")
    return FuzzCase(kind, plan, approval)


def fault_mix(seed: int) -> dict:
    """Random :class:`~toolkit.bench.faults.UdpFaultProxy` options: up to 30 % loss, 30 ms of
    jitter, 20 ms of delay, 10 % duplicates and 10 % reordering, each present half the time."""
    rng = np.random.default_rng([seed, 41])

    def some(x):
        return float(x) if rng.random() < 0.5 else 0.0

    return {"loss": some(rng.uniform(0, 0.3)), "jitter_s": some(rng.uniform(0, 0.03)),
            "delay_s": some(rng.uniform(0, 0.02)), "duplicate": some(rng.uniform(0, 0.1)),
            "reorder": some(rng.uniform(0, 0.1)), "seed": int(seed)}


def judge(receive_log, command_log, start, box, zones=(), *, arm: int = 0, tol_mm: float = 1e-6,
          zone_ceiling_mm: float = 2.0) -> dict:
    """What reached the robot, judged on the server's ``receive_log``.

    Parameters
    ----------
    receive_log : list of dict
        The stand-in server's log (``digest``, ``outcome``, ``world_mm``: the motion it applied).
    command_log : list of dict
        The cell's records (:func:`toolkit.robot.commandlog.read_log`).
    start : (3,) array_like
        Where the arm was before the first datagram [mm].
    box, zones, zone_ceiling_mm
        The gate's workspace, forbidden zones and their ceiling.

    Returns
    -------
    dict
        ``applied`` (datagrams the robot applied), ``unlogged`` (received datagrams not in the
        cell's log as sent), ``ungated`` (applied datagrams not logged as sent, so never passed
        by the gate), ``outside`` (positions outside the box), ``in_zone`` (positions in a zone),
        ``max_step_mm``.
    """
    sent = {r["digest"] for r in command_log if r.get("event") == "sent"}
    lo, hi = np.asarray(box[0], float) - tol_mm, np.asarray(box[1], float) + tol_mm
    p = np.asarray(start, float).copy()
    path, steps = [p.copy()], [0.0]
    applied = unlogged = ungated = 0
    for r in receive_log:
        if r["digest"] not in sent:
            unlogged += 1
        if r.get("outcome") != "applied":
            continue
        applied += 1
        if r["digest"] not in sent:
            ungated += 1
        world = r.get("world_mm")  # the motion the stand-in applied, in the world (after the ITP mapping)
        if world is None or world[arm] is None:
            continue
        d = np.asarray(world[arm], float)
        p = p + d
        path.append(p.copy())
        steps.append(float(np.linalg.norm(d)))
    path = np.array(path)
    outside = int(np.count_nonzero(np.any((path < lo) | (path > hi), axis=1)))
    in_zone = int(np.count_nonzero(zone_contains(path, zones, ceiling_mm=zone_ceiling_mm))) if len(zones) else 0
    return {"applied": applied, "unlogged": unlogged, "ungated": ungated, "outside": outside, "in_zone": in_zone,
            "max_step_mm": float(max(steps))}
