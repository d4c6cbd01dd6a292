"""Segmentation options as a file: what the tuner (notebook 03) exports, and what
:func:`~toolkit.imaging.segment_fluorescence`, :class:`toolkit.procedure.ProcedureOptions`
and ``python -m toolkit.imaging segment --options`` accept.

The file is a JSON object of :func:`segment_fluorescence`'s own keyword options
(``{"method": "local", "mu": 1.0, "min_tb": 1.4, ...}``); any it leaves out keep their
defaults. An unknown name or a value of the wrong kind is refused, naming the file.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

__all__ = ["segmentation_options", "save_segmentation_options", "SEGMENTATION_OPTIONS"]


#: every option of :func:`segment_fluorescence` with its default (the segmentation module fills it
#: in from its own signature when it is imported, as ``toolkit.imaging`` does)
SEGMENTATION_OPTIONS: dict = {}


def segmentation_options(source) -> dict:
    """The options in ``source`` (a JSON path, or a dict), checked against
    :func:`segment_fluorescence`'s own: a dict of those it sets."""
    where = "options"
    if isinstance(source, (str, os.PathLike)):
        p = Path(source)
        where = str(p)
        if not p.is_file():
            raise FileNotFoundError(f"options: no such file {where!r}")
        try:
            source = json.loads(p.read_text())
        except json.JSONDecodeError as exc:
            raise ValueError(f"{where} is not a segmentation options file: not valid JSON ({exc.msg}, line "
                             f"{exc.lineno})") from None
    if not isinstance(source, dict):
        raise ValueError(f"{where} must hold a JSON object of segment_fluorescence options, got "
                         f"{type(source).__name__}")
    unknown = sorted(set(source) - set(SEGMENTATION_OPTIONS))
    if unknown:
        raise ValueError(f"{where}: unknown segmentation option(s) {unknown}; known: {sorted(SEGMENTATION_OPTIONS)}")
    out = {}
    for k, v in source.items():
        default = SEGMENTATION_OPTIONS[k]
        if k == "fov" and v not in ("auto", None):
            raise ValueError(f"{where}: fov must be 'auto' or null in a file, got {v!r}")
        if k == "init" and not isinstance(v, str):
            raise ValueError(f"{where}: init must be the name of an initial level set in a file, got {v!r}")
        if isinstance(default, bool) or isinstance(default, str):
            if not isinstance(v, type(default)):
                raise ValueError(f"{where}: {k} must be a {type(default).__name__}, got {v!r}")
        elif isinstance(default, (int, float)) or default is None:
            if v is not None and (isinstance(v, bool) or not isinstance(v, (int, float))):
                raise ValueError(f"{where}: {k} must be a number, got {v!r}")
            if isinstance(default, int) and not isinstance(default, bool) and isinstance(v, float) and v.is_integer():
                v = int(v)
        out[k] = v
    return out


def save_segmentation_options(options: dict, path) -> Path:
    """Write ``options`` (checked) as a JSON options file; returns the path."""
    checked = segmentation_options(dict(options))
    path = Path(path)
    path.write_text(json.dumps(checked, indent=1, sort_keys=True) + "\n")
    return path
