"""``run_procedure``: build the tree of Fig. 2.4, run it to the end, and gather what happened."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from ..bt import Status
from .tree import Instruments, procedure_tree

__all__ = ["ProcedureResult", "run_procedure"]


@dataclass
class ProcedureResult:
    """What one run of the procedure did.

    Attributes
    ----------
    tree : BehaviorTree
        The tree it ran, with its blackboard and tick log.
    status : Status
        The root's final status.
    rounds : list of dict
        Per round: ``round``, ``residues``, ``plans``, ``choice``, ``execution``, ``check``.
    timings : pandas.DataFrame
        One row per action run: ``round``, ``action``, ``wall_s`` (compute and rendering),
        ``robot_s`` (robot time: motion and waiting for frames), as in Table 6.1.
    halted : str or None
        Why the surgeon halted, if they did.
    outcome : toolkit.evaluation.ProcedureOutcome or None
        In the simulator, the ground truth, judged after the run by
        :func:`toolkit.evaluation.judged_procedure` (None from :func:`run_procedure`: the
        procedure never reads the ground truth).
    tissue : toolkit.sim.Outcome or None
        The simulator's tissue at the end (the same).
    round_tissue : list of toolkit.sim.Outcome
        The simulator's tissue right after each round's check (the same).
    """

    tree: object
    status: Status
    rounds: list
    timings: object
    halted: str | None = None
    outcome: object = None
    tissue: object = None
    round_tissue: list = field(default_factory=list)

    @property
    def succeeded(self) -> bool:
        """The procedure finished (whatever the ground truth says)."""
        return self.status is Status.SUCCESS

    def time_table(self):
        """Table 6.1: wall and robot time per action, summed over runs and rounds."""
        t = self.timings
        if t is None or not len(t):
            return t
        return t.groupby("action", sort=False)[["wall_s", "robot_s"]].sum()


class _Bars:
    """One progress bar per long action, fed from the blackboard's ``progress`` (tqdm: a text bar in
    a terminal, an ipywidgets bar in a notebook)."""

    def __init__(self):
        from tqdm.auto import tqdm

        self.tqdm = tqdm
        self.bars: dict = {}
        self.seen: dict = {}

    def update(self, tree) -> None:
        progress = tree.blackboard.get("progress", {})
        round_ = tree.blackboard.get("round", 1)
        for name, (done, total) in progress.items():
            key = (round_, name)
            if self.seen.get(key) == (done, total):
                continue
            self.seen[key] = (done, total)
            bar = self.bars.get(key)
            if bar is None or bar.total != total or done < bar.n:
                if bar is not None:
                    bar.close()
                bar = self.bars[key] = self.tqdm(total=total, desc=f"round {round_}: {name}", leave=True)
            bar.update(done - bar.n)
            if done >= total:
                bar.close()  # its time stops when the action's work is done

    def close(self) -> None:
        for bar in self.bars.values():
            bar.close()


def run_procedure(world_or_bench, *, surgeon=None, options=None, out=None, on_tick=None,
                  progress: bool = False, executor=None) -> ProcedureResult:
    """Run the whole procedure and return its :class:`ProcedureResult`: what ran, never judged
    here (the ground truth stays out of the procedure: :func:`toolkit.evaluation.judged_procedure`
    runs this on a simulated world and judges it against the world's truth after the run).

    Parameters
    ----------
    world_or_bench : toolkit.sim.World or object
        A simulated ``World`` (its robot, its SFE, its calibrated webcams), or anything with
        ``robot``, ``sfe`` and ``tracker``.
    surgeon : Surgeon, optional
        Default ``AutoSurgeon()``.
    options : ProcedureOptions or dict, optional
    out : str or Path, optional
        Folder for the tick log (``procedure_ticks.jsonl``).
    on_tick : callable, optional
        ``on_tick(tree)`` after every tick (a live view).
    progress : bool
        Show a progress bar per long action (scan, execute, check): tqdm in a terminal, an
        ipywidgets bar in a notebook.
    executor : callable, optional
        Executes each approved plan instead of :func:`toolkit.control.execute_plan` (see
        :class:`Instruments`): :func:`toolkit.cell.cell_executor` sends it through the hardware cell.
    """
    import pandas as pd

    world = world_or_bench
    if hasattr(world, "stereo_tracker") and hasattr(world, "robot"):
        robot, instruments = world.robot, Instruments.from_world(world)
        instruments = Instruments(instruments.sfe, instruments.tracker, executor)
    else:
        missing = [k for k in ("robot", "sfe", "tracker") if getattr(world, k, None) is None]
        if missing:
            raise TypeError(f"world_or_bench must be a World or have robot, sfe and tracker; "
                            f"{type(world).__name__} lacks {', '.join(missing)}")
        robot, instruments = world.robot, Instruments(world.sfe, world.tracker, executor)
    tree = procedure_tree(robot, instruments, surgeon, options=options)
    # even "as fast as it goes" leaves the workers the interpreter: a loop that never sleeps holds the
    # GIL against every numpy and OpenCV call of the worker threads (measured: 20x slower); 100 Hz
    # answers a finished step within 10 ms and takes the workers 1 % of the interpreter
    if tree.tick_hz is None:
        tree.tick_hz = 100.0

    bars = _Bars() if progress else None

    def watch(t):
        if bars is not None:
            bars.update(t)
        if on_tick is not None:
            on_tick(t)

    try:
        status = tree.run(on_tick=watch)
    finally:
        if bars is not None:
            bars.close()
    bb = tree.blackboard
    history = list(bb.get("history", []))
    timings = pd.DataFrame(bb.get("timings", []), columns=["round", "action", "wall_s", "robot_s"])
    result = ProcedureResult(tree, status, history, timings, bb.get("halted"))
    if out is not None:
        out = Path(out)
        out.mkdir(parents=True, exist_ok=True)
        tree.log.save(out / "procedure_ticks.jsonl")
    return result
