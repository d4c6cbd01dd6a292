"""Input checks shared by every public function.

Each helper names the parameter, says what was expected and what arrived, and raises
``TypeError`` for a wrong type or ``ValueError`` for a wrong value or shape.

The scalar checks (:func:`as_int`, :func:`as_finite_float` and the ones built on it) need only
the standard library, so the behavior-tree engine uses them and stays free of numpy; numpy
is imported by the array checks when they are first called.

Examples
--------
>>> as_int(3, "max_plans", min=1)
3
>>> as_int(0, "max_plans", min=1)
Traceback (most recent call last):
...
ValueError: max_plans must be an int >= 1, got 0
>>> as_int(2.0, "max_plans", min=1)
Traceback (most recent call last):
...
TypeError: max_plans must be an int, got float
>>> as_probability(0.25, "loss")
0.25
"""

from __future__ import annotations

import math
import numbers
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    import numpy as np

__all__ = ["as_points", "as_array", "as_positive_float", "as_finite_float", "as_nonnegative_float", "as_int",
           "as_probability", "as_vector3", "as_transform", "options_with", "as_bool", "set_checked"]


def _shape_text(shape) -> str:
    return "(" + ", ".join(str(s) for s in shape) + ("," if len(shape) == 1 else "") + ")"


def as_array(value, name: str, *, dtype=None) -> np.ndarray:
    """Convert ``value`` to a float array (``dtype``, float64 by default), or raise ``TypeError`` naming ``name``."""
    import numpy as np

    dtype = np.float64 if dtype is None else dtype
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
    import numpy as np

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
    """Return ``value`` as a finite Python float (numpy scalars welcome; bools are not numbers here)."""
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise TypeError(f"{name} must be a real number, got {type(value).__name__}")
    out = float(value)
    if not math.isfinite(out):
        raise ValueError(f"{name} must be finite, got {out}")
    return out


def as_positive_float(value, name: str) -> float:
    """Return ``value`` as a finite float > 0."""
    out = as_finite_float(value, name)
    if out <= 0:
        raise ValueError(f"{name} must be > 0, got {out}")
    return out


def as_nonnegative_float(value, name: str) -> float:
    """Return ``value`` as a finite float >= 0."""
    out = as_finite_float(value, name)
    if out < 0:
        raise ValueError(f"{name} must be >= 0, got {out}")
    return out


def as_probability(value, name: str) -> float:
    """Return ``value`` as a float in [0, 1]."""
    out = as_finite_float(value, name)
    if not 0.0 <= out <= 1.0:
        raise ValueError(f"{name} must be a probability in [0, 1], got {out}")
    return out


def as_int(value, name: str, *, min: int | None = None, max: int | None = None) -> int:
    """Return ``value`` as a Python int in ``[min, max]`` (either bound optional).

    Integers of any kind pass (numpy's too); floats do not, even whole ones, and neither do bools.
    """
    if isinstance(value, bool) or not isinstance(value, numbers.Integral):
        raise TypeError(f"{name} must be an int, got {type(value).__name__}")
    out = int(value)
    if min is not None and max is not None and not min <= out <= max:
        raise ValueError(f"{name} must be an int in [{min}, {max}], got {out}")
    if min is not None and out < min:
        raise ValueError(f"{name} must be an int >= {min}, got {out}")
    if max is not None and out > max:
        raise ValueError(f"{name} must be an int <= {max}, got {out}")
    return out


def as_vector3(value, name: str) -> np.ndarray:
    """Return ``value`` as a finite float64 array of shape (3,): a point or a direction.

    Any array of three numbers passes ((3,), (1, 3) or (3, 1)); it comes back flat.
    """
    arr = as_array(value, name)
    if arr.size != 3:
        raise ValueError(f"{name} must be a finite 3-vector, got shape {_shape_text(arr.shape)}")
    import numpy as np

    arr = arr.reshape(3)
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be a finite 3-vector, got {arr.tolist()}")
    return arr


def as_unit_vector3(value, name: str):
    """Return ``value`` as a 3-vector (:func:`as_vector3`) scaled to unit length; zero is a ValueError."""
    import numpy as np

    vec = as_vector3(value, name)
    norm = np.linalg.norm(vec)
    if norm < 1e-12:
        raise ValueError(f"{name} must be non-zero, got {vec.tolist()}")
    return vec / norm


def as_transform(value, name: str) -> np.ndarray:
    """Return ``value`` as a finite 4x4 rigid transform (rotation orthonormal, det +1)."""
    import numpy as np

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


def options_with(cls, options, overrides: dict, caller: str):
    """``options`` (an instance of the frozen dataclass ``cls``; None: its defaults) with the
    fields in ``overrides`` replaced, for a function ``caller(..., options=None, **overrides)``.

    A wrong ``options`` is a ``TypeError``; so is an unknown keyword, naming it and the fields
    there are. The replaced object is validated again by its own ``__post_init__``.
    """
    from dataclasses import fields, replace

    if options is None:
        options = cls()
    elif not isinstance(options, cls):
        raise TypeError(f"options must be a {cls.__name__}, got {type(options).__name__}")
    names = {f.name for f in fields(cls)}
    unknown = sorted(set(overrides) - names)
    if unknown:
        raise TypeError(f"{caller} got unknown option(s) {unknown}; its options are {sorted(names)}")
    return replace(options, **overrides) if overrides else options


def as_bool(value, name: str) -> bool:
    """``value`` if it is True or False (numpy's too), else a ``TypeError`` naming ``name``."""
    import numpy as np

    if not isinstance(value, (bool, np.bool_)):
        raise TypeError(f"{name} must be True or False, got {type(value).__name__}")
    return bool(value)


def set_checked(obj, name: str, value) -> None:
    """Put the checked ``value`` in field ``name`` of the frozen dataclass ``obj`` (in its
    ``__post_init__``: the checked value replaces the given one)."""
    object.__setattr__(obj, name, value)
