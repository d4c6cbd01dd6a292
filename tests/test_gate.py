"""The safety gate: every refusal, every clamp, and nothing dropped silently."""

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st

from toolkit.robot import SafetyGate
from toolkit.zones import ForbiddenZone

BOX = ((-20.0, -20.0, -10.0), (20.0, 20.0, 20.0))


def gate(**kw):
    g = SafetyGate(BOX, **{"max_step_mm": 0.5, "max_speed_mm_s": 10.0, "feedback_timeout_s": 0.5, **kw})
    g.note_feedback(0.0)
    return g


def test_a_small_step_passes_unchanged():
    v = gate().check([0, 0, 0], [0.1, -0.2, 0.05], 0.01)
    assert v.ok and not v.clamped and v.reason == "" and np.allclose(v.target, [0.1, -0.2, 0.05])


@pytest.mark.parametrize("bad", [[np.nan, 0, 0], [0, np.inf, 0], [0, 0], "here", None])
def test_non_finite_or_malformed_positions_are_refused(bad):
    g = gate()
    v = g.check([0, 0, 0], bad, 0.01) if bad is not None else g.check(None, [0, 0, 0], 0.01)
    assert not v.ok and v.target is None and "finite 3-vector" in v.reason
    assert g.log[-1]["verdict"] == "refused"


def test_stale_or_missing_feedback_stops_motion():
    g = SafetyGate(BOX, feedback_timeout_s=0.2)
    assert g.check([0, 0, 0], [0.1, 0, 0], 0.0).reason == "no tracker feedback yet"
    g.note_feedback(1.0)
    assert g.check([0, 0, 0], [0.1, 0, 0], 1.1).ok
    v = g.check([0, 0, 0], [0.1, 0, 0], 1.25)
    assert not v.ok and v.reason == "tracker feedback is 0.25 s old (timeout 0.20 s)"


def test_a_jump_is_refused_not_walked_towards():
    v = gate(reject_jump_mm=75.0).check([0, 0, 0], [80.0, 0, 0], 0.01)
    assert not v.ok and v.reason.startswith("jump of 80.0 mm")


def test_targets_outside_the_box_or_in_a_zone_are_refused():
    zone = ForbiddenZone.from_disc([5.0, 0.0], 1.0, label="vessel")
    g = gate(forbidden_zones=[zone])
    assert g.check([19.9, 0, 0], [20.1, 0, 0], 0.01).reason == "target outside the workspace"
    assert g.check([0, 0, -9.9], [0, 0, -10.2], 0.02).reason == "target outside the workspace"
    assert g.check([3.8, 0, 0], [4.2, 0, 0], 0.03).reason == "target inside a forbidden zone"
    assert g.check([3.0, 0, 0], [3.3, 0, 0], 0.04).ok  # beside it
    assert g.check([3.8, 0, 2.5], [4.2, 0, 2.5], 0.05).ok  # over it, above its 2 mm ceiling: the cavity's air
    assert not gate(forbidden_zones=[zone], zone_ceiling_mm=np.inf).check([3.8, 0, 2.5], [4.2, 0, 2.5], 0.05).ok


def test_long_and_fast_steps_are_clamped_and_logged():
    g = gate()
    v = g.check([0, 0, 0], [2.0, 0, 0], 0.01)
    assert v.ok and v.clamped and np.allclose(v.target, [0.5, 0, 0]) and "step limit" in v.reason
    v = g.check([0.5, 0, 0], [0.9, 0, 0], 0.02)  # 0.4 mm in 10 ms is 40 mm/s: speed-limited to 0.1 mm
    assert v.ok and v.clamped and np.allclose(v.target, [0.6, 0, 0]) and "speed limit" in v.reason
    assert [e["verdict"] for e in g.log] == ["clamped", "clamped"]


def test_bad_settings_name_the_parameter():
    with pytest.raises(ValueError, match="max_step_mm"):
        SafetyGate(BOX, max_step_mm=0)
    with pytest.raises(ValueError, match="workspace must be two finite 3-vectors"):
        SafetyGate(((0, 0, 0), (0, 1, 1)))
    with pytest.raises(TypeError, match="workspace must be"):
        SafetyGate(5)


@settings(max_examples=400, deadline=None)
@given(c=st.lists(st.floats(-30, 30), min_size=3, max_size=3), n=st.lists(st.floats(-100, 100) | st.just(np.nan),
                                                                          min_size=3, max_size=3),
       dt=st.floats(0.0005, 0.2))
@example(c=[0.0, 0.0, 20.5], n=[0.0, 0.0, 0.0], dt=0.03125)  # from outside the box: refused, then one step in
def test_whatever_is_asked_what_passes_is_inside_and_short(c, n, dt):
    zone = ForbiddenZone.from_disc([5.0, 0.0], 1.0)
    g = gate(forbidden_zones=[zone])
    first = g.check(c, c, 0.0)  # a pass sets the clock the speed limit counts from
    v = g.check(c, n, dt)
    if v.ok:
        t = v.target
        assert np.all(t >= np.array(BOX[0])) and np.all(t <= np.array(BOX[1]))
        assert zone.distance(t[None])[0] > 0 or t[2] > 2.0  # over the zone only above its ceiling
        assert np.linalg.norm(t - np.asarray(c)) <= (min(0.5, 10.0 * dt) if first.ok else 0.5) + 1e-9
    else:
        assert v.target is None and g.log[-1]["verdict"] == "refused"
