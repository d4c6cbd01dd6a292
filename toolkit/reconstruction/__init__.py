"""3D reconstruction of the cavity and tumor localization (thesis sections 4.1 and 4.3)."""

from .intersect import intersect_rays
from .mosaic import Mosaic, plane_mosaic
from .localize import localize_residues, smallest_residue_mm2, tumor_grid_map
from .reconstruct import Reconstruction, load_ply, reconstruct, reject_outliers, save_ply, scan_footprint
from .surface import Surface, fit_surface

__all__ = ["Mosaic", "Reconstruction", "Surface", "fit_surface", "intersect_rays", "load_ply", "localize_residues", "plane_mosaic", "reconstruct", "reject_outliers",
           "smallest_residue_mm2",
           "save_ply", "scan_footprint", "tumor_grid_map"]
