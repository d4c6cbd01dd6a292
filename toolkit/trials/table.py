"""The documentation's tables of the stored runs, written from the runs' tables alone.

``python -m toolkit.trials.table [PARQUET] [--page docs/trials.md]`` prints the Markdown table of
``PARQUET`` (default the stored run, ``data/trials/trials.parquet``), or with ``--page``
replaces the block between ``<!-- trials-table: begin -->`` and ``<!-- trials-table: end -->``
in that file. With ``--ablations`` it does the same for the stored ablations
(``data/trials/ablations.parquet``, :func:`toolkit.trials.ablation.ablation_markdown`, the block
``<!-- ablations-table: ... -->``) and, with ``--page``, draws their figure into
``ablations.png`` beside the page. Nothing in them is typed in by hand: ``tests/test_trials.py``
checks that the trials page's blocks are this module's output for the stored runs.
"""

from __future__ import annotations

import argparse
import json
import re
from pathlib import Path

import pandas as pd

from .run import REASONS
from .stats import summary

__all__ = ["measured_table", "update_readme", "BEGIN", "END", "ABLATIONS_BEGIN", "ABLATIONS_END"]

BEGIN = "<!-- trials-table: begin (python -m toolkit.trials.table --page docs/trials.md) -->"
END = "<!-- trials-table: end -->"
ABLATIONS_BEGIN = "<!-- ablations-table: begin (python -m toolkit.trials.table --ablations --page docs/trials.md) -->"
ABLATIONS_END = "<!-- ablations-table: end -->"
_SUBTASKS = [("scanning", "scanning"), ("3D reconstruction", "reconstruction"), ("tumor localization", "localization"),
             ("planning", "planning"), ("execute", "execution"), ("check", "check")]


def _residues(df: pd.DataFrame) -> pd.DataFrame:
    rows = [x for r in df["residues"] if isinstance(r, str) for x in json.loads(r)]
    return pd.DataFrame(rows, columns=["shape", "area_mm2", "left_pct", "detected", "cleared"])


def measured_table(df: pd.DataFrame) -> str:
    """The Markdown table (measured, and the goal or the thesis' figure) of a results table."""
    s = summary(df)
    lo, hi = s["wilson_95"]
    n = s["n"]
    failed = df[~df["success"].astype(bool)]
    reasons = "; ".join(f"{r} {k} (trial{'s' if k > 1 else ''} "
                        f"{', '.join(str(int(x)) for x in failed.loc[failed['reason'] == r, 'seed'])})"
                        for r, k in s["by_reason"].items() if k) or "none"
    case = df["hard_case"].replace("", "ordinary")
    by_case = ", ".join(f"{c} {int(g.sum())} of {len(g)}" for c, g in df["success"].groupby(case))
    res = _residues(df)
    by_shape = ", ".join(f"{sh} {int(g['cleared'].sum())}/{len(g)}" for sh, g in res.groupby("shape"))
    missed = int((~res["detected"].astype(bool)).sum())
    left = res[res["left_pct"] > 0]
    tumor_left = (f"{len(left)} of {len(res)} residues with any; the most {left['left_pct'].max():.2f} % "
                  f"({left.loc[left['left_pct'].idxmax(), 'shape']})" if len(left) else f"none of {len(res)} residues")
    wet = df["wet"].astype(bool)
    rounds = ", ".join(f"{int(k)} in {int(v)} trial{'s' if v > 1 else ''}"
                       for k, v in df["rounds"].value_counts().sort_index().items())
    ratio = (df["robot_total_s"] / df["wall_total_s"]).median()
    sub = ", ".join(f"{name} {df[f'robot_s_{key}'].median():.1f} / {df[f'wall_s_{key}'].median():.1f} s"
                    for key, name in _SUBTASKS if f"wall_s_{key}" in df)
    rows = [
        ("trials succeeded", f"**{s['successes']} of {n}** (Wilson 95 % interval {lo:.1%} to {hi:.1%})",
         "goal ≥ 998 of 1000; thesis 7 of 10 (40 % to 89 %)"),
        ("failures by reason", reasons, "the reasons, in order: " + ", ".join(REASONS)),
        ("by hard case", by_case, ""),
        ("by residue shape (each residue cleared)",
         by_shape + ("; every residue detected" if not missed else f"; {missed} not detected"), ""),
        ("tumor left", tumor_left, "≤ 0.5 % each"),
        ("wet / dry", f"{int(df['success'][wet].sum())} of {int(wet.sum())} / "
                      f"{int(df['success'][~wet].sum())} of {int((~wet).sum())}", ""),
        ("rounds", rounds, ""),
        ("checks agreeing with the tissue", f"{df['check_agreement'].mean():.0%} (mean over trials)", ""),
        ("healthy tissue removed per trial", f"median {df['healthy_removed_mm2'].median():.1f} mm²", ""),
        ("median per trial", f"{df['robot_total_s'].median():.0f} s robot time, {df['wall_total_s'].median():.1f} s "
                             f"wall: the bench at **{ratio:.1f}x** real time", "goal ≥ 15x; thesis about 340 s"),
        ("median per subtask, robot / wall", sub, "Table 6.1: 196, 2, 3, 1, 136, 2 s"),
        ("worker peak memory", f"median {df['peak_rss_mb'].median() / 1024:.2f} GB, max "
                               f"{df['peak_rss_mb'].max() / 1024:.2f} GB", ""),
    ]
    if "code" in df:  # the commit each row ran on (runs stored before it was kept lack it)
        code = df["code"].fillna("not recorded")
        rows.append(("code (commit: trials)", ", ".join(f"`{c}`: {k}" for c, k in code.value_counts().sort_index().items()),
                     ""))
    lines = ["| | measured | goal / thesis |", "| --- | --- | --- |"]
    lines += [f"| {a} | {b} | {c} |" for a, b, c in rows]
    return "\n".join(lines)


def update_readme(readme, df: pd.DataFrame, *, ablations: bool = False) -> bool:
    """Replace the page's table block by :func:`measured_table` (or, ``ablations=True``, its
    ablations block by ``ablation_markdown`` of the long table ``df``); True if it changed."""
    from .ablation import ablation_markdown

    begin, end = (ABLATIONS_BEGIN, ABLATIONS_END) if ablations else (BEGIN, END)
    path = Path(readme)
    text = path.read_text()
    pattern = re.compile(re.escape(begin) + r".*?" + re.escape(end), re.S)
    if not pattern.search(text):
        raise ValueError(f"readme must hold the block {begin!r} ... {end!r}; {path} does not")
    body = ablation_markdown(df) if ablations else measured_table(df)
    new = pattern.sub(lambda _: f"{begin}\n{body}\n{end}", text)
    if new != text:
        path.write_text(new)
    return new != text


def main(argv=None) -> None:
    from .ablation import STORED_ABLATIONS, ablation_markdown, save_ablation_figure
    from .batch import STORED_RESULT

    p = argparse.ArgumentParser(prog="python -m toolkit.trials.table", description=__doc__.splitlines()[0])
    p.add_argument("parquet", nargs="?", default=None,
                   help=f"default {STORED_RESULT.name}, or {STORED_ABLATIONS.name} with --ablations")
    p.add_argument("--page", "--readme", dest="page", default=None,
                   help="replace the table block in this file (the docs' trials page, docs/trials.md)")
    p.add_argument("--ablations", action="store_true", help="the ablations' table (and figure) instead")
    args = p.parse_args(argv)
    parquet = args.parquet or str(STORED_ABLATIONS if args.ablations else STORED_RESULT)
    try:
        df = pd.read_parquet(parquet)
        need = {"arm", "seed", "success"} if args.ablations else {"success", "residues", "hard_case"}
        if not need <= set(df.columns):
            what = "an ablations table (run_ablations' results)" if args.ablations else "a trials table (run_trials' results)"
            raise ValueError(f"parquet must be {what}, got columns {list(df.columns)[:6]}")
        if args.page:
            changed = update_readme(args.page, df, ablations=args.ablations)
            print(f"{args.page}: {'updated' if changed else 'already up to date'}")
            if args.ablations:
                figure = Path(args.page).resolve().parent / "ablations.png"
                print(f"figure: {save_ablation_figure(df, figure)}")
        else:
            print(ablation_markdown(df) if args.ablations else measured_table(df))
    except (OSError, ValueError) as exc:
        p.exit(2, f"{p.prog}: error: {exc}\n")


if __name__ == "__main__":
    main()
