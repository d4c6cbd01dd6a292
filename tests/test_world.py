"""The assembled bench: toolkit.sim.World."""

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
