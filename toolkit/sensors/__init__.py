"""The real devices, beside the simulated ones and behind the same small interfaces (issue 28).

- :class:`VideoStereo`: a stereo webcam pair over ``cv2.VideoCapture`` (a device, a video
  file or an image sequence), with ``capture() -> StereoPair``, which unpacks as the
  ``(left, right)`` a :class:`toolkit.control.StereoTracker` takes.
- :func:`load_image`, :func:`load_images`: PNG, JPEG, TIFF (8 and 16 bit, multi-page) and the
  frames of a video, in RGB.
- :class:`SfeSource`, :func:`load_scan`: recorded SFE frames (a folder or a video) with a
  poses CSV, preprocessed with the SFE's calibration: what ``reconstruct`` takes.
- :class:`Lab`: one file for a lab's hardware (calibrations, adapter, sources, robot, gate),
  from which the tracker, the SFE and the gate are built.
- :func:`calibrate_stereo_from_files` with a :class:`Chessboard` or a :class:`Charuco` board:
  the webcam pair's calibration from images on disk, with its RMS, each view's error, and the
  views it rejected and why.
"""

from .calibration import Charuco, Chessboard, calibrate_stereo_from_files
from .images import load_image, load_images
from .lab import Lab
from .protocols import Cameras, Sfe, Tracker
from .sfe import (SfeSource, VideoSfe, estimate_sfe_field, estimate_sfe_rotation, load_scan, read_poses_csv,
                  sfe_calibration_from_images)
from .video import CameraError, StereoPair, VideoStereo

__all__ = ["VideoStereo", "StereoPair", "CameraError", "load_image", "load_images", "Chessboard", "Charuco",
           "calibrate_stereo_from_files", "SfeSource", "VideoSfe", "load_scan", "read_poses_csv", "Lab",
           "estimate_sfe_field", "estimate_sfe_rotation", "sfe_calibration_from_images", "Cameras", "Tracker", "Sfe"]
