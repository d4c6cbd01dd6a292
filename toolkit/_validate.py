"""Input checks shared by every public function.

Each helper names the parameter, says what was expected and what arrived, and raises
``TypeError`` for a wrong type or ``ValueError`` for a wrong value or shape.
"""

from __future__ import annotations

import numbers

import numpy as np

__all__ = ["as_points", "as_array", "as_positive_float", "as_finite_float", "as_transform"]


def _shape_text(shape) -> str:
    return "(" + ", ".join(str(s) for s in shape) + ("," if len(shape) == 1 else "") + ")"


def as_array(value, name: str, *, dtype=np.float64) -> np.ndarray:
    """Convert ``value`` to a float array, or raise ``TypeError`` naming ``name``."""
    if value is None:
        raise TypeError(f"{name} must be array-like of numbers, got None")
    if isinstance(value, (str, bytes)):
        raise TypeError(f"{name} must be array-like of numbers, got {type(value).__name__}")
    try:
        arr = np.asarray(value, dtype=dtype)
    except (TypeError, ValueError) as exc:
        raise TypeError(f"{name} must be array-like of numbers, got {type(value).__name__}: {exc}") from None
    return arr


def as_points(value, name: str, *, dim: int | tuple[int, ...] = 2, min_points: int = 1) -> np.ndarray:
    """Return ``value`` as a finite float64 ``(N, dim)`` array with ``N >= min_points``.

    ``dim`` may be a tuple of accepted widths, e.g. ``(2, 3)``.
    """
    arr = as_array(value, name)
    dims = (dim,) if isinstance(dim, int) else tuple(dim)
    dim_text = str(dims[0]) if len(dims) == 1 else " or ".join(str(d) for d in dims)
    if arr.ndim != 2 or arr.shape[1] not in dims or arr.shape[0] < min_points:
        raise ValueError(
            f"{name} must have shape (N, {dim_text}) with N >= {min_points}, got {_shape_text(arr.shape)}"
        )
    if not np.all(np.isfinite(arr)):
        bad = int(np.count_nonzero(~np.isfinite(arr).all(axis=1)))
        raise ValueError(f"{name} must be finite, got {bad} row(s) with NaN or inf")
    return arr


def as_finite_float(value, name: str) -> float:
    """Return ``value`` as a finite Python float."""
    if isinstance(value, bool) or not isinstance(value, (numbers.Real, np.floating, np.integer)):
        raise TypeError(f"{name} must be a real number, got {type(value).__name__}")
    out = float(value)
    if not np.isfinite(out):
        raise ValueError(f"{name} must be finite, got {out}")
    return out


def as_positive_float(value, name: str) -> float:
    """Return ``value`` as a finite float > 0."""
    out = as_finite_float(value, name)
    if out <= 0:
        raise ValueError(f"{name} must be > 0, got {out}")
    return out


def as_transform(value, name: str) -> np.ndarray:
    """Return ``value`` as a finite 4x4 rigid transform (rotation orthonormal, det +1)."""
    arr = as_array(value, name)
    if arr.shape != (4, 4):
        raise ValueError(f"{name} must have shape (4, 4), got {_shape_text(arr.shape)}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite, got NaN or inf")
    rot = arr[:3, :3]
    if not np.allclose(rot @ rot.T, np.eye(3), atol=1e-6) or np.linalg.det(rot) < 0:
        raise ValueError(f"{name} must hold a rotation (orthonormal, det +1) in its upper-left 3x3")
    if not np.allclose(arr[3], [0.0, 0.0, 0.0, 1.0], atol=1e-9):
        raise ValueError(f"{name} must have last row [0, 0, 0, 1], got {arr[3].tolist()}")
    return arr
