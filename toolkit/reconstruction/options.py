"""The tuning knobs of :func:`~toolkit.reconstruction.reconstruct`, grouped by stage and validated.

Like pycolmap's and Open3D's option classes: each stage of the reconstruction takes one frozen
options object, whose fields are checked when it is made (a wrong type is a ``TypeError``,
a value out of range a ``ValueError``, each naming the field). The fields are named as
``reconstruct``'s keywords, which it groups into these objects, so an error names the keyword
either way.

Examples
--------
>>> FeatureOptions(n_features=500).n_features
500
>>> FeatureOptions(n_features=500.5)
Traceback (most recent call last):
...
TypeError: n_features must be an int, got float
"""

from __future__ import annotations

from dataclasses import dataclass

from .._validate import as_bool, as_finite_float, as_int, as_nonnegative_float, as_positive_float, set_checked

__all__ = ["BundleAdjustOptions", "DenseOptions", "FeatureOptions", "SparseOptions"]


@dataclass(frozen=True)
class FeatureOptions:
    """Features and their matches (thesis §4.1.2).

    Attributes
    ----------
    n_features : int
        ORB features per frame.
    ratio : float
        The matcher's ratio test, in (0, 1].
    ransac_px : float
        Epipolar threshold [px] of the robust fundamental-matrix fit that validates matches.
    specular : bool
        Take features, and dense matches, only away from specular highlights.
    border_px : int
        Margin kept from the black border of the circular field [px].
    min_matches : int
        A frame pair with fewer validated matches is not used.
    """

    n_features: int = 1000
    ratio: float = 0.8
    ransac_px: float = 1.0
    specular: bool = True
    border_px: int = 8
    min_matches: int = 15

    def __post_init__(self):
        set_checked(self, "n_features", as_int(self.n_features, "n_features", min=8))
        ratio = as_finite_float(self.ratio, "ratio")
        if not 0 < ratio <= 1:
            raise ValueError(f"ratio must be in (0, 1], got {ratio}")
        set_checked(self, "ratio", ratio)
        set_checked(self, "ransac_px", as_positive_float(self.ransac_px, "ransac_px"))
        set_checked(self, "specular", as_bool(self.specular, "specular"))
        set_checked(self, "border_px", as_int(self.border_px, "border_px", min=0))
        set_checked(self, "min_matches", as_int(self.min_matches, "min_matches", min=8))


@dataclass(frozen=True)
class SparseOptions:
    """Triangulating the tracks.

    Attributes
    ----------
    min_angle_deg : float
        Tracks narrower than this triangulation angle are not triangulated.
    max_error_px : float
        Points (sparse and dense) with a larger RMS reprojection error are dropped.
    max_move_mm, max_turn_deg : float
        A frame's PnP registration replaces its prior pose only within this distance [mm] and
        this rotation [degrees] of it; beyond either, the frame keeps its prior. ``reconstruct``
        sets them to three of the priors' sigmas (``prior_sigma_mm``, ``prior_sigma_deg``): a
        registration the priors call a 3-sigma event is the PnP's failure, not the pose's. On a
        feature-sparse patch, PnP-RANSAC on a few coplanar points lands cameras up to 11 mm and
        49 degrees from their tracked poses (trial 535's second scan), and bundle adjustment,
        started there, does not come back within its iterations: the wall came out 2.3 mm high
        over the patch. The defaults are three of ``BundleAdjustOptions``'s.
    """

    min_angle_deg: float = 2.0
    max_error_px: float = 2.0
    max_move_mm: float = 3.0
    max_turn_deg: float = 3.0

    def __post_init__(self):
        set_checked(self, "min_angle_deg", as_nonnegative_float(self.min_angle_deg, "min_angle_deg"))
        set_checked(self, "max_error_px", as_positive_float(self.max_error_px, "max_error_px"))
        set_checked(self, "max_move_mm", as_positive_float(self.max_move_mm, "max_move_mm"))
        set_checked(self, "max_turn_deg", as_positive_float(self.max_turn_deg, "max_turn_deg"))


@dataclass(frozen=True)
class BundleAdjustOptions:
    """The global bundle adjustment with the robot's poses as priors.

    Attributes
    ----------
    prior_sigma_mm, prior_sigma_deg : float
        Uncertainty of the believed camera positions and orientations: the weight of the pose
        priors. The defaults are for the robot's kinematic belief. Poses the stereo tracker
        measured are better: the procedure passes its ``pose_sigma_mm`` and ``pose_sigma_deg``
        (:class:`toolkit.procedure.ProcedureOptions`, where the measurement is). Priors looser
        than the poses let the adjustment drag cameras over a feature-sparse patch: with 1 mm
        and 1 degree on tracked poses, a camera of trial 535's first scan ends 2.1 mm off, even
        from registrations held within three sigmas (:class:`SparseOptions`); with 0.3 mm and
        0.5 degrees, 0.30 mm.
    ba_points : int
        Tracks used (the longest and widest); all are re-triangulated afterwards.
    huber_px : float
        Huber threshold of the reprojection residuals [px].
    max_iter : int
        Levenberg-Marquardt iterations at most.
    """

    prior_sigma_mm: float = 1.0
    prior_sigma_deg: float = 1.0
    ba_points: int = 4000
    huber_px: float = 1.0
    max_iter: int = 15

    def __post_init__(self):
        set_checked(self, "prior_sigma_mm", as_positive_float(self.prior_sigma_mm, "prior_sigma_mm"))
        set_checked(self, "prior_sigma_deg", as_positive_float(self.prior_sigma_deg, "prior_sigma_deg"))
        set_checked(self, "ba_points", as_int(self.ba_points, "ba_points", min=1))
        set_checked(self, "huber_px", as_positive_float(self.huber_px, "huber_px"))
        set_checked(self, "max_iter", as_int(self.max_iter, "max_iter", min=1))


@dataclass(frozen=True)
class DenseOptions:
    """Dense stereo of neighbouring frames and the fusion of its points.

    Attributes
    ----------
    dense : bool
        Add dense points at all.
    dense_scale : float
        Resolution of the stereo matching, as a share of the frame, in (0, 1].
    dense_block : int
        SGBM block size [px]: odd, 1 to 11.
    dense_stride : int
        Step between the pixels turned into points.
    cell_mm : float
        Fusion grid cell [mm].
    fuse_tol_mm : float
        How far from its cell's median height a point may be [mm].
    min_pairs : int
        From how many different stereo pairs a cell needs agreeing points (1 keeps what only
        one pair saw).
    margin_px : int
        Pixels eroded from both frames' masks, at the matching resolution.
    """

    dense: bool = True
    dense_scale: float = 0.5
    dense_block: int = 5
    dense_stride: int = 2
    cell_mm: float = 0.1
    fuse_tol_mm: float = 0.08
    min_pairs: int = 2
    margin_px: int = 2

    def __post_init__(self):
        set_checked(self, "dense", as_bool(self.dense, "dense"))
        scale = as_finite_float(self.dense_scale, "dense_scale")
        if not 0 < scale <= 1:
            raise ValueError(f"dense_scale must be in (0, 1], got {scale}")
        set_checked(self, "dense_scale", scale)
        block = as_int(self.dense_block, "dense_block", min=1, max=11)
        if block % 2 == 0:
            raise ValueError(f"dense_block must be odd, got {block}")
        set_checked(self, "dense_block", block)
        set_checked(self, "dense_stride", as_int(self.dense_stride, "dense_stride", min=1))
        set_checked(self, "cell_mm", as_positive_float(self.cell_mm, "cell_mm"))
        set_checked(self, "fuse_tol_mm", as_positive_float(self.fuse_tol_mm, "fuse_tol_mm"))
        set_checked(self, "min_pairs", as_int(self.min_pairs, "min_pairs", min=1))
        set_checked(self, "margin_px", as_int(self.margin_px, "margin_px", min=0))
