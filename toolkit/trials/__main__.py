"""``python -m toolkit.trials --n 100 [--scheduler tcp://host:8786] [--out DIR] [--ablations] [--resume-from PARQUET]``.

Runs ``n`` randomized trials of the whole procedure on Dask (a local cluster sized to the
machine unless ``--scheduler`` names one), writes one Parquet part per trial under ``DIR``
(resuming a run that was interrupted), and then ``DIR/trials.html``. With ``--ablations``, the
same seeds for every arm of :data:`toolkit.trials.ablation.ABLATIONS`, each under ``DIR/<arm>/``,
and ``DIR/ablations.html`` (``make ablations``). ``--resume-from`` first turns the trials of a stored
run's table that this code made (and the failures' pictures beside it) into parts, so a run kept
only as its table goes on (``make trials`` does it with the stored table).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import pandas as pd

from .._cli import nonnegative_int, writable_dir
from .batch import _client, code_version, restore_parts, run_trials
from .report import write_report
from .stats import summary


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m toolkit.trials", description=__doc__.split("\n\n")[0])
    p.add_argument("--n", type=int, default=100, help="trials (default 100)")
    p.add_argument("--seed", type=nonnegative_int, default=0, help="the first trial's seed (default 0)")
    p.add_argument("--scheduler", default=None,
                   help="a Dask scheduler's address, such as tcp://host:8786 (default: a local cluster)")
    p.add_argument("--out", type=writable_dir, default=Path("out/trials"), help="results folder (default out/trials)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--ablations", action="store_true", help="run every ablation arm on the same seeds")
    p.add_argument("--resume-from", type=Path, default=None, metavar="PARQUET",
                   help="a stored run's table (data/trials/trials.parquet): the trials in it that this code "
                        "made (its 'code' column) become parts under --out first, and its pictures/ folder "
                        "beside it the failures' pictures, so the run goes on from it")
    args = p.parse_args(argv)
    if args.n < 1:
        p.error(f"argument --n: must be >= 1, got {args.n}")
    if args.resume_from is not None:
        if args.ablations:
            p.error("argument --resume-from: resumes a trials run, not --ablations")
        code = code_version()
        if code.endswith("+changes"):
            print(f"--resume-from: the package has uncommitted changes ({code}), so no stored trial is its own; "
                  "none restored")
        else:
            try:
                k = restore_parts(args.resume_from, args.out, pictures=args.resume_from.parent / "pictures", code=code)
            except (OSError, ValueError) as exc:
                p.error(f"argument --resume-from: {exc}")
            print(f"{k} trials of code {code} restored from {args.resume_from} into {args.out}")
    client, close = None, lambda: None
    if args.scheduler is not None:  # connect before any work: a bad or silent address is one line
        try:
            client, close = _client(args.scheduler)
        except (ValueError, OSError) as exc:
            p.error(f"argument --scheduler: {exc}")
    try:
        if args.ablations:
            from .ablation import main_ablations

            main_ablations(args.n, seed=args.seed, out=args.out, client=client, progress=not args.no_progress)
            return 0
        df = run_trials(args.n, seed=args.seed, client=client, out=args.out, progress=not args.no_progress)
    finally:
        close()
    s = summary(df)
    lo, hi = s["wilson_95"]
    from .ablation import STORED_ABLATIONS

    ablations = pd.read_parquet(STORED_ABLATIONS) if STORED_ABLATIONS.exists() else None
    page = write_report(df, args.out / "trials.html", pictures=args.out / "pictures", ablations=ablations)
    print(f"{s['successes']} of {s['n']} trials succeeded ({s['rate']:.1%}, Wilson 95 % {lo:.1%} to {hi:.1%})")
    for reason, k in s["by_reason"].items():
        if k:
            print(f"  {reason}: {k}")
    print(f"report: {page}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
