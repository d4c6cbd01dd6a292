"""The simulated bench (thesis chapters 5 and 6).

What is here runs without pybullet: the RAVEN II stand-in (``SimRaven``) with its tool adapter
and cable-driven error model, the SFE camera (ideal and raw frames, rendered by ray casting
against the phantom's height field, plus fluorescence and chessboard targets), the raster scan,
suction ablation (``Tissue``) and the stereo webcam pair (``StereoRig``, with the webcams'
sensor model ``WebcamSensor``). ``World`` puts them
together in a pybullet DIRECT world with the phantom mesh and our own RAVEN II URDF.
"""

from .camera import SfeCamera
from .chessboard import Chessboard, render_chessboard
from .error_model import CableState, ErrorModel
from .raven import SimRaven, ToolAdapter
from .render import HeightField, render_view
from .sfe import SfeOptics
from .stereo import StereoRig
from .tissue import Collision, Outcome, Tissue
from .webcam import WebcamSensor
from .world import StereoCameras, World

def __getattr__(name):
    # the point bench's address as issue 27 named it (it lives with the test rigs, toolkit.bench):
    # resolved on first use, so importing toolkit.sim never imports the bench
    if name in ("PointArm", "PointBench", "PointTracker"):
        from ..bench import point

        return getattr(point, name)
    raise AttributeError(f"module 'toolkit.sim' has no attribute {name!r}")


__all__ = [
    "CableState",
    "Chessboard",
    "Collision",
    "ErrorModel",
    "HeightField",
    "Outcome",
    "SfeCamera",
    "SfeOptics",
    "SimRaven",
    "StereoCameras",
    "StereoRig",
    "Tissue",
    "ToolAdapter",
    "WebcamSensor",
    "World",
    "render_chessboard",
    "render_view",
]
