"""SFE imaging (thesis chapter 4 and section 5.2.1): frame preprocessing and calibration,
specular removal, fluorescence correction, Chan-Vese segmentation and T/B ratios, and a
seeded generator of fluorescence images with ground truth.
"""

from .calibration import calibrate_camera, find_chessboard
from .chan_vese import ChanVeseResult, chan_vese, initial_level_set
from .fluorescence import correct_crosstalk, correct_crosstalk_channels, snr_db
from .options import save_segmentation_options, segmentation_options
from .preprocess import SfeCalibration, preprocess_frame
from .color import segment_color
from .field import field_of_view
from .regions import Region, Segmentation, tb_ratio
from .segmentation import segment_fluorescence
from .specular import remove_specular, specular_mask
from .synthetic import FluorescenceModel, SyntheticFluorescence, dice, fluorescence_rgb, make_fluorescence_image

__all__ = ["ChanVeseResult", "FluorescenceModel", "Region", "Segmentation", "SfeCalibration", "SyntheticFluorescence",
           "calibrate_camera", "chan_vese", "correct_crosstalk", "correct_crosstalk_channels", "dice", "field_of_view",
           "find_chessboard", "fluorescence_rgb", "initial_level_set", "make_fluorescence_image", "preprocess_frame", "remove_specular",
           "save_segmentation_options", "segment_color", "segmentation_options", "segment_fluorescence", "snr_db", "specular_mask", "tb_ratio"]
