"""The shared argument checks: TypeError for a wrong type, ValueError for a wrong value, naming the parameter."""

import numpy as np
import pytest

from toolkit._validate import as_int, as_nonnegative_float, as_probability, as_vector3


def test_as_int_takes_any_integer_and_rejects_floats_and_bools():
    assert as_int(np.int64(4), "n", min=1) == 4 and type(as_int(np.uint8(4), "n")) is int
    with pytest.raises(TypeError, match="n must be an int, got float"):
        as_int(2.0, "n", min=1)
    with pytest.raises(TypeError, match="n must be an int, got bool"):
        as_int(True, "n")
    with pytest.raises(ValueError, match=r"n must be an int in \[1, 3\], got 4"):
        as_int(4, "n", min=1, max=3)
    with pytest.raises(ValueError, match="n must be an int <= 3, got 4"):
        as_int(4, "n", max=3)


def test_float_checks_name_the_bound():
    assert as_nonnegative_float(0, "margin_mm") == 0.0
    with pytest.raises(ValueError, match="margin_mm must be >= 0, got -0.1"):
        as_nonnegative_float(-0.1, "margin_mm")
    assert as_probability(np.float32(1.0), "p") == 1.0
    with pytest.raises(ValueError, match=r"p must be a probability in \[0, 1\], got 1.5"):
        as_probability(1.5, "p")
    with pytest.raises(TypeError, match="p must be a real number, got str"):
        as_probability("0.5", "p")


def test_as_vector3():
    assert as_vector3([1, 2, 3], "point").tolist() == [1.0, 2.0, 3.0]
    with pytest.raises(ValueError, match=r"point must be a finite 3-vector, got shape \(2,\)"):
        as_vector3([1, 2], "point")
    with pytest.raises(ValueError, match=r"point must be a finite 3-vector, got \[1.0, nan, 3.0\]"):
        as_vector3([1, np.nan, 3], "point")


def test_the_modules_use_the_shared_vocabulary():
    from toolkit.bt import Action, Recovery, Repeat
    from toolkit.planning import plan_residue

    with pytest.raises(TypeError, match="max_retries must be an int, got float"):
        Recovery("r", Action("a", lambda bb: True), Action("b", lambda bb: True), max_retries=1.5)
    with pytest.raises(ValueError, match="times must be an int >= 1, got 0"):
        Repeat("r", Action("a", lambda bb: True), times=0)
    square = [[0, 0, 0], [4, 0, 0], [4, 4, 0], [0, 4, 0]]
    with pytest.raises(TypeError, match="max_plans must be an int, got float"):
        plan_residue(square, square, max_plans=2.0)
