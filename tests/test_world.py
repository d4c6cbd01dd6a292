"""The assembled bench: toolkit.sim.World."""

import cv2
import numpy as np
import pytest

from toolkit.sim import ErrorModel, World
from toolkit.sim.urdf import JOINT_NAMES, raven_urdf


@pytest.fixture(scope="module")
def world():
    w = World(seed=0)
    yield w
    w.close()


def test_captures_carry_the_poses_they_were_taken_from(world):
    """A frame is taken from the robot's true SFE pose and labelled with its believed one: their
    gap is the error model's, and it is what the frame reports."""
    world.robot.move_to([1.0, -2.0, -3.0])
    frame = world.capture()
    np.testing.assert_allclose(frame.true_world_from_camera, world.robot.true_sfe_pose(), atol=1e-9)
    # the belief comes from the encoders, which read with a little noise each time
    np.testing.assert_allclose(frame.world_from_camera, world.robot.sfe_pose(), atol=0.02)
    gap = np.linalg.norm(frame.world_from_camera[:3, 3] - frame.true_world_from_camera[:3, 3])
    assert frame.pose_error_mm == pytest.approx(gap) and 0.3 < gap < 3.0  # the default error model
    assert frame.image[300, 300].max() > 20 and frame.image[0, 0].max() == 0  # the lit circular field


def test_webcams_see_the_markers_where_the_true_pose_puts_them(world):
    """Both webcams show the adapter's three markers, at the pixels the rig's true poses project
    the true marker positions to (within a pixel), and with the parallax of the baseline."""
    from toolkit.control import detect_markers
    from toolkit.geometry import project_points

    world.robot.move_to([2.0, 1.0, -2.0])
    T = world.robot.true_tip_pose()
    markers = world.robot.adapter.markers @ T[:3, :3].T + T[:3, 3]
    left, right = world.stereo.capture()
    seen = []
    K = world.stereo.rig.intrinsics
    for image, pose in zip((left, right), world.stereo.rig.poses()):
        found = detect_markers(image.image)
        expected = project_points(markers, pose, K)
        assert len(found) == 3
        d = np.linalg.norm(found[:, None] - expected[None], axis=2).min(axis=1)
        assert d.max() < 1.0
        seen.append(expected)
    assert np.abs(seen[0][:, 0] - seen[1][:, 0]).min() > 5  # parallax


def test_pybullet_arm_follows_the_true_joints(world):
    world.robot.move_to([4.0, -3.0, -2.0])
    np.testing.assert_allclose(world.pybullet_tip(), world.robot.true_tip_pose()[:3, 3], atol=1e-4)


def test_urdf_encodes_the_kinematics_limits_and_joint_kinds():
    import xml.etree.ElementTree as ET

    from toolkit.robot.kinematics import RavenKinematics

    kin = RavenKinematics()
    joints = {j.get("name"): j for j in ET.fromstring(raven_urdf(kin)).iter("joint")}
    assert [n for n in joints if n in JOINT_NAMES] == list(JOINT_NAMES)
    for k, name in enumerate(JOINT_NAMES):
        j = joints[name]
        assert j.get("type") == ("prismatic" if name == "insertion" else "revolute")
        scale = 1e-3 if name == "insertion" else 1.0  # URDF lengths in metres
        lim = j.find("limit")
        assert float(lim.get("lower")) == pytest.approx(kin.limits.lower[k] * scale, abs=1e-8)
        assert float(lim.get("upper")) == pytest.approx(kin.limits.upper[k] * scale, abs=1e-8)
    tip = joints["tip_joint"].find("origin").get("xyz").split()
    assert float(tip[2]) == pytest.approx(kin.wrist_mm * 1e-3)


def test_contact_is_seen_by_pybullet_and_the_tissue(world):
    x, y = 6.0, 4.0
    z = float(world.phantom.height(x, y))
    world.robot.move_to([x, y, z + 3.0])
    assert len(world.contacts()) == 0
    before = len(world.tissue.collisions)
    world.robot.move_to([x, y, z - 1.0])  # into the wall
    assert len(world.contacts()) > 0
    assert len(world.tissue.collisions) > before
    world.robot.move_to([x, y, z + 3.0])


def test_perfect_world_and_small_scan():
    with World(error_model=None) as w:
        frames = w.scan(n=3)
        assert len(frames) == 9
        assert max(f.pose_error_mm for f in frames) < 1e-6
        raw = w.scan(n=1, raw=True)[0]
        assert raw.image.shape == (600, 800, 3)


def test_world_validates_the_error_model():
    with pytest.raises(ValueError, match="error_model must be 'default', an ErrorModel or None"):
        World(error_model="bad")
    with pytest.raises(TypeError, match="error_model must be"):
        World(error_model=3)
    w = World(error_model=ErrorModel.perfect())
    w.close()
    w.close()  # idempotent


def test_tissue_drift_moves_what_the_sfe_sees_and_what_the_tool_removes():
    with pytest.raises(ValueError, match="tissue_drift_mm_per_min"):
        World(tissue_drift_mm_per_min=[1.0, 2.0, 3.0])
    with World(error_model=None, tissue_drift_mm_per_min=6.0) as w:  # 0.1 mm/s along world x
        w.drift_from_s = w.robot.time + 1.0
        w.robot.move_to([-4.0, -2.0, -3.0])
        a = w.capture()
        w.robot.wait(w.drift_from_s + 10.0 - w.robot.time)  # 1 mm of drift
        np.testing.assert_allclose(w.tissue_offset(), [1.0, 0.0, 0.0], atol=1e-9)
        b = w.capture()
        grey = [cv2.cvtColor(f.image, cv2.COLOR_RGB2GRAY).astype(np.float32)[150:450, 150:450] for f in (a, b)]
        (du, dv), _ = cv2.phaseCorrelate(*grey)
        depth = -3.0 + 1.0 - w.phantom.height(-4.0, -2.0)  # from the SFE (1 mm behind the tip) to the wall
        assert du == pytest.approx(1.0 * w.sfe.optics.fx / depth, rel=0.1) and abs(dv) < 3  # the image slid 1 mm
        # the tool clears the moved tissue: the dot's centre has moved 1 mm along +x
        x, y = -4.0 + 1.0, -2.0
        w.tissue.apply_tool([x, y, w.phantom.height(x - 1.0, y) + 0.5])
        o = w.tissue.outcome()
        assert o.residual_tumor_mm2[1] < o.initial_tumor_mm2[1] - 6.0 and o.healthy_removed_mm2 == 0.0
