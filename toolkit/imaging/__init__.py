"""SFE imaging (thesis chapter 4 and section 5.2.1): preprocessing, calibration, specular
removal and fluorescence correction. Chan-Vese segmentation follows in the same package.
"""

from .calibration import calibrate_camera
from .fluorescence import correct_crosstalk, snr_db
from .preprocess import SfeCalibration, preprocess_frame
from .specular import remove_specular, specular_mask

__all__ = ["SfeCalibration", "calibrate_camera", "correct_crosstalk", "preprocess_frame", "remove_specular",
           "snr_db", "specular_mask"]
