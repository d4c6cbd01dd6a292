"""Presentation: matplotlib figures, meshcat scenes and result tables.

Nothing in the algorithm modules imports this package; it imports them.
"""

from .chooser import PlanChooser
from .figures import (contact_sheet, phantom_figure, plot_cross_section, plot_height_map, plot_residue_outlines,
                      plot_texture)
from .imaging import plot_segmentation, plot_segmentation_steps, segmentation_table
from .reconstruction import plot_grid_map, plot_point_cloud
from .planning import plan_table, plot_plan, plot_plans, plot_segments
from .tables import residue_comparison, residue_table
from .tuner import SegmentationTuner

__all__ = [
    "PlanChooser",
    "SegmentationTuner",
    "contact_sheet",
    "phantom_figure",
    "plan_table",
    "plot_plan",
    "plot_plans",
    "plot_segments",
    "plot_cross_section",
    "plot_grid_map",
    "plot_height_map",
    "plot_point_cloud",
    "plot_residue_outlines",
    "plot_segmentation",
    "plot_segmentation_steps",
    "plot_texture",
    "residue_comparison",
    "residue_table",
    "segmentation_table",
]
