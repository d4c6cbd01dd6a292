"""Many trials on a Dask cluster: ``run_trials(n, seed=0, client=None, out=None) -> DataFrame``.

Trials are independent, so they are mapped over ``dask.distributed`` workers: a
``LocalCluster`` sized to the machine (one single-threaded worker process per core) when no
client is given, or any cluster through its client or scheduler address. Each result is written
as it arrives, as one Parquet part per trial (``out/part-<seed>.parquet``, written to a
temporary name and renamed, so a part is whole or absent). A run that is interrupted and
started again reads the parts already there and runs only the trials that are missing; a
failed trial's outcome picture goes to ``out/pictures/``.
"""

from __future__ import annotations

import os
from pathlib import Path

import pandas as pd

from .run import run_trial
from .spec import TrialSpec

__all__ = ["run_trials", "load_results", "load_stored", "trial_seeds", "STORED_RESULT"]

STORED_RESULT = Path(__file__).resolve().parents[2] / "data" / "trials" / "trials.parquet"


def load_stored() -> pd.DataFrame:
    """The stored run's table (``make trials`` writes it to ``data/trials/trials.parquet``)."""
    if not STORED_RESULT.exists():
        raise FileNotFoundError(f"no stored trials at {STORED_RESULT}: run `make trials`")
    return pd.read_parquet(STORED_RESULT)


def trial_seeds(n: int, seed: int = 0) -> list[int]:
    """The seeds of a run of ``n`` trials from ``seed``: ``seed, seed + 1, ...``."""
    if isinstance(n, bool) or not isinstance(n, int) or n < 1:
        raise ValueError(f"n must be an int >= 1, got {n!r}")
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise ValueError(f"seed must be an int >= 0, got {seed!r}")
    return list(range(seed, seed + n))


def _part(out: Path, seed: int) -> Path:
    return out / f"part-{seed:07d}.parquet"


def _write(out: Path, result) -> None:
    row = pd.DataFrame([result.to_row()])
    tmp = out / f".part-{result.seed:07d}.{os.getpid()}.tmp"
    row.to_parquet(tmp, index=False)
    os.replace(tmp, _part(out, result.seed))
    if result.picture:
        pictures = out / "pictures"
        pictures.mkdir(exist_ok=True)
        (pictures / f"trial-{result.seed:07d}.png").write_bytes(result.picture)


def load_results(out) -> pd.DataFrame:
    """Every trial result stored under ``out`` (its Parquet parts), by seed."""
    parts = sorted(Path(out).glob("part-*.parquet"))
    if not parts:
        return pd.DataFrame()
    return pd.concat([pd.read_parquet(p) for p in parts], ignore_index=True).sort_values("seed").reset_index(drop=True)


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


def _client(client):
    """(client, close) for ``client``: None starts a LocalCluster; a string is a scheduler address."""
    from distributed import Client, LocalCluster

    if client is None:
        cluster = LocalCluster(n_workers=os.cpu_count() or 1, threads_per_worker=1, processes=True,
                               dashboard_address=":0")
        c = Client(cluster)

        def close():
            c.close()
            cluster.close()

        return c, close
    if isinstance(client, str):
        c = Client(client)
        return c, c.close
    if not hasattr(client, "map") or not hasattr(client, "submit"):
        raise TypeError(f"client must be a distributed.Client, a scheduler address or None, got {type(client).__name__}")
    return client, lambda: None


def run_trials(n: int, *, seed: int = 0, client=None, out=None, progress: bool = True, overrides=None,
               trial=run_trial) -> pd.DataFrame:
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
        Where the Parquet parts go (and are read back from, to resume).
    progress : bool
        A tqdm bar (a widget in a notebook).
    overrides : dict, optional
        For every :meth:`TrialSpec.from_seed` (``{"options": {"correct_with_sfe": False}}``).
    trial : callable
        ``trial(spec) -> TrialResult``; :func:`run_trial` by default.
    """
    seeds = trial_seeds(n, seed)
    overrides = dict(overrides or {})
    done = {}
    if out is not None:
        out = Path(out)
        out.mkdir(parents=True, exist_ok=True)
        stored = load_results(out)
        if len(stored):
            done = {int(r["seed"]): r for _, r in stored.iterrows() if int(r["seed"]) in set(seeds)}
    todo = [s for s in seeds if s not in done]
    rows = [pd.DataFrame([dict(r)]) for r in done.values()]
    if todo:
        from distributed import as_completed

        c, close = _client(client)
        try:
            specs = [TrialSpec.from_seed(s, **overrides) for s in todo]
            futures = c.map(_run_safely, [trial] * len(specs), specs, pure=False)
            bar = None
            if progress:
                from tqdm.auto import tqdm

                bar = tqdm(total=len(seeds), initial=len(done), desc="trials", unit="trial")
            try:
                for future in as_completed(futures):
                    result = future.result()
                    future.release()  # its result is kept here; the cluster need not hold it
                    if out is not None:
                        _write(out, result)
                    rows.append(pd.DataFrame([result.to_row()]))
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
