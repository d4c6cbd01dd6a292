"""The simulated RAVEN II arm, its SFE camera and the raster scan."""

import numpy as np
import pytest

from toolkit.frames import load_frames, save_frames
from toolkit.geometry import project_points
from toolkit.phantom import load_phantom
from toolkit.bench import ItpServer
from toolkit.robot import Robot
from toolkit.robot.itp import E_STOP, encode, packet_from_increment
from toolkit.sim import ErrorModel
from toolkit.control import raster_scan, scan_positions
from toolkit.sim.camera import SfeCamera
from toolkit.sim.raven import SimRaven, ToolAdapter
from toolkit.sim.render import HeightField


@pytest.fixture(scope="module")
def field():
    return HeightField(load_phantom())


def test_sim_raven_is_a_robot_and_reaches_believed_targets():
    robot = SimRaven()
    assert isinstance(robot, Robot)
    t0 = robot.time
    robot.move_to([3.0, -2.0, -4.0])
    np.testing.assert_allclose(robot.tip_position(), [3.0, -2.0, -4.0], atol=1e-9)
    assert robot.time > t0  # motion takes simulated time at the speed limits
    np.testing.assert_allclose(robot.true_tip_pose(), robot.tip_pose(), atol=1e-9)  # perfect robot


def test_error_model_separates_belief_from_truth():
    robot = SimRaven(error_model=ErrorModel(seed=1))
    robot.move_to([3.0, -2.0, -4.0])
    np.testing.assert_allclose(robot.tip_position(), [3.0, -2.0, -4.0], atol=0.05)  # believed, to encoder noise
    err = np.linalg.norm(robot.tip_position() - robot.true_tip_pose()[:3, 3])
    assert 0.3 < err < 3.0


def test_motion_respects_joint_speed_limits():
    robot = SimRaven(dt=0.005)
    samples = []
    robot.listeners.append(lambda r: samples.append((r.time, r.q_cmd.copy())))
    robot.move_to([8.0, 6.0, -3.0])
    t = np.array([s[0] for s in samples])
    q = np.array([s[1] for s in samples])
    speed = np.abs(np.diff(q, axis=0)) / np.diff(t)[:, None]
    assert np.all(speed <= robot.joint_speed * 1.6)  # smoothstep peaks at 1.5x the mean speed


def test_follow_path_keeps_the_cartesian_speed_limit():
    robot = SimRaven()
    robot.move_to([0.0, 0.0, -4.0])
    t0 = robot.time
    robot.follow_path([[4.0, 0.0, -4.0]], speed_mm_s=2.0)
    assert robot.time - t0 >= 4.0 / 2.0 - 1e-9
    np.testing.assert_allclose(robot.tip_position(), [4.0, 0.0, -4.0], atol=1e-9)


def test_stop_and_e_stop():
    robot = SimRaven()
    robot.listeners.append(lambda r: r.stop())  # stop at the first step
    start = robot.tip_position()
    robot.move_to([8.0, 0.0, -4.0])
    assert np.linalg.norm(robot.tip_position() - start) < 1.0
    robot.set_runlevel(E_STOP)
    with pytest.raises(RuntimeError, match="E_STOP"):
        robot.move_to([0.0, 0.0, 0.0])


def test_itp_increments_move_the_sim_raven():
    robot = SimRaven()
    before = robot.tip_position()
    with ItpServer(robot, port=0) as server:
        for seq in range(1, 6):
            server.send_and_wait(encode(packet_from_increment(seq, (0.2, 0.0, -0.1))))
    # a default-build RAVEN moves the gold arm by ITP2Gold @ d (upstream mapping.cpp): ITP (1, 0, -0.5)
    # is (0.5, -1, 0) in its base frame, here placed at the world's
    np.testing.assert_allclose(robot.tip_position() - before, [0.5, -1.0, 0.0], atol=1e-6)


def test_adapter_setups():
    parallel, angled = ToolAdapter("parallel"), ToolAdapter("angled")
    np.testing.assert_allclose(parallel.tool_from_sfe[:3, 2], [0, 0, 1])  # looks along the tool
    assert angled.tool_from_sfe[:3, 2] @ [0, 1, 0] > 0.1  # tilted towards the tube beside it
    assert parallel.markers.shape == (3, 3)
    with pytest.raises(ValueError, match="setup must be 'parallel' or 'angled'"):
        ToolAdapter("crossed")


def test_camera_sees_the_residue_where_the_true_pose_projects_it(field):
    robot = SimRaven(error_model=ErrorModel(seed=2))
    cam = SfeCamera(field, robot)
    dot = load_phantom().residues[0]
    robot.move_to(dot.centroid + [0.0, -2.0, 12.0])
    frame = cam.capture()
    img = frame.image.astype(int)
    green = (img[..., 1] > img[..., 0] + 40) & (img[..., 1] > img[..., 2] + 40)
    import cv2

    def iou(pose):
        mask = np.zeros(green.shape, np.uint8)
        for res in load_phantom().residues:
            px = project_points(res.contour, pose, frame.intrinsics)
            cv2.fillPoly(mask, [np.round(px * 16).astype(np.int32)], 1, cv2.LINE_8, 4)
        inside = frame.image.max(axis=2) > 0  # the circular field
        m = (mask > 0) & inside
        return (m & green).sum() / (m | green).sum()

    assert iou(frame.true_world_from_camera) > 0.9  # rendered from the true pose
    assert iou(frame.world_from_camera) < iou(frame.true_world_from_camera)  # the belief is off
    raw = cam.capture_raw()
    assert raw.image.shape == (600, 800, 3) and len(raw.intrinsics.distortion) == 4


def test_raster_scan_follows_table_6_1(field, tmp_path):
    pos = scan_positions()
    assert pos.shape == (49, 3)
    steps = np.linalg.norm(np.diff(pos, axis=0), axis=1)
    np.testing.assert_allclose(steps, 4.0)  # boustrophedon: every move is one grid step
    robot = SimRaven(error_model=ErrorModel(seed=0))
    frames = raster_scan(robot, SfeCamera(field, robot))
    assert len(frames) == 49
    times = [f.timestamp for f in frames]
    assert all(b > a for a, b in zip(times, times[1:]))
    errs = np.array([f.pose_error_mm for f in frames])
    assert 0.5 < errs.mean() < 3.0  # the poses carry the robot's error, as in the lab
    phantom = load_phantom()
    for f in frames:  # at most 15 mm above the surface (section 6.2.1)
        c = f.true_world_from_camera[:3, 3]
        assert 0 < c[2] - float(phantom.height(c[0], c[1])) <= 15.0
        assert f.image.std() > 10  # textured
    again = load_frames(save_frames(frames[:5], tmp_path / "scan"))
    for a, b in zip(frames[:5], again):
        np.testing.assert_array_equal(a.image, b.image)
        np.testing.assert_array_equal(a.world_from_camera, b.world_from_camera)


def test_the_true_pose_follows_the_arm_and_is_the_callers_own():
    robot = SimRaven(error_model=ErrorModel(seed=3))
    robot.move_to([1.0, 2.0, -3.0])
    pose = robot.true_tip_pose()
    np.testing.assert_array_equal(pose, robot.kin.fk(robot.true_joints))
    pose[:3, 3] = 0.0  # the caller's copy
    np.testing.assert_array_equal(robot.true_tip_pose(), robot.kin.fk(robot.true_joints))
    robot.wait(0.1)  # at rest: the same pose
    np.testing.assert_array_equal(robot.true_tip_pose(), robot.kin.fk(robot.true_joints))
    robot.move_to([-2.0, 0.0, -1.0])
    np.testing.assert_array_equal(robot.true_tip_pose(), robot.kin.fk(robot.true_joints))
    assert np.linalg.norm(robot.true_tip_pose()[:3, 3] - [-2.0, 0.0, -1.0]) < 3.0


def test_every_robot_has_a_clock_the_simulated_one_its_own():
    """One clock per robot (Robot.time): the wall's by default, the simulator's on the bench;
    the links' clocks meet the Clock protocol."""
    import time as _time

    from toolkit.robot import Clock, RealClock, Robot, SimClock

    class Still(Robot):  # the interface's least: a robot that never moves
        runlevel = 0

        def tip_pose(self):
            return np.eye(4)

        def move_to(self, point, **options):
            pass

        def follow_path(self, points, *, speed_mm_s, **options):
            pass

        def stop(self):
            pass

        def increment(self, arm, delta_mm):
            pass

        def hold(self):
            pass

    t0 = _time.monotonic()
    assert t0 <= Still().time <= _time.monotonic()
    sim = SimRaven()
    assert sim.time == 0.0
    sim.wait(2.5)
    assert sim.time == pytest.approx(2.5)
    assert isinstance(RealClock(), Clock) and isinstance(SimClock(sim), Clock)
    assert SimClock(sim).now() == pytest.approx(2.5)
