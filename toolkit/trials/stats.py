"""The figures every trials page shares: the Wilson interval, a run's summary, a figure inline.

Below the report and the ablations, which both build on them.
"""

from __future__ import annotations

import base64
import io

import numpy as np
import pandas as pd

from .run import REASONS

__all__ = ["png_img", "summary", "wilson_interval"]


def wilson_interval(successes: int, n: int, z: float = 1.959964) -> tuple[float, float]:
    """The Wilson score interval of a binomial proportion (95 % by default).

    Examples
    --------
    >>> lo, hi = wilson_interval(7, 10)   # the thesis: 7 of 10
    >>> round(lo, 3), round(hi, 3)
    (0.397, 0.892)
    """
    if n <= 0:
        return float("nan"), float("nan")
    p = successes / n
    denom = 1 + z * z / n
    centre = (p + z * z / (2 * n)) / denom
    half = z * np.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / denom
    return float(max(0.0, centre - half)), float(min(1.0, centre + half))


def summary(df: pd.DataFrame) -> dict:
    """Success count, rate, interval and failures by reason of a results table."""
    n = len(df)
    k = int(df["success"].sum()) if n else 0
    lo, hi = wilson_interval(k, n)
    reasons = df.loc[~df["success"].astype(bool), "reason"].value_counts().reindex(REASONS, fill_value=0)
    return {"n": n, "successes": k, "rate": k / n if n else float("nan"), "wilson_95": (lo, hi),
            "by_reason": {r: int(v) for r, v in reasons.items()}}


def png_img(fig) -> str:
    """``fig`` as an HTML ``<img>`` with its PNG inline (the figure is closed)."""
    import matplotlib.pyplot as plt

    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=80)
    plt.close(fig)
    return "<img src='data:image/png;base64," + base64.b64encode(buf.getvalue()).decode() + "'>"
