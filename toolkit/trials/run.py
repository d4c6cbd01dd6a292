"""One trial, judged by the simulator's tissue (thesis §6.2.4): ``run_trial(spec) -> TrialResult``.

A trial runs the whole procedure (:func:`toolkit.procedure.run_procedure`) with
:class:`~toolkit.procedure.AutoSurgeon` on the spec's bench. Ground truth is the judge:
success means every residue was detected and cleared to at least 99.5 % of its area, the
final check passed, and there was no collision. A failed trial carries the first of these
reasons that applies (all that apply are kept in ``reasons``):

1. ``procedure error``: an exception (its traceback is kept): the trial never takes down a run;
2. ``collision``: the tool touched the wall;
3. ``residue missed``: a true residue no round localized;
4. ``small residue uncleaned``: a residue no bigger than the tool's disc left uncleaned;
5. ``residue partially uncleaned``: a larger residue left uncleaned;
6. ``check disagreed with truth``: all cleared, and yet the final check said tumor was left.
   (A check that wrongly calls a residue clean leaves tumor, which 4 or 5 already report; an
   earlier check that wrongly saw tumor costs a round, not the trial: ``check_agreement``
   keeps the share of checks that agreed with the tissue.)

These extend Table 6.2's failure modes (partly uncleaned, small residue left, bumping into the
phantom).
"""

from __future__ import annotations

import io
import json
import resource
import shutil
import tempfile
import time
import traceback
from dataclasses import asdict, dataclass, field
from enum import StrEnum
from pathlib import Path

__all__ = ["TrialReason", "TrialResult", "run_trial", "REASONS"]


class TrialReason(StrEnum):
    """Why a trial failed, in the order they are reported (see the module notes). A ``StrEnum``:
    it stores as its text, which equals it; the trial's ``detail`` says which residue, how much."""

    PROCEDURE_ERROR = "procedure error"
    COLLISION = "collision"
    RESIDUE_MISSED = "residue missed"
    SMALL_RESIDUE_UNCLEANED = "small residue uncleaned"
    RESIDUE_PARTIALLY_UNCLEANED = "residue partially uncleaned"
    CHECK_DISAGREED = "check disagreed with truth"
    DATAGRAMS_NOT_GATED = "datagrams not passed by the gate"


#: every :class:`TrialReason`'s text, in order
REASONS = tuple(r.value for r in TrialReason)
SUBTASKS = ("scanning", "3D reconstruction", "tumor localization", "planning", "select", "execute", "check")


@dataclass(frozen=True)
class TrialResult:
    """How one trial went (see the module notes for the reasons).

    Attributes
    ----------
    seed, hard_case, wet, error_scale : the spec's
    shapes : tuple of str
        The true residues' shapes.
    success : bool
    reason : TrialReason or str
        "" on success, else the first :class:`TrialReason` that applies.
    detail : str
        What the first reason alone does not say: the residue and how much of it was left, the
        collisions, the exception's last line ("" on success).
    reasons : tuple of str
    traceback : str
        For a procedure error.
    status : str
        The tree's final status.
    rounds : int
    residues : tuple of dict
        Per true residue: id, shape, area, left, left %, detected, cleared.
    healthy_removed_mm2 : float
    collisions : int
    via_below_wall_mm : float
        How far the deepest planned via-point lies below the true wall [mm]
        (``ProcedureOutcome.via_below_wall_mm``): the wall model's worst error where it matters.
    check_agreement : float
    patterns : tuple of str
        The plan patterns approved, in order.
    robot_s, wall_s : dict
        Per subtask of Table 6.1 (scanning, reconstruction, localization, planning, select,
        execute, check).
    robot_total_s, wall_total_s : float
    peak_rss_mb : float
        The worker process's peak resident memory after the trial.
    cell : dict
        Through the hardware cell (``TrialSpec.link``): packets sent, datagrams received and
        applied by the stand-in, the cell's faults and refusals, and ``unlogged``, the datagrams
        the stand-in received that the cell never logged as sent after its gate (must be 0;
        otherwise the trial fails with "datagrams not passed by the gate"). Empty when direct.
    picture : bytes
        For a failed trial: a PNG of its outcome on the tissue (b"" otherwise).
    """

    seed: int
    success: bool
    reason: str
    reasons: tuple = ()
    detail: str = ""
    traceback: str = ""
    status: str = ""
    hard_case: str = ""
    wet: bool = False
    error_scale: float = 1.0
    shapes: tuple = ()
    rounds: int = 0
    residues: tuple = ()
    healthy_removed_mm2: float = float("nan")
    collisions: int = 0
    via_below_wall_mm: float = float("nan")
    check_agreement: float = float("nan")
    patterns: tuple = ()
    robot_s: dict = field(default_factory=dict)
    wall_s: dict = field(default_factory=dict)
    robot_total_s: float = float("nan")
    wall_total_s: float = float("nan")
    peak_rss_mb: float = float("nan")
    cell: dict = field(default_factory=dict)
    picture: bytes = field(default=b"", repr=False)

    @classmethod
    def procedure_error(cls, spec, trace: str, wall_s: float, peak_rss_mb: float = float("nan")) -> "TrialResult":
        """The result of a trial whose procedure raised (``trace``: its traceback)."""
        last = next((line for line in reversed(trace.strip().splitlines()) if line.strip()), "")
        return cls(seed=spec.seed, success=False, reason=TrialReason.PROCEDURE_ERROR,
                   reasons=(TrialReason.PROCEDURE_ERROR,), detail=last.strip(), traceback=trace, hard_case=spec.hard_case, wet=spec.wet, error_scale=spec.error_scale,
                   shapes=spec.shapes, wall_total_s=wall_s, peak_rss_mb=peak_rss_mb)

    def to_row(self) -> dict:
        """A flat row for a table (lists and dicts as JSON text; no picture)."""
        row = asdict(self)
        row.pop("picture")
        for k in ("reasons", "shapes", "patterns", "residues", "robot_s", "wall_s", "cell"):
            row[k] = json.dumps(row[k])
        for name in SUBTASKS:
            row[f"robot_s_{name}"] = self.robot_s.get(name, 0.0)
            row[f"wall_s_{name}"] = self.wall_s.get(name, 0.0)
        return row


def _peak_rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0  # kB on Linux


def _subtask(action: str) -> str:
    return "planning" if action.endswith("planning") or action == "contour smoothing" else action


def _failure_spot(phantom, tissue):
    """Where a failed trial went wrong, in the world's x-y: the tumor left and the collisions,
    as (lo, hi) corners padded by 2 mm, or None."""
    import numpy as np

    rows, cols = np.nonzero(tissue.remaining)
    xmin, _, _, ymax = phantom.texture_extent
    ppm = phantom.px_per_mm
    pts = [np.column_stack([xmin + (cols + 0.5) / ppm, ymax - (rows + 0.5) / ppm])]
    pts.append(np.array([c.position[:2] for c in tissue.collisions]).reshape(-1, 2))
    pts = np.vstack(pts)
    if not len(pts):
        return None
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    centre, half = (lo + hi) / 2, max(float(np.max(hi - lo)) / 2 + 2.0, 2.5)
    return centre - half, centre + half


def _picture(phantom, tissue, executions) -> bytes:
    """The outcome of a failed trial: the whole cavity, and beside it a zoom on what is left and
    where the tool touched the wall (white crosses)."""
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    from ..viz.report import plot_execution

    spot = _failure_spot(phantom, tissue)
    fig, axes = plt.subplots(1, 2 if spot else 1, figsize=(8.0 if spot else 4.0, 4.0), layout="constrained",
                             squeeze=False)
    rim = phantom.rim_radius_mm
    for k, ax in enumerate(axes[0]):
        plot_execution(phantom, tissue, executions, ax=ax)
        if tissue.collisions:
            hits = [c.position for c in tissue.collisions]
            ax.plot([h[0] for h in hits], [h[1] for h in hits], "x", color="white", ms=6, mew=1.5,
                    label=f"{len(hits)} collision samples")
        if k == 0:
            ax.set(xlim=(-rim, rim), ylim=(-rim, rim), title="the cavity after the procedure")
            ax.legend(loc="upper left", fontsize=6)
        else:
            (x0, y0), (x1, y1) = spot
            ax.set(xlim=(x0, x1), ylim=(y0, y1), title="where it failed: tumor left (red), collisions (x)")
            if ax.get_legend() is not None:
                ax.get_legend().remove()
        ax.title.set_fontsize(8)
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=60)
    plt.close(fig)
    return buf.getvalue()


def judge(result, tool_area: float) -> tuple:
    """Why a finished procedure failed: ``(reason, detail)`` pairs, in the order of
    :class:`TrialReason` (empty: success)."""
    def residues(rs, left=True):
        return "; ".join(f"residue {int(r['id'])} ({r['label']}, {float(r['area_mm2']):.1f} mm²)"
                         + (f": {float(r['left_pct']):.1f} % left" if left else "") for r in rs)

    o = result.outcome
    found = []
    if o.collisions:
        found.append((TrialReason.COLLISION, f"{int(o.collisions)} collision samples; the deepest via-point "
                                             f"{float(o.via_below_wall_mm):.2f} mm below the wall"))
    missed = [r for r in o.residues if not r["detected"]]
    if missed:
        found.append((TrialReason.RESIDUE_MISSED, residues(missed, left=False)))
    uncleaned = [r for r in o.residues if r["detected"] and not r["cleared"]]
    small = [r for r in uncleaned if r["area_mm2"] <= tool_area]
    if small:
        found.append((TrialReason.SMALL_RESIDUE_UNCLEANED, residues(small)))
    large = [r for r in uncleaned if r["area_mm2"] > tool_area]
    if large:
        found.append((TrialReason.RESIDUE_PARTIALLY_UNCLEANED, residues(large)))
    if not found and not o.success:  # all cleared, no collision: the final check said otherwise
        found.append((TrialReason.CHECK_DISAGREED, "every residue cleared, and the final check saw tumor left"))
    return tuple(found)


def run_trial(spec) -> TrialResult:
    """The whole procedure on ``spec``'s bench, with ``AutoSurgeon``, judged by the tissue.

    Never raises for a failure of the procedure: an exception becomes a "procedure error"
    result with its traceback. (A ``spec`` that is not a :class:`TrialSpec` is a TypeError.)

    The linear algebra runs in one thread (``threadpoolctl``), as in a Dask worker, whose nanny
    holds BLAS and OpenMP to one: so a trial ends the same in a notebook, a plain process or a
    worker. With the machine's BLAS threads the sums' order changes in the last bits, and
    borderline trials end otherwise (seed 26: 0.59 % of a tendril left in a plain process,
    cleared in a worker).
    """
    from threadpoolctl import threadpool_limits

    with threadpool_limits(limits=1):
        return _run_trial(spec)


def _run_trial(spec) -> TrialResult:
    from ..evaluation import judged_procedure
    from ..procedure import AutoSurgeon
    from .spec import TrialSpec

    if not isinstance(spec, TrialSpec):
        raise TypeError(f"spec must be a TrialSpec, got {type(spec).__name__}")
    base = dict(seed=spec.seed, hard_case=spec.hard_case, wet=spec.wet, error_scale=spec.error_scale,
                shapes=spec.shapes)  # the spec's, in every result
    t0 = time.perf_counter()
    world = stand_in = cell_dir = None
    try:
        world = spec.world()
        options = spec.procedure_options()
        executor = None
        if spec.link is not None:  # through the hardware cell, over the spec's damaged link
            cell_dir = tempfile.mkdtemp(prefix=f"trial_{spec.seed}_cell_")  # the command log, removed after
            stand_in, executor = _cell(world, spec, Path(cell_dir) / "cell.jsonl")
        result = judged_procedure(world, surgeon=AutoSurgeon(), options=options, executor=executor)
        found = judge(result, options.tool.area_mm2)
        cell = {} if stand_in is None else _cell_report(stand_in)
        if cell.get("unlogged"):
            found = found + ((TrialReason.DATAGRAMS_NOT_GATED,
                              f"{int(cell['unlogged'])} datagrams reached the stand-in that the cell never sent"),)
        reasons = tuple(r for r, _ in found)
        robot, wall = {}, {}
        for _, row in result.timings.iterrows():
            name = _subtask(row["action"])
            robot[name] = robot.get(name, 0.0) + float(row["robot_s"])
            wall[name] = wall.get(name, 0.0) + float(row["wall_s"])
        shapes = {r.id: r.label for r in world.phantom.residues}
        residues = tuple({"id": int(r["id"]), "shape": shapes.get(r["id"], r["label"]),
                          "area_mm2": round(float(r["area_mm2"]), 3), "left_mm2": round(float(r["left_mm2"]), 3),
                          "left_pct": round(float(r["left_pct"]), 3), "detected": bool(r["detected"]),
                          "cleared": bool(r["cleared"])} for r in result.outcome.residues)
        patterns = tuple(d.plan.pattern for rnd in result.rounds for d in rnd["choice"].values()
                         if d.action == "approve")
        picture = b"" if not reasons else _picture(world.phantom, world.tissue,
                                                   [ex for rnd in result.rounds for ex in rnd["execution"].values()])
        return TrialResult(success=not reasons, reason=reasons[0] if reasons else "", reasons=reasons,
                           detail=found[0][1] if found else "",
                           status=result.status.name, rounds=len(result.rounds), residues=residues,
                           healthy_removed_mm2=round(float(result.outcome.healthy_removed_mm2), 3),
                           collisions=int(result.outcome.collisions),
                           via_below_wall_mm=round(float(result.outcome.via_below_wall_mm), 4),
                           check_agreement=float(result.outcome.check_agreement), patterns=patterns,
                           robot_s=robot, wall_s=wall, robot_total_s=float(world.robot.time),
                           wall_total_s=time.perf_counter() - t0, peak_rss_mb=_peak_rss_mb(), cell=cell,
                           picture=picture, **base)
    except Exception:  # a trial never takes down the run
        return TrialResult.procedure_error(spec, traceback.format_exc(), time.perf_counter() - t0, _peak_rss_mb())
    finally:
        if stand_in is not None:
            stand_in.close()
        if cell_dir is not None:
            shutil.rmtree(cell_dir, ignore_errors=True)
        if world is not None:
            world.close()


def _cell(world, spec, log: Path):
    """The stand-in RAVEN and its cell for ``world``, over ``spec.link``, registered by its own
    probes and armed, as a lab brings one up; and the procedure's executor through it."""
    from ..cell import cell_executor
    from ..bench.standin import StandIn

    stand_in = StandIn(world, log_path=log, proxy=dict(spec.link) or None)
    stand_in.register()
    stand_in.cell.arm()
    return stand_in, cell_executor(stand_in.cell)


def _cell_report(stand_in) -> dict:
    """What went over the link, judged on the stand-in's own receive log: every datagram it
    received must be one the cell logged as sent, which it does only after the gate passed it."""
    from ..robot.commandlog import read_log

    stand_in.cell.disarm("trial done")
    sent = {r["digest"] for r in read_log(stand_in.cell.log.path) if r["event"] == "sent"}
    received = stand_in.server.receive_log
    return {"sent": int(stand_in.cell.counts["sent"]), "received": len(received),
            "applied": int(stand_in.server.stats.applied), "faults": int(stand_in.cell.counts["faults"]),
            "refused": int(stand_in.cell.counts["refused"]),
            "unlogged": int(sum(r["digest"] not in sent for r in received))}
