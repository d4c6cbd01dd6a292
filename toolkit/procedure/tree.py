"""The procedure of thesis Fig. 2.4 on the toolkit's real functions.

The tree::

    (-) ablation procedure                      Recovery (max_retries)
        until no tumor is left                  RepeatUntil, at most max_rounds rounds
            -> treatment round                  Sequence
                () scanning                     worker: the 7x7 raster, tracked SFE poses
                -> model creation
                    () 3D reconstruction        worker: structure from motion + TPS surface
                    () tumor localization
                until every residue is treated  RepeatUntil
                    ? residue to treat
                        [?] none left
                        -> treat next residue
                            () contour smoothing
                            ? plan by area
                                -> small residue
                                    [?] area <= A_t
                                    () small area planning
                                => big residue  Parallel
                                    () zigzag planning
                                    () contour-parallel planning
                                    () mixed planning
                            () select           worker: the Surgeon decides
                            () execute          worker: execute_plan, stereo + SFE
                () check                        worker: fluorescence re-imaging
        -> recovery
            () blackboard cleaning
            () robot initialization             worker: E-stop cleared, to the safe pose

The 13 actions are Fig. 2.4's. Long actions run in a worker (:class:`WorkerAction`), so the
tree keeps ticking at ``options.tick_hz`` and a halt cancels them within a tick.

Blackboard keys (what the thesis keeps there):

``round``
    The round (1-based), set by scanning.
``progress``
    ``{action: (done, total)}`` of the long actions.
``frames``
    The scan's SFE frames, with the tracked poses.
``model``, ``surface``
    The reconstruction (:class:`toolkit.reconstruction.Reconstruction`) and its TPS surface.
``residues``
    The residues localized this round; ``queue`` the ids still to treat; ``residue`` the one
    being treated (contour smoothing sets it, with its smoothed ``outline`` on the guidance
    plane, for views; the planning actions pass the same ``smoothing_mm`` to ``plan_residue``,
    which smooths again inside, so that each pattern's plan is judged on the input contour).
``plans``
    ``{residue id: [Plan, ...]}``, ranked best first by select.
``choice``
    ``{residue id: Decision}``.
``execution``
    ``{residue id: Execution}``.
``check``
    ``{residue id: CheckResult}``; ``tumor_left`` is True when a treated residue is not clean.
``forbidden_zones``
    The zones the surgeon marked (a tuple of :class:`toolkit.zones.ForbiddenZone`); they hold
    for the rest of the procedure (recovery keeps them): planning, execution and the check
    honour them.
``halted``
    The reason, when the surgeon halted.
``history``
    One dict per round: its residues, plans, choices, executions and checks (recovery keeps it);
    a round that failed before its check has ``aborted`` (why) and no checks.
``timings``
    One dict per action run: ``round``, ``action``, ``wall_s``, ``robot_s`` (Table 6.1).
"""

from __future__ import annotations

import functools
import time
from dataclasses import dataclass, field, replace

import numpy as np

from .._validate import as_int
from ..tool import DEFAULT_TOOL, Tool, as_tool
from ..bt import Action, BehaviorTree, Blackboard, Condition, Parallel, Recovery, RepeatUntil, Selector, Sequence
from .check import check_residue
from .surgeon import AutoSurgeon, Decision, Surgeon
from .worker import WorkerAction

__all__ = ["ProcedureOptions", "Instruments", "procedure_tree", "ACTIONS", "KEYS"]

#: the 13 actions of Fig. 2.4, in the order the tree lists them. Fig. 2.4 calls the third
#: pattern's node "spiral planning"; chapter 3 (Algorithm 5) and this package call the pattern
#: "mixed", so its node is "mixed planning"
ACTIONS = ("scanning", "3D reconstruction", "tumor localization", "contour smoothing", "small area planning",
           "zigzag planning", "contour-parallel planning", "mixed planning", "select", "execute", "check",
           "blackboard cleaning", "robot initialization")


#: the blackboard keys each action reads and writes besides its timing (every action appends to
#: ``timings``, reading ``round``; scanning, execute and check also report ``progress``). The
#: tree checks them when it is built, and an action that touches another key fails, naming it.
#: Deleting a key counts as writing it. select's reads are what the surgeon may look at.
KEYS = {
    "scanning": (("round",), ("round", "frames", "residues", "queue", "residue", "plans", "choice", "execution",
                              "check", "tumor_left")),
    "3D reconstruction": (("frames",), ("model", "surface")),
    "tumor localization": (("frames", "model", "surface", "history"), ("surface", "wall_points", "residues", "queue",
                                                                       "plans", "choice", "execution")),
    "contour smoothing": (("queue", "residues", "plans"), ("queue", "residue", "outline", "plans")),
    "planning": (("residue", "plans", "model", "surface", "wall_points", "forbidden_zones"), ("plans",)),
    "select": (("residue", "plans", "choice", "round", "forbidden_zones", "model", "surface", "wall_points",
                "frames"), ("plans", "choice", "forbidden_zones", "halted")),
    "execute": (("residue", "choice", "execution", "forbidden_zones"), ("execution", "aborted")),
    "check": (("residues", "choice", "plans", "execution", "round", "forbidden_zones", "history"),
              ("check", "tumor_left", "history")),
    "blackboard cleaning": (("round", "history", "residues", "plans", "choice", "execution", "aborted", "halted"),
                            ("history", "frames", "model", "surface", "residues", "queue", "residue", "outline",
                             "plans", "choice", "execution", "check", "tumor_left", "progress", "aborted")),
    "robot initialization": ((), ()),
}
_TIMED = (("round",), ("timings",))
_REPORTS = ("scanning", "execute", "check")


def _keys(name: str) -> dict:
    """``reads=`` and ``writes=`` of the action ``name`` (planning actions share one entry)."""
    reads, writes = KEYS["planning" if name.endswith("planning") else name]
    writes = writes + _TIMED[1] + (("progress",) if name in _REPORTS else ())
    return {"reads": reads + _TIMED[0] + ("timings",), "writes": writes}


@dataclass(frozen=True)
class ProcedureOptions:
    """The procedure's settings.

    Attributes
    ----------
    max_rounds : int
        Treatment rounds at most (scan, plan, execute, check).
    max_retries : int
        Recoveries at most (the Recovery node's C).
    tick_hz : float or None
        Tick rate of the tree (None: as fast as it goes).
    scan_n, scan_spacing_mm, scan_height_mm : int, float, float
        The raster (Table 6.1: 7x7 at 4 mm, 5 mm above the rim).
    tool : Tool
        The ablation tool (:class:`toolkit.tool.Tool`: its disc, zone margin and spot
        tolerance), configured once: the planner makes the plans for it, the plans carry it to
        the executor (and the cell's gate), and the check looks that far around a residue.
        Residues up to its area (the thesis' A_t) are small. ``planner`` may still override
        ``tool_area`` or ``zone_margin_mm``; the plans then carry the tool so changed.
    margin_mm : float
        The plans cover each residue grown by this much (``plan_residue(margin_mm=...)``): room
        for the following error at the edge, where the move-check-correct threshold (``tol_mm``)
        lets the tip be a few tenths of a millimetre off. 0.3 mm: in 100 trials without it,
        the tumor left was slivers at the edge, 0.2-0.3 mm beyond the true tool disc.
    planner : dict
        More options for :func:`toolkit.planning.plan_residue`.
    tol_mm, speed_mm_s, correct_with_sfe : float, float, bool
        For :func:`toolkit.control.execute_plan`.
    follow_tissue : bool
        Each SFE look frame measures how far the tissue has moved since the scan, from the
        tumor's edge against the plan's outline, and the rest of the plan follows it
        (``execute_plan(follow_tissue=...)``); the round's next residue starts from the shift
        the last one left (``tissue_shift_mm``), since the tissue drifts as a whole. False: the
        thesis' per-via-point correction alone, which pulls a via-point in but never out, so a
        tumor that drifted outwards keeps a sliver at its edge (8 of the 9 failures in seeds
        100-277 of the 1000-trial run).
    open_loop : bool
        Execute as the robot believes, with no stereo or SFE feedback
        (:func:`toolkit.control.execute_open_loop`): the ablation that shows what the feedback
        is worth.
    segmentation : {"local", "thesis", "adaptive"}
        The ``method`` of :func:`toolkit.imaging.segment_fluorescence` for the check and the SFE
        correction. ``"thesis"`` is the thesis' own routine (§4.2), with no glare masking,
        background fit or T/B floor: the ablation that shows what those steps are worth.
        ``"adaptive"`` (default) takes its thresholds from each frame (issue 31): on 89 trials
        it succeeded in 89 against ``"local"``'s 86, whose three failures were edge slivers its
        check called clean, at the cost of 8 extra rounds (docs/imaging.md).
    segmentation_options : dict or path, optional
        More :func:`toolkit.imaging.segment_fluorescence` options, or the tuner's JSON file of
        them (:mod:`toolkit.imaging.options`), checked here; a ``method`` in it gives way to
        ``segmentation`` when that is not the default.
    clean_area_mm2 : float
        The check calls a residue clean when less tumor than this is seen where it was.
    max_replans : int
        Re-plans the surgeon may ask for per residue.
    surface_trend : {"quadratic", None}
        The wall model's trend (``fit_surface(trend=...)``): "quadratic" follows the dome across
        holes in the point cloud; None is the thesis' spline alone.
    surface_margin_mm : float
        How far the wall model reaches past the point cloud's bounding box
        (``fit_surface(margin_mm=...)``) [mm]. The stereo cloud ends where the outermost scan
        frames lose their partner, but each of them still sees about half its footprint beyond
        (2-3 mm on the wall): a residue there is seen but, without a model under it, cannot be
        localized. 2.5 mm: with 1 mm, a 1.0 mm² and a 1.9 mm² spot at the cloud's south edge
        (trials 405 and 214 of the 1000-trial run) were never found. There the wall is the
        model's extrapolation (the trend), and the planner's clearance for poor support applies.
    pose_sigma_mm, pose_sigma_deg : float
        How far the scan's tracked poses may be from the truth: the weight of their priors in
        the reconstruction's bundle adjustment (``reconstruct(prior_sigma_mm=...,
        prior_sigma_deg=...)``). Over 882 frames of 18 trial scans, the tracked camera centres
        were 0.09 mm from the truth in the median and 0.37 mm at worst, their orientations 0.20
        and 0.64 degrees (``benchmarks/reconstruction.py --only priors``). With ``reconstruct``'s defaults for a kinematic belief (1 mm, 1
        degree), the adjustment dragged 11 of trial 380's 49 cameras 1.1-3.1 mm over a
        feature-sparse patch, the wall came out 2.6 mm high at the residue, and the residue was
        localized 1.5 mm off and left (a failure of the 1000-trial run). Those cameras had
        started from PnP registrations 9 mm off, which ``reconstruct`` now refuses beyond three
        of these sigmas (``registration_sigmas``); the weight still matters: at 1 mm and 1
        degree a camera of trial 535's first scan ends 2.1 mm off, at these 0.30 mm.
    tumor_heights : bool
        Where the surface's support under a residue exceeds 1 mm (a feature-sparse patch:
        fewer than ten reconstructed points within 1 mm), take the wall's height there from the consistency of the scan frames' tumor
        masks (:func:`toolkit.reconstruction.tumor_heights`), refit the surface with it and
        localize again. Only heights above the model are taken (``TumorHeights.raising``): the
        spline sags in a hole of the cloud, and the heights below it were the masks' failures
        (trials 238 and 662). False: the surface model's guess, as the thesis had it.
    safe_position : (3,) tuple
        Where robot initialization brings the tool [mm].
    """

    max_rounds: int = 3
    max_retries: int = 2
    tick_hz: float | None = 10.0
    scan_n: int = 7
    scan_spacing_mm: float = 4.0
    scan_height_mm: float = 5.0
    tool: Tool = DEFAULT_TOOL
    margin_mm: float = 0.3
    planner: dict = field(default_factory=dict)
    tol_mm: float = 0.5
    speed_mm_s: float = 2.0
    correct_with_sfe: bool = True
    follow_tissue: bool = True
    open_loop: bool = False
    segmentation: str = "adaptive"
    segmentation_options: dict | str | None = None
    clean_area_mm2: float = 0.1
    max_replans: int = 2
    surface_trend: str | None = "quadratic"
    surface_margin_mm: float = 2.5
    pose_sigma_mm: float = 0.3
    pose_sigma_deg: float = 0.5
    tumor_heights: bool = True
    safe_position: tuple = (0.0, 0.0, 8.0)

    def __post_init__(self):
        for name in ("max_rounds", "scan_n"):
            v = getattr(self, name)
            as_int(v, f"options.{name}", min=1)
        for name in ("max_retries", "max_replans"):
            v = getattr(self, name)
            as_int(v, f"options.{name}", min=0)
        as_tool(self.tool, "options.tool")
        for name in ("scan_spacing_mm", "tol_mm", "speed_mm_s", "clean_area_mm2", "pose_sigma_mm", "pose_sigma_deg"):
            v = getattr(self, name)
            if not isinstance(v, (int, float)) or isinstance(v, bool) or not np.isfinite(v) or v <= 0:
                raise ValueError(f"options.{name} must be a positive number, got {v!r}")
        if self.tick_hz is not None and (not isinstance(self.tick_hz, (int, float)) or self.tick_hz <= 0):
            raise ValueError(f"options.tick_hz must be a positive number or None, got {self.tick_hz!r}")
        for name in ("margin_mm", "surface_margin_mm"):
            v = getattr(self, name)
            if not isinstance(v, (int, float)) or isinstance(v, bool) or not np.isfinite(v) or v < 0:
                raise ValueError(f"options.{name} must be a number >= 0, got {v!r}")
        if self.surface_trend not in ("quadratic", None):
            raise ValueError(f"options.surface_trend must be 'quadratic' or None, got {self.surface_trend!r}")
        from ..imaging.segmentation import METHODS

        if self.segmentation not in METHODS:
            raise ValueError(f"options.segmentation must be one of {METHODS}, got {self.segmentation!r}")
        if self.segmentation_options is not None:
            from ..imaging.options import segmentation_options

            try:
                loaded = segmentation_options(self.segmentation_options)
            except (OSError, ValueError) as exc:
                raise ValueError(f"options.segmentation_options: {exc}") from None
            object.__setattr__(self, "segmentation_options", loaded)
        if not isinstance(self.planner, dict):
            raise TypeError(f"options.planner must be a dict of plan_residue options, got {type(self.planner).__name__}")


@dataclass
class Instruments:
    """What the procedure needs besides the robot: the SFE and the stereo tracker.

    ``sfe`` has ``capture(fluorescence=False) -> Frame`` (the simulated ``World`` has it, and a
    real SFE's driver would); ``tracker`` is a calibrated :class:`toolkit.control.StereoTracker`.
    ``executor``, when given, executes each approved plan instead of
    :func:`toolkit.control.execute_plan`: ``executor(plan, approval, tracker=..., sfe=..., **options)
    -> Execution``, for example the hardware cell's (:func:`toolkit.cell.cell_executor`).
    """

    sfe: object
    tracker: object
    executor: object = None

    @classmethod
    def from_world(cls, world) -> "Instruments":
        """The simulated bench's SFE and its calibrated webcams (``world.stereo_tracker()``)."""
        return cls(world, world.stereo_tracker())


def _wall(bb, residue) -> np.ndarray:
    """The surface points the planner lifts a residue's via-points onto: the residue's own (on the
    surface model), the reconstructed cloud, and the wall measured from the tumor masks, which
    replaces the cloud's points where it was measured (as in the surface model's refit: on
    trial 80 an island of nine cloud points 1.6 mm below the wall)."""
    from ..reconstruction.heights import cloud_beside

    wall = np.asarray(bb.get("wall_points", np.zeros((0, 3))), float).reshape(-1, 3)
    parts = [residue.interior, cloud_beside(bb["model"].points, wall), wall]
    return np.vstack([np.asarray(p, float).reshape(-1, 3) for p in parts])


def _tissue_shift(executions) -> tuple | None:
    """Where this round's last execution left the tissue's shift from the round's map [mm], or
    None before the first. The tissue drifts as a whole between the scan and the ablation: the
    next residue starts from the shift the last one measured, and its own looks refine it (trial
    411's spot, too faint in the look frames for its edge to be fitted, was treated 1.1 mm from
    where the tissue had taken it, and its disc left a crescent)."""
    shifts = [ex.tissue_shift_mm for ex in executions.values() if getattr(ex, "tissue_shift_mm", None) is not None]
    return tuple(shifts[-1]) if shifts else None


def _left_unseen(history, residues, surface, cloud, clean_area_mm2: float, trend,
                 margin_mm: float = ProcedureOptions.surface_margin_mm) -> list:
    """The tumor the last round's check saw and this round's scan did not localize, as residues.

    The check looks at each treated residue in fluorescence, from close by; the scan sees the
    whole cavity in visible light, from farther. A sliver the check saw can be below what the
    scan's localization keeps, or beyond the new model's edge near the rim (trial 389 of the
    1000-trial run: the check saw 8 % of a dot left, the next scan found nothing, and the
    procedure ended with the tumor there). Each such check's tumor is localized from its own
    frame onto this round's surface, or, where that surface does not reach, onto one fitted to
    this round's cloud and the treated residue's own points. What lies within 2 mm of a residue
    the scan found is that residue; what is smaller than four times the check's own threshold is
    a speck of the size its false readings have (on trial 60, 0.14-0.21 mm² where the tissue was
    clean); the rest is treated as well, under new ids."""
    from types import SimpleNamespace

    from scipy.spatial import cKDTree

    from ..reconstruction import fit_surface, localize_residues

    if not history or not history[-1].get("check"):
        return []
    found = [np.asarray(r.interior, float).reshape(-1, 3) for r in residues]
    near = cKDTree(np.vstack(found)) if found and sum(len(f) for f in found) else None
    treated = {r.id: r for r in history[-1].get("residues", [])}
    out, next_id = [], max([r.id for r in residues], default=0) + 1
    for rid, c in history[-1]["check"].items():
        if c.clean or c.frame is None:
            continue
        seen = SimpleNamespace(mask=np.asarray(c.mask, bool) & np.asarray(c.region, bool))
        located = localize_residues([c.frame], [seen], surface, min_share=0.0)
        if not located and rid in treated:  # beyond this round's model: the wall the residue itself was on
            points = np.vstack([np.asarray(cloud, float).reshape(-1, 3),
                                np.asarray(treated[rid].interior, float).reshape(-1, 3)])
            located = localize_residues([c.frame], [seen], fit_surface(points, smoothing=1.0, trend=trend,
                                                                       margin_mm=margin_mm), min_share=0.0)
        for r in located:
            if r.area_mm2 < 4.0 * clean_area_mm2:
                continue  # a speck of what the check calls tumor: its false readings are of this size (trial 60)
            if near is not None and np.any(near.query(np.asarray(r.interior, float), distance_upper_bound=2.0)[0] <= 2.0):
                continue  # the scan found it (the tissue may have drifted since the check): its residue is treated
            out.append(replace(r, id=next_id, label="seen by the check"))
            next_id += 1
    return out


def _enters(plan, zones) -> bool:
    """A via-point of ``plan`` within its tool radius of a zone."""
    from ..zones import too_close

    return any(bad.any() for bad in too_close(plan.segments, zones, plan.tool_radius))


def _clock(robot) -> float:
    return float(robot.time)  # the robot's clock (Robot.time): simulated on the bench, the wall's on hardware


class _Steps:
    """The action bodies, sharing the robot, its instruments, the surgeon and the options."""

    def __init__(self, robot, instruments: Instruments, surgeon: Surgeon, options: ProcedureOptions):
        self.robot, self.instruments, self.surgeon, self.options = robot, instruments, surgeon, options
        from ..imaging import segment_fluorescence

        self._segment = functools.partial(segment_fluorescence, method=options.segmentation,
                                          options=options.segmentation_options)

    # -------------------------------------------------------------- bookkeeping

    def timed(self, name, fn):
        """``fn(bb, ...)`` with its wall and robot time appended to ``bb['timings']``."""
        def run(bb, *args):
            w0, r0 = time.perf_counter(), _clock(self.robot)
            try:
                return fn(bb, *args)
            finally:
                bb["timings"] = bb.get("timings", []) + [{"round": bb.get("round", 0), "action": name,
                                                          "wall_s": time.perf_counter() - w0,
                                                          "robot_s": _clock(self.robot) - r0}]
        return run

    @staticmethod
    def _progress(bb, name):
        def report(done, total):
            bb["progress"] = {**bb.get("progress", {}), name: (done, total)}
        return report

    # -------------------------------------------------------------- the treatment round

    def scanning(self, bb, cancel) -> bool:
        from ..control import raster_scan

        bb["round"] = bb.get("round", 0) + 1
        for key in ("residues", "queue", "residue", "plans", "choice", "execution", "check", "tumor_left"):
            if key in bb:
                del bb[key]
        o = self.options
        frames = raster_scan(self.robot, self.instruments.sfe, n=o.scan_n, spacing_mm=o.scan_spacing_mm,
                             height_mm=o.scan_height_mm, tracker=self.instruments.tracker, should_stop=cancel.is_set,
                             progress=self._progress(bb, "scanning"))
        if cancel.is_set():
            return False
        bb["frames"] = frames
        return True

    def reconstruction(self, bb, cancel) -> bool:
        from ..reconstruction import fit_surface, reconstruct

        rec = reconstruct(bb["frames"], prior_sigma_mm=self.options.pose_sigma_mm,
                          prior_sigma_deg=self.options.pose_sigma_deg)
        if cancel.is_set():
            return False
        bb["model"] = rec
        bb["surface"] = fit_surface(rec.points, smoothing=1.0, trend=self.options.surface_trend,
                                    margin_mm=self.options.surface_margin_mm)
        return True

    def localization(self, bb) -> bool:
        from ..imaging import segment_color
        from ..reconstruction import localize_residues
        from .._threads import in_threads

        frames, rec = bb["frames"], bb["model"]
        segs = in_threads(lambda f: segment_color(f.image), frames)  # in order: the loop's masks
        frames = rec.refined_frames(frames)
        residues = localize_residues(frames, segs, bb["surface"])
        bb["wall_points"] = np.zeros((0, 3))
        if self.options.tumor_heights and residues:
            from ..reconstruction import poorly_supported, tumor_heights, wall_with_heights

            where = poorly_supported(residues, bb["surface"])
            found = tumor_heights(frames, segs, bb["surface"], where).raising() if len(where) else None
            if found is not None and found.decided.any():
                # the wall where the cloud has no points, measured: the model takes it in, and the
                # residues go back onto the surface it makes (their outline too moves with the height)
                bb["surface"], bb["wall_points"] = wall_with_heights(rec.points, found, bb["surface"],
                                                                     trend=self.options.surface_trend,
                                                                     margin_mm=self.options.surface_margin_mm)
                residues = localize_residues(frames, segs, bb["surface"])
        residues = residues + _left_unseen(bb.get("history", []), residues, bb["surface"], rec.points,
                                           self.options.clean_area_mm2, self.options.surface_trend,
                                           self.options.surface_margin_mm)
        bb["residues"] = residues
        bb["queue"] = [r.id for r in residues]
        for key in ("plans", "choice", "execution"):
            bb[key] = {}
        return True

    def smoothing(self, bb) -> bool:
        """Take the next residue from the queue, and its smoothed outline on the guidance plane."""
        from ..planning.outline import read_outline, smooth_outline

        queue = list(bb["queue"])
        rid = queue.pop(0)
        bb["queue"] = queue
        residue = next(r for r in bb["residues"] if r.id == rid)
        bb["residue"] = residue
        plane = residue.guidance_plane
        region = read_outline(plane.plane_from_world(residue.contour), ordered=None)
        smoothed = smooth_outline(region, float(self.options.planner.get("smoothing_mm", 0.5)))
        bb["outline"] = smoothed
        bb["plans"] = {**bb["plans"], rid: []}
        return True

    @functools.cached_property
    def tool(self) -> Tool:
        """The procedure's tool, with the planner options' ``tool_area`` and ``zone_margin_mm`` if
        they give one (the plans carry it on to the executor)."""
        planner = self.options.planner
        return self.options.tool.with_options(tool_area=planner.get("tool_area"),
                                              zone_margin_mm=planner.get("zone_margin_mm"))

    def _planner_options(self, bb, extra=None) -> dict:
        """The options of :func:`toolkit.planning.plan_residue`: the procedure's, the planner's,
        the surgeon's (``extra``), and the zones marked so far."""
        planner = {k: v for k, v in self.options.planner.items() if k not in ("tool_area", "zone_margin_mm")}
        return {"tool": self.tool, "margin_mm": self.options.margin_mm, "wall": bb.get("surface"),
                **planner, **(extra or {}), "forbidden_zones": bb.get("forbidden_zones", ())}

    def plan(self, pattern):
        def run(bb) -> bool:
            from ..planning import plan_residue

            residue = bb["residue"]
            surface = _wall(bb, residue)
            options = self._planner_options(bb)
            plans = plan_residue(residue.contour, surface, patterns=[pattern], **options)
            bb["plans"] = {**bb["plans"], residue.id: bb["plans"].get(residue.id, []) + plans}
            return bool(plans) or bool(options["forbidden_zones"])  # none: the zones cover the residue
        return run

    def small(self, bb) -> bool:
        return bb["residue"].area_mm2 <= self.tool.area_mm2

    def select(self, bb, cancel) -> bool:
        """Ask the surgeon (in a worker: a person may take minutes, and the tree keeps ticking;
        a halt sets ``cancel``, which ``context['cancel']`` hands to the surgeon)."""
        from ..planning import plan_residue, rank_plans

        residue = bb["residue"]
        plans, seen = [], set()
        for p in bb["plans"].get(residue.id, []):  # one of each, as plan_residue merges them
            key = b"".join(np.round(np.asarray(g, float), 6).tobytes() for g in p.segments)
            if key not in seen:
                seen.add(key)
                plans.append(p)
        plans = rank_plans(plans, healthy_weight_s_per_mm2=self.options.planner.get("healthy_weight_s_per_mm2"))
        for attempt in range(self.options.max_replans + 1):
            bb["plans"] = {**bb["plans"], residue.id: plans}
            decision = self.surgeon.choose(residue, plans, {"round": bb.get("round", 1), "attempt": attempt,
                                                           "blackboard": bb, "cancel": cancel})
            if cancel.is_set():
                return False
            if not isinstance(decision, Decision):
                raise TypeError(f"surgeon.choose must return a Decision, got {type(decision).__name__}")
            new_zones = tuple(z for z in decision.forbidden_zones if z not in bb.get("forbidden_zones", ()))
            if new_zones:
                bb["forbidden_zones"] = tuple(bb.get("forbidden_zones", ())) + new_zones
            if decision.action == "approve" and bb.get("forbidden_zones") and \
                    _enters(decision.plan, bb["forbidden_zones"]):
                decision = Decision.replan("the approved plan enters a forbidden zone")
            if decision.action != "replan":
                break
            surface = _wall(bb, residue)
            plans = plan_residue(residue.contour, surface, **self._planner_options(bb, decision.options))
        else:
            decision = Decision.skip(f"still no plan after {self.options.max_replans} re-plans")
        bb["choice"] = {**bb["choice"], residue.id: decision}
        if decision.action == "halt":
            bb["halted"] = decision.reason or "halted by the surgeon"
            return False
        return True

    def execute(self, bb, cancel) -> bool:
        from ..control import execute_plan

        residue = bb["residue"]
        decision = bb["choice"][residue.id]
        if decision.action != "approve":
            return True  # skipped: nothing to execute
        plan = decision.plan
        total = sum(len(s) for s in plan.segments)
        report = self._progress(bb, "execute")
        truth = getattr(self.robot, "true_tip_pose", None)  # the simulator's, for the log only
        kwargs = dict(sfe=self.instruments.sfe if self.options.correct_with_sfe else None, tol_mm=self.options.tol_mm,
                      follow_tissue=self.options.follow_tissue,
                      speed_mm_s=self.options.speed_mm_s, cancel=cancel, forbidden_zones=bb.get("forbidden_zones", ()),
                      truth=None if truth is None else (lambda: truth()[:3, 3]),
                      segment_fluorescence=self._segment, tissue_shift_mm=_tissue_shift(bb["execution"]),
                      on_via_point=lambda vp: report(vp.index + 1 + sum(len(s) for s in plan.segments[:vp.segment]),
                                                     total))
        if self.options.open_loop:
            from ..control import execute_open_loop

            ex = execute_open_loop(self.robot, plan, speed_mm_s=self.options.speed_mm_s, truth=kwargs["truth"])
        elif self.instruments.executor is not None:  # e.g. the hardware cell: it checks the approval
            ex = self.instruments.executor(plan, decision.approval, tracker=self.instruments.tracker, **kwargs)
        else:
            ex = execute_plan(self.robot, self.instruments.tracker, plan, correct_with_sfe=self.options.correct_with_sfe,
                              **kwargs)
        bb["execution"] = {**bb["execution"], residue.id: ex}
        if not ex.completed:
            bb["aborted"] = f"the execution of residue {residue.id} stopped: {ex.why}"
        return ex.completed

    def check(self, bb, cancel) -> bool:
        treated = [r for r in bb.get("residues", []) if bb["choice"].get(r.id) is not None
                   and bb["choice"][r.id].action == "approve"]
        results = {}
        for k, residue in enumerate(treated):
            if cancel.is_set():
                return False
            results[residue.id] = check_residue(self.robot, self.instruments.sfe, self.instruments.tracker, residue,
                                                tool=getattr(bb["choice"][residue.id].plan, "tool", None) or self.tool,
                                                height_mm=self.options.scan_height_mm,
                                                clean_area_mm2=self.options.clean_area_mm2, tol_mm=self.options.tol_mm,
                                                forbidden_zones=bb.get("forbidden_zones", ()),
                                                segment=self._segment)
            self._progress(bb, "check")(k + 1, len(treated))
        bb["check"] = results
        bb["tumor_left"] = any(not c.clean for c in results.values())
        bb["history"] = bb.get("history", []) + [{
            "round": bb.get("round", 1), "residues": list(bb.get("residues", [])), "plans": dict(bb["plans"]),
            "choice": dict(bb["choice"]), "execution": dict(bb["execution"]), "check": results}]
        return True

    # -------------------------------------------------------------- recovery

    def clean(self, bb) -> bool:
        """Clear what the failed run produced (the thesis: the plans; here everything of the round).
        Nothing is lost: the aborted round goes into ``history`` first, with its residues, plans,
        choices and executions, no check, and ``aborted``, the reason. A halt is not a failure to
        recover from: the recovery fails, and the procedure ends."""
        recorded = {h.get("round") for h in bb.get("history", [])}
        if bb.get("round") is not None and bb["round"] not in recorded:
            bb["history"] = bb.get("history", []) + [{
                "round": bb["round"], "residues": list(bb.get("residues", [])), "plans": dict(bb.get("plans", {})),
                "choice": dict(bb.get("choice", {})), "execution": dict(bb.get("execution", {})), "check": {},
                "aborted": bb.get("aborted") or bb.get("halted") or "an action of the round failed"}]
        for key in ("frames", "model", "surface", "residues", "queue", "residue", "outline", "plans", "choice",
                    "execution", "check", "tumor_left", "progress", "aborted"):
            if key in bb:
                del bb[key]
        return "halted" not in bb

    def initialise_robot(self, bb, cancel) -> bool:
        """Clear an E-stop (runlevel back to pedal up) and bring the tool to the safe position."""
        robot = self.robot
        set_runlevel = getattr(robot, "set_runlevel", None)
        if set_runlevel is not None and getattr(robot, "runlevel", 2) == 0:
            set_runlevel(2)
        robot.move_to(np.asarray(self.options.safe_position, float))
        return not cancel.is_set()


def procedure_tree(robot, sensors, surgeon=None, *, options=None) -> BehaviorTree:
    """The procedure of Fig. 2.4 as a :class:`BehaviorTree` (see the module notes for its shape
    and its blackboard keys).

    Parameters
    ----------
    robot : toolkit.robot.Robot
    sensors : Instruments
        The SFE and the stereo tracker (``Instruments.from_world(world)`` in the simulator).
    surgeon : Surgeon, optional
        Decides at select; default ``AutoSurgeon()``.
    options : ProcedureOptions or dict, optional
    """
    if options is None:
        options = ProcedureOptions()
    elif isinstance(options, dict):
        options = ProcedureOptions(**options)
    elif not isinstance(options, ProcedureOptions):
        raise TypeError(f"options must be a ProcedureOptions, a dict or None, got {type(options).__name__}")
    surgeon = AutoSurgeon() if surgeon is None else surgeon
    if not callable(getattr(surgeon, "choose", None)):
        raise TypeError(f"surgeon must have choose(residue, plans, context), got {type(surgeon).__name__}")
    for name in ("sfe", "tracker"):
        if getattr(sensors, name, None) is None:
            raise TypeError(f"sensors must give .sfe and .tracker (an Instruments), got {type(sensors).__name__} without .{name}")
    s = _Steps(robot, sensors, surgeon, options)
    stop = getattr(robot, "stop", None)

    def worker(name, fn):
        return WorkerAction(name, s.timed(name, fn), on_cancel=stop, **_keys(name))

    def action(name, fn):
        return Action(name, s.timed(name, fn), **_keys(name))

    planning = Selector("plan by area", [
        Sequence("small residue", [Condition("area <= A_t", s.small, reads=["residue"]),
                                   action("small area planning", s.plan("small_area"))]),
        Parallel("big residue", [action("zigzag planning", s.plan("zigzag")),
                                 action("contour-parallel planning", s.plan("contour_parallel")),
                                 action("mixed planning", s.plan("mixed"))], success_fraction=0.3),
    ])
    treat = Sequence("treat next residue", [action("contour smoothing", s.smoothing), planning,
                                            WorkerAction("select", s.timed("select", s.select), **_keys("select")),
                                            worker("execute", s.execute)])
    every = RepeatUntil("until every residue is treated",
                        Selector("residue to treat", [Condition("none left", lambda bb: not bb.get("queue"),
                                                                reads=["queue"]), treat]),
                        lambda bb: not bb.get("queue"), expected_iterations=2, reads=["queue"])
    round_ = Sequence("treatment round", [
        worker("scanning", s.scanning),
        Sequence("model creation", [worker("3D reconstruction", s.reconstruction),
                                    action("tumor localization", s.localization)]),
        every,
        worker("check", s.check),
    ])
    main = RepeatUntil("until no tumor is left", round_, lambda bb: not bb.get("tumor_left", False),
                       max_iterations=options.max_rounds, reads=["tumor_left"])
    recovery = Sequence("recovery", [action("blackboard cleaning", s.clean),
                                     worker("robot initialization", s.initialise_robot)])
    root = Recovery("ablation procedure", main, recovery, max_retries=options.max_retries)
    return BehaviorTree(root, blackboard=Blackboard(options=options), tick_hz=options.tick_hz)
