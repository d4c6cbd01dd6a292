"""The main job: ``python -m toolkit`` (``make demo``).

It builds the phantom (the built-in default unless told otherwise), prints a table of its
residues and writes an overview figure under ``out/``; then it plans the ablation of every
residue from its ground-truth points and prints the plan table (via-points, retractions,
estimated time, coverage) with a figure of the plans. Each stage of the procedure that the
toolkit gains is added here, until the job runs the whole procedure.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

__all__ = ["main"]


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m toolkit", description=__doc__.split("\n\n")[0])
    src = p.add_mutually_exclusive_group()
    src.add_argument("--phantom", default="default", help="phantom name in phantoms/ or a .json path (default: default)")
    src.add_argument("--seed", type=int, help="use a random phantom drawn from this seed instead")
    p.add_argument("--out", default="out", help="folder for figures and exports (default: out)")
    return p


def main(argv=None) -> int:
    args = _parser().parse_args(argv)
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import pandas as pd

    from .phantom import load_phantom, make_phantom
    from .viz import phantom_figure, residue_table

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    phantom = make_phantom(args.seed) if args.seed is not None else load_phantom(args.phantom)
    t_build = time.perf_counter() - t0
    print(f"{phantom!r}")
    print(f"  rim radius {phantom.rim_radius_mm:.2f} mm, floor z = {float(phantom.height(0.0, 0.0)):.2f} mm, "
          f"texture {phantom.texture.shape[1]}x{phantom.texture.shape[0]} px ({phantom.px_per_mm:g} px/mm), "
          f"built in {t_build:.2f} s")
    print()
    table = residue_table(phantom.residues)[["shape", "area_mm2", "eq_diameter_mm", "circularity",
                                             "centre_x_mm", "centre_y_mm", "centre_z_mm"]]
    with pd.option_context("display.width", 120, "display.float_format", "{:.3f}".format):
        print("Residues (measured on each residue's guidance plane):")
        print(table.to_string())
    print()
    fig = phantom_figure(phantom)
    figure = out / f"phantom_{phantom.name}.png"
    fig.savefig(figure, dpi=90)
    plt.close(fig)
    print(f"figure: {figure}")
    print()
    _plan_step(phantom, out, pd, plt)
    return 0


def _plan_step(phantom, out, pd, plt) -> None:
    """Plan every residue from its ground-truth points (thesis chapter 3) and report."""
    import numpy as np

    from .planning import plan_residue
    from .viz import plan_table, plot_plan

    surface = phantom.sample_surface(40_000, seed=0)
    tables, all_plans = [], []
    for res in phantom.residues:
        t0 = time.perf_counter()
        plans = plan_residue(res.contour, np.vstack([res.interior, surface]))
        dt = time.perf_counter() - t0
        print(f"Residue {res.id} ({res.label}, {res.area_mm2:.1f} mm^2, f_circ {res.circularity:.2f}): "
              f"{len(plans)} plan(s) in {dt * 1e3:.0f} ms")
        tables.append(plan_table(plans, residue_id=res.id))
        all_plans.append((res, plans))
    table = pd.concat(tables, ignore_index=True)
    with pd.option_context("display.width", 140, "display.float_format", "{:.3f}".format):
        print(table.to_string(index=False))
    n_cols = max(len(p) for _, p in all_plans)
    fig, axes = plt.subplots(len(all_plans), n_cols, figsize=(4.4 * n_cols, 4.4 * len(all_plans)),
                             layout="constrained", squeeze=False)
    for row, (res, plans) in zip(axes, all_plans):
        for ax, plan in zip(row, plans):
            plot_plan(plan, ax=ax)
            ax.set_title(f"residue {res.id}: " + ax.get_title(), fontsize=8)
        for ax in row[len(plans):]:
            ax.axis("off")
    figure = out / f"plans_{phantom.name}.png"
    fig.savefig(figure, dpi=90)
    plt.close(fig)
    print(f"figure: {figure}")


if __name__ == "__main__":
    sys.exit(main())
