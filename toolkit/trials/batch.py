"""Many trials on a Dask cluster: ``run_trials(n, seed=0, client=None, out=None) -> DataFrame``.

Trials are independent, so they are mapped over ``dask.distributed`` workers: a
``LocalCluster`` sized to the machine (one single-threaded worker process per core) when no
client is given, or any cluster through its client or scheduler address. Each result is written
as it arrives, as one Parquet part per trial (``out/part-<seed>.parquet``, written to a
temporary name and renamed, so a part is whole or absent). A run that is interrupted and
started again reads the parts already there and runs only the trials that are missing (or
that other code made); a failed trial's outcome picture goes to ``out/pictures/``.
:func:`restore_parts` turns a stored table back into parts, so a run kept only as its table
resumes where it stopped.
"""

from __future__ import annotations

import os
from pathlib import Path

import pandas as pd

from .._validate import as_int
from .run import run_trial
from .spec import TrialSpec

__all__ = ["run_trials", "local_cluster", "load_results", "load_stored", "trial_seeds", "code_version", "restore_parts",
           "STORED_RESULT"]

STORED_RESULT = Path(__file__).resolve().parents[2] / "data" / "trials" / "trials.parquet"


def load_stored() -> pd.DataFrame:
    """The stored run's table (``make trials`` writes it to ``data/trials/trials.parquet``)."""
    if not STORED_RESULT.exists():
        raise FileNotFoundError(f"no stored trials at {STORED_RESULT}: run `make trials`")
    return pd.read_parquet(STORED_RESULT)


def trial_seeds(n: int, seed: int = 0) -> list[int]:
    """The seeds of a run of ``n`` trials from ``seed``: ``seed, seed + 1, ...``."""
    n = as_int(n, "n", min=1)
    seed = as_int(seed, "seed", min=0)
    return list(range(seed, seed + n))


def _part(out: Path, seed: int) -> Path:
    return out / f"part-{seed:07d}.parquet"


def code_version() -> str:
    """The code a run's trials ran on: the last commit that changed the package, ``toolkit/``
    (``"1a2b3c4"``; ``"1a2b3c4+changes"`` when its tracked files differ from that commit), or
    ``toolkit.__version__`` outside a checkout. A commit of documents or data alone leaves it as
    it was. Each trial's row keeps it in its ``code`` column, so a table stored over several
    sessions says which code made which rows."""
    import subprocess

    from .. import __version__

    root = Path(__file__).resolve().parents[2]
    try:
        def git(*args):
            return subprocess.run(["git", "-C", str(root), *args], capture_output=True, text=True,
                                  check=True, timeout=10).stdout.strip()

        commit = git("log", "-1", "--format=%h", "--abbrev=7", "--", "toolkit")
        changed = git("status", "--porcelain", "--untracked-files=no", "--", "toolkit")
    except (OSError, subprocess.SubprocessError):
        return __version__
    if not commit:
        return __version__
    return commit + ("+changes" if changed else "")


def _row(result, code: str) -> pd.DataFrame:
    return pd.DataFrame([{**result.to_row(), "code": code}])


def _write(out: Path, seed: int, row: pd.DataFrame, picture: bytes = b"") -> None:
    """Trial ``seed``'s part (whole or absent: written aside and renamed) and its failure picture;
    a picture left by an earlier part of that seed goes, so every picture is its part's."""
    tmp = out / f".part-{seed:07d}.{os.getpid()}.tmp"
    row.to_parquet(tmp, index=False)
    os.replace(tmp, _part(out, seed))
    path = out / "pictures" / f"trial-{seed:07d}.png"
    if picture:
        path.parent.mkdir(exist_ok=True)
        path.write_bytes(picture)
    else:
        path.unlink(missing_ok=True)


def _code_of(part: Path):
    row = pd.read_parquet(part)
    return row["code"].iloc[0] if "code" in row else None


def restore_parts(table, out, *, pictures=None, code=None) -> int:
    """Write the rows of a stored run (``table``: a results DataFrame or its Parquet file) as parts
    under ``out`` where ``out`` has none for that seed (of that ``code``, when given), so
    :func:`run_trials` resumes the stored run instead of redoing it: a run spread over several
    sessions or machines, with only the stored table kept between them. ``pictures`` (a folder
    of ``trial-<seed>.png``) restores the failed trials' pictures too. ``code`` (a :func:`code_version`) restores only the rows that code
    made, so trials of other code are run again rather than mixed in. Returns the number of parts
    written."""
    if not isinstance(table, pd.DataFrame):
        path = Path(table)
        if not path.is_file():
            raise FileNotFoundError(f"table: no stored run at {path}")
        table = pd.read_parquet(path)
    if "seed" not in table or "success" not in table:
        raise ValueError(f"table must be a trials table with 'seed' and 'success' columns, got {list(table.columns)[:8]}")
    if code is not None:
        table = table[table["code"] == code] if "code" in table else table.iloc[:0]
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    written = 0
    for _, r in table.iterrows():
        seed = int(r["seed"])
        part = _part(out, seed)
        if part.exists() and (code is None or _code_of(part) == code):
            continue  # a part is there already (of this code, when one is asked for)
        picture = Path(pictures) / f"trial-{seed:07d}.png" if pictures is not None else None
        _write(out, seed, pd.DataFrame([dict(r)]), picture.read_bytes() if picture is not None and picture.is_file() else b"")
        written += 1
    return written


def load_results(out) -> pd.DataFrame:
    """Every trial result stored under ``out`` (its Parquet parts), by seed."""
    parts = sorted(Path(out).glob("part-*.parquet"))
    if not parts:
        return pd.DataFrame()
    df = pd.concat([pd.read_parquet(p) for p in parts], ignore_index=True).sort_values("seed").reset_index(drop=True)
    if "detail" in df.columns:  # parts stored before trials had a detail have none
        df["detail"] = df["detail"].fillna("")
    return df


def _run_safely(trial, spec):
    """``trial(spec)``, or a "procedure error" result with the traceback: a trial never takes
    down the run, whatever trial function it is."""
    import time
    import traceback

    from .run import TrialResult

    t0 = time.perf_counter()
    try:
        return trial(spec)
    except Exception:
        return TrialResult.procedure_error(spec, traceback.format_exc(), time.perf_counter() - t0)


# The thread pools a trial's libraries start on their own, each sized to the whole machine by
# default: numba's (the SFE and webcam ray casters) and OpenCV's. Dask already sets OpenMP's and
# the BLAS libraries' to one (``distributed.nanny.pre-spawn-environ``).
_POOL_ENV = ("NUMBA_NUM_THREADS", "OPENCV_FOR_THREADS_NUM")


def local_cluster(n_workers: int | None = None, *, threads_per_worker: int = 1, **kwargs):
    """A ``distributed.LocalCluster`` of worker processes, each held to ``threads_per_worker`` cores.

    A trial alone uses about 1.25 cores: numba's ray casters and OpenCV start a thread per core
    of the machine. Two such workers on two cores then compete for them, and the second worker
    adds only about 1.6x the throughput of the first. Here each worker's pools are sized to its
    own threads (``NUMBA_NUM_THREADS`` and ``OPENCV_FOR_THREADS_NUM`` in the worker's
    environment), so that a worker is the unit of work a scheduler thinks it is. The workers'
    statistical profiler is off too: it samples every thread's stack every 10 ms, and with the
    procedure's threads two workers' trials ran 10-30 % slower than one's. For a cluster of
    your own, set the same variables in the workers' environment, and
    ``distributed.worker.profile.enabled: false`` in their configuration.

    Parameters
    ----------
    n_workers : int, optional
        Worker processes; by default one per core of this machine.
    threads_per_worker : int
        Threads of each worker, and the size of its numba and OpenCV pools.
    **kwargs
        Passed to ``LocalCluster`` (``dashboard_address``, ``memory_limit``, ...).
    """
    from distributed import LocalCluster

    n_workers = (os.cpu_count() or 1) if n_workers is None else n_workers
    for name, value in (("n_workers", n_workers), ("threads_per_worker", threads_per_worker)):
        as_int(value, name, min=1)
    env = {name: str(threads_per_worker) for name in _POOL_ENV}
    env.update(kwargs.pop("env", None) or {})
    kwargs.setdefault("dashboard_address", ":0")
    if "config" not in kwargs:  # the workers' configuration: this process's, with the profiler off
        import copy

        import dask

        kwargs["config"] = dask.config.update(copy.deepcopy(dask.config.config),
                                              {"distributed": {"worker": {"profile": {"enabled": False}}}})
    return LocalCluster(n_workers=n_workers, threads_per_worker=threads_per_worker, processes=True,
                        env=env, **kwargs)


#: how long a scheduler address may take to answer before the run gives up [s]
SCHEDULER_TIMEOUT_S = 10.0


def _client(client):
    """(client, close) for ``client``: None starts a LocalCluster; a string is a scheduler address."""
    from distributed import Client

    if client is None:
        cluster = local_cluster()
        c = Client(cluster)

        def close():
            c.close()
            cluster.close()

        return c, close
    if isinstance(client, str):
        try:
            c = Client(client, timeout=SCHEDULER_TIMEOUT_S)
        except ValueError as exc:  # not an address at all
            raise ValueError(f"client must be a scheduler address such as 'tcp://host:8786', got {client!r}: "
                             f"{exc}") from None
        except (OSError, TimeoutError):
            raise OSError(f"no Dask scheduler answered at {client!r} within {SCHEDULER_TIMEOUT_S:g} s") from None
        return c, c.close
    if not hasattr(client, "map") or not hasattr(client, "submit"):
        raise TypeError(f"client must be a distributed.Client, a scheduler address or None, got {type(client).__name__}")
    return client, lambda: None


def run_trials(n: int, *, seed: int = 0, client=None, out=None, progress: bool = True, overrides=None,
               trial=run_trial, through_cell: bool = False) -> pd.DataFrame:
    """Run ``n`` trials (seeds ``seed`` to ``seed + n - 1``) on Dask; one row per trial, by seed.

    Parameters
    ----------
    n : int
    seed : int
        The first trial's seed.
    client : distributed.Client, str or None
        None: a ``LocalCluster`` sized to the machine, closed at the end. A string: the address
        of a running scheduler (``tcp://host:8786``).
    out : str or Path, optional
        Where the Parquet parts go (and are read back from, to resume). A part that other code
        made (its ``code`` column, :func:`code_version`) is not resumed: that trial runs again.
    progress : bool
        A tqdm bar (a widget in a notebook).
    overrides : dict, optional
        For every :meth:`TrialSpec.from_seed` (``{"options": {"correct_with_sfe": False}}``).
    trial : callable
        ``trial(spec) -> TrialResult``; :func:`run_trial` by default.
    through_cell : bool
        Execute every trial's plans through the hardware cell on the stand-in RAVEN, over a
        link with the seed's fault mix (:func:`toolkit.trials.spec.link_faults`); the result's
        ``cell`` column says what went over it.
    """
    seeds = trial_seeds(n, seed)
    overrides = dict(overrides or {})
    code = code_version()
    done = {}
    if out is not None:
        out = Path(out)
        out.mkdir(parents=True, exist_ok=True)
        stored = load_results(out)
        if len(stored):
            # only this code's trials are kept: a part another code made is run again, and replaced
            mine = stored["code"] == code if "code" in stored else pd.Series(False, index=stored.index)
            done = {int(r["seed"]): r for _, r in stored[mine].iterrows() if int(r["seed"]) in set(seeds)}
    todo = [s for s in seeds if s not in done]
    rows = [pd.DataFrame([dict(r)]) for r in done.values()]
    if todo:
        from distributed import as_completed

        c, close = _client(client)
        try:
            specs = [TrialSpec.from_seed(s, through_cell=bool(through_cell), **overrides) for s in todo]
            futures = c.map(_run_safely, [trial] * len(specs), specs, pure=False)
            bar = None
            if progress:
                from tqdm.auto import tqdm

                bar = tqdm(total=len(seeds), initial=len(done), desc="trials", unit="trial")
            try:
                for future in as_completed(futures):
                    result = future.result()
                    future.release()  # its result is kept here; the cluster need not hold it
                    row = _row(result, code)
                    if out is not None:
                        _write(out, result.seed, row, result.picture)
                    rows.append(row)
                    if bar is not None:
                        bar.update(1)
                        bar.set_postfix(success=f"{sum(bool(r['success'].iloc[0]) for r in rows)}/{len(rows)}")
            finally:
                if bar is not None:
                    bar.close()
        finally:
            close()
    table = pd.concat(rows, ignore_index=True) if rows else pd.DataFrame()
    return table.sort_values("seed").reset_index(drop=True)
