"""RAVEN II kinematics (FK/IK round trips, the RCM invariant, joint limits) and the error model."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from toolkit.robot.kinematics import RAVEN_ALPHA_1, RAVEN_ALPHA_2, JointLimits, RavenKinematics
from toolkit.sim import ErrorModel

KIN = RavenKinematics(rcm=(0.0, 0.0, 60.0))
LIM = KIN.limits

workspace = st.tuples(st.floats(-12, 12), st.floats(-12, 12), st.floats(-7, 15))
joints = st.tuples(*(st.floats(lo, hi) for lo, hi in zip(LIM.lower, LIM.upper)))


def test_mid_range_points_straight_down():
    q = KIN.ik([0.0, 0.0, -5.0])
    np.testing.assert_allclose(q[:2], [np.pi / 4, np.pi / 2], atol=1e-12)  # middle of both ranges
    assert q[2] == pytest.approx(65.0 - KIN.wrist_mm)
    np.testing.assert_allclose(KIN.shaft_direction(q), [0, 0, -1], atol=1e-12)


def test_link_angles_by_hand():
    # the tool axis's angle from the shoulder axis follows the spherical law of cosines
    q = np.array(KIN.ik([0.0, 0.0, -5.0]), float)
    for elbow in np.radians([45.0, 90.0, 135.0]):
        q[0], q[1] = 0.3 + LIM.lower[0], elbow
        shoulder, _, shaft = KIN.joint_axes(q)
        expect = np.cos(RAVEN_ALPHA_1) * np.cos(RAVEN_ALPHA_2) - np.sin(RAVEN_ALPHA_1) * np.sin(RAVEN_ALPHA_2) * np.cos(elbow)
        assert shoulder @ shaft == pytest.approx(expect)


@settings(max_examples=300, deadline=None)
@given(point=workspace, roll=st.floats(-np.pi, np.pi))
def test_ik_fk_round_trip(point, roll):
    q = KIN.ik(point, roll=roll)
    assert LIM.contains(q)
    np.testing.assert_allclose(KIN.fk(q)[:3, 3], point, atol=1e-9)
    assert q[3] == pytest.approx(roll)


@settings(max_examples=100, deadline=None)
@given(point=workspace, wrist=st.floats(-0.6, 0.6))
def test_ik_with_a_bent_wrist(point, wrist):
    q = KIN.ik(point, wrist=wrist)
    np.testing.assert_allclose(KIN.fk(q)[:3, 3], point, atol=1e-7)


@settings(max_examples=300, deadline=None)
@given(q=joints)
def test_rcm_invariant_the_shaft_always_passes_through_the_rcm(q):
    assert KIN.rcm_distance(q) < 1e-9
    T = KIN.fk(q)
    np.testing.assert_allclose(T[:3, :3] @ T[:3, :3].T, np.eye(3), atol=1e-12)
    # the wrist point lies on the line RCM + t * shaft direction with t = insertion
    np.testing.assert_allclose(KIN.wrist_point(q), np.array(KIN.rcm) + q[2] * KIN.shaft_direction(q), atol=1e-9)


@settings(max_examples=200, deadline=None)
@given(q=joints)
def test_fk_ik_round_trip_in_joint_space(q):
    q = np.array(q)
    q[4] = 0.0
    back = KIN.ik(KIN.fk(q)[:3, 3], roll=q[3])
    np.testing.assert_allclose(back, q, atol=1e-7)


@pytest.mark.parametrize(
    "point, message",
    [
        ([0.0, 0.0, 200.0], "out of reach"),  # above the RCM: behind the mechanism
        ([0.0, 0.0, -200.0], "insertion"),  # too deep
        ([120.0, 0.0, 0.0], "out of reach"),  # far sideways
    ],
)
def test_ik_enforces_joint_limits(point, message):
    with pytest.raises(ValueError, match=message):
        KIN.ik(point)


def test_bad_input():
    with pytest.raises(ValueError, match="point must be a finite 3-vector"):
        KIN.ik([0.0, np.nan, 0.0])
    with pytest.raises(ValueError, match="q must be 5 finite joint values"):
        KIN.fk([0.0, 1.0])
    with pytest.raises(ValueError, match="must not coincide with the remote centre"):
        KIN.ik(KIN.rcm)
    assert not JointLimits().contains([0.0, 0.1, 50.0, 0.0, 0.0])  # elbow below 45 degrees


# ------------------------------------------------------------------ error model


def tip_errors(model, n=300):
    from toolkit.phantom import load_phantom

    state = model.state()
    pts = load_phantom().sample_surface(n, seed=3) + [0.0, 0.0, 1.0]
    out = []
    for p in pts:
        q = KIN.ik(p)
        out.append(np.linalg.norm(KIN.fk(state.true_joints(q))[:3, 3] - KIN.fk(state.measured_joints(q))[:3, 3]))
    return np.array(out)


def test_perfect_robot_has_no_error():
    model = ErrorModel.perfect()
    assert model.is_perfect
    assert tip_errors(model).max() < 1e-9


def test_default_error_is_one_to_two_millimetres():
    means = [tip_errors(ErrorModel(seed=s)).mean() for s in range(6)]
    assert 0.9 <= np.mean(means) <= 2.0, means
    assert all(0.4 <= m <= 3.0 for m in means), means


def test_error_depends_on_configuration_and_seed():
    a, b = tip_errors(ErrorModel(seed=1)), tip_errors(ErrorModel(seed=2))
    assert a.std() > 0.005  # not a constant offset: it changes across the cavity
    assert abs(a.mean() - b.mean()) > 1e-3
    np.testing.assert_array_equal(tip_errors(ErrorModel(seed=1)), a)  # seeded: reproducible


def test_backlash_depends_on_the_approach_direction():
    model = ErrorModel(seed=0, offset_deg=0.0, insertion_offset_mm=0.0, stretch_deg=0.0, stretch_mm=0.0,
                       backlash_deg=0.4, encoder_noise_deg=0.0, encoder_noise_mm=0.0)
    q = KIN.ik([0.0, 0.0, -5.0])
    up, down = model.state(), model.state()
    up.true_joints(q - 0.01)
    from_below = up.true_joints(q)
    down.true_joints(q + 0.01)
    from_above = down.true_joints(q)
    np.testing.assert_allclose(from_above[:2] - from_below[:2], np.radians(0.4))
    # a reversal smaller than the band leaves the joint where it was; a larger one moves it by the
    # excess only (the joint never jumps against the motor)
    back = up.true_joints(q - np.radians(0.1))
    np.testing.assert_allclose(back[:2], from_below[:2], atol=1e-12)
    further = up.true_joints(q - np.radians(0.5))
    np.testing.assert_allclose(from_below[:2] - further[:2], np.radians(0.5 - 0.4), atol=1e-12)


def test_encoder_noise_statistics():
    model = ErrorModel(seed=4, encoder_noise_deg=0.05)
    state = model.state()
    q = KIN.ik([0.0, 0.0, 0.0])
    readings = np.array([state.measured_joints(q) for _ in range(4000)])
    assert np.degrees(readings[:, 0].std()) == pytest.approx(0.05, rel=0.08)
    assert np.degrees(readings[:, 0].mean() - q[0]) == pytest.approx(0.0, abs=0.005)
