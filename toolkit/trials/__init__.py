"""Monte-Carlo trials of the whole procedure on Dask (thesis §6.2.3-6.2.4, Table 6.2 at scale).

- :class:`TrialSpec` ``.from_seed(seed)``: one randomized trial (phantom, hard case, wet or dry,
  robot error, webcam noise, tissue drift), the same on any machine;
- :func:`run_trial`: the whole procedure with ``AutoSurgeon``, judged by the simulator's tissue;
- :func:`run_trials`: many of them on a Dask cluster (:func:`local_cluster` by default), one
  Parquet part per trial, resumable;
- :func:`local_cluster`: worker processes each held to its own cores;
- :func:`write_report`: ``trials.html``.
"""

from .batch import STORED_RESULT, code_version, load_results, load_stored, local_cluster, restore_parts, run_trials
from .report import write_report
from .stats import summary, wilson_interval
from .run import REASONS, TrialReason, TrialResult, run_trial
from .spec import HARD_CASES, TrialSpec

__all__ = ["HARD_CASES", "REASONS", "STORED_RESULT", "load_stored", "TrialReason", "TrialResult", "TrialSpec",
           "code_version", "load_results", "local_cluster", "restore_parts", "run_trial", "run_trials", "summary",
           "wilson_interval", "write_report"]
