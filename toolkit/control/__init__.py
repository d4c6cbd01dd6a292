"""Motion control with vision feedback (thesis §5.3): stereo tracking, move-check-correct, SFE correction.

Nothing here imports the simulator. The code talks to a :class:`toolkit.robot.Robot`, to
images and to anything with ``capture()``, so the same functions drive the simulated bench and
a real RAVEN II with real webcams.
"""

from .calibration import StereoCalibration, calibrate_stereo, register_to_world
from .execute import ExecuteOptions, Execution, PlanExecution, ViaPoint, execute_open_loop, execute_plan
from .kalman import KalmanFilter
from .markers import detect_markers
from .motion import MoveResult, move_check_correct, settle
from .reasons import ExecutionReason, MoveReason
from .scan import raster_scan, scan_positions
from .sfe_correction import correct_target
from .tracker import StereoTracker, TrackedPose

__all__ = [
    "ExecuteOptions",
    "Execution",
    "ExecutionReason",
    "KalmanFilter",
    "MoveReason",
    "MoveResult",
    "PlanExecution",
    "StereoCalibration",
    "StereoTracker",
    "TrackedPose",
    "ViaPoint",
    "calibrate_stereo",
    "correct_target",
    "detect_markers",
    "execute_open_loop",
    "execute_plan",
    "move_check_correct",
    "raster_scan",
    "register_to_world",
    "scan_positions",
    "settle",
]
