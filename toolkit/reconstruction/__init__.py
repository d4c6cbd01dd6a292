"""3D reconstruction of the cavity and tumor localization (thesis sections 4.1 and 4.3)."""

from .bundle_adjust import BundleAdjustment, bundle_adjust
from .dense import DensePoints, dense_points
from .heights import TumorHeights, poorly_supported, tumor_heights, wall_with_heights
from .intersect import intersect_rays
from .mosaic import Mosaic, plane_mosaic
from .localize import localize_residues, smallest_residue_mm2, tumor_grid_map
from .reconstruct import Reconstruction, load_ply, reconstruct, reject_outliers, save_ply, scan_footprint
from .options import BundleAdjustOptions, DenseOptions, FeatureOptions, SparseOptions
from .sfm import SparseModel, SparsePoints, refine_sparse, sparse_model
from .surface import Surface, fit_surface

__all__ = ["BundleAdjustOptions", "BundleAdjustment", "DenseOptions", "DensePoints", "FeatureOptions", "Mosaic",
           "Reconstruction", "SparseModel", "SparseOptions", "SparsePoints", "Surface", "TumorHeights", "bundle_adjust",
           "dense_points", "fit_surface", "intersect_rays", "load_ply", "localize_residues", "plane_mosaic",
           "poorly_supported", "reconstruct", "refine_sparse", "reject_outliers", "save_ply", "scan_footprint", "smallest_residue_mm2",
           "sparse_model", "tumor_grid_map", "tumor_heights", "wall_with_heights"]
