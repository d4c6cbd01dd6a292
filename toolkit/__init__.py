"""Toolkit for semi-automated, image-guided robotic ablation of brain-tumor residues.

Subpackages and modules follow the procedure's data flow (``docs/architecture.md``):
``geometry`` (polygons, planes, transforms, pinhole camera) and ``phantom`` (the ground-truth
cavity) come first; planning, imaging, reconstruction, the behavior tree, the simulator and the
robot interface build on them.
"""

import os as _os
import sys as _sys
from pathlib import Path as _Path

__version__ = "0.1.0"

__all__ = ["__version__", "NUMBA_CACHE_DIR"]


def _numba_cache_dir() -> str:
    """Where numba keeps the compiled kernels (``cache=True``): ``$NUMBA_CACHE_DIR`` when the user
    set it, else a folder of the user's cache (``$XDG_CACHE_HOME`` or ``~/.cache``), not the
    source tree, so a read-only or shared checkout works. Each checkout gets its own entries
    there (numba keys them by the source file's full path)."""
    chosen = _os.environ.get("NUMBA_CACHE_DIR")
    if not chosen:
        base = _os.environ.get("XDG_CACHE_HOME") or _os.path.join(_os.path.expanduser("~"), ".cache")
        chosen = _os.path.join(base, "ablation-toolkit", "numba")
        _os.environ["NUMBA_CACHE_DIR"] = chosen  # numba reads it when imported, here or in a worker
    if "numba" in _sys.modules:  # imported before the toolkit: tell its config too
        _sys.modules["numba"].config.CACHE_DIR = chosen
    return chosen


#: the folder of numba's compiled kernels (see :func:`_numba_cache_dir`)
NUMBA_CACHE_DIR = _Path(_numba_cache_dir())
