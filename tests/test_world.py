"""The assembled bench: toolkit.sim.World."""

import cv2
import numpy as np
import pytest

from toolkit.robot import Robot
from toolkit.sim import ErrorModel, World
from toolkit.sim.urdf import JOINT_NAMES, raven_urdf


@pytest.fixture(scope="module")
def world():
    w = World(seed=0)
    yield w
    w.close()


def test_world_exposes_its_parts(world):
    assert isinstance(world.robot, Robot)
    assert world.phantom.name == "default"
    for part in ("sfe", "stereo", "tissue"):
        assert getattr(world, part) is not None
    frame = world.capture()
    assert frame.image.shape == (600, 600, 3)
    assert 0.3 < frame.pose_error_mm < 3.0  # the default error model
    left, right = world.stereo.capture()
    assert left.image.shape == right.image.shape == (480, 640, 3)


def test_pybullet_arm_follows_the_true_joints(world):
    world.robot.move_to([4.0, -3.0, -2.0])
    np.testing.assert_allclose(world.pybullet_tip(), world.robot.true_tip_pose()[:3, 3], atol=1e-4)


def test_urdf_has_the_five_joints_of_the_mechanism():
    text = raven_urdf()
    for name in JOINT_NAMES:
        assert f'<joint name="{name}"' in text
    assert 'type="prismatic"' in text and text.count('type="revolute"') == 4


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
