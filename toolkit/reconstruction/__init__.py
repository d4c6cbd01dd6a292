"""3D reconstruction of the cavity and tumor localization (thesis sections 4.1 and 4.3)."""

from .intersect import intersect_rays
from .localize import localize_residues, tumor_grid_map
from .reconstruct import Reconstruction, load_ply, reconstruct, save_ply
from .surface import Surface, fit_surface

__all__ = ["Reconstruction", "Surface", "fit_surface", "intersect_rays", "load_ply", "localize_residues", "reconstruct", "save_ply", "tumor_grid_map"]
