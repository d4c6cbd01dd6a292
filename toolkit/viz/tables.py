"""Result tables (pandas) for notebooks and the main job."""

from __future__ import annotations

import pandas as pd

from ..residue import Residue

__all__ = ["residue_table"]


def residue_table(residues) -> pd.DataFrame:
    """One row per residue: shape, area, equivalent diameter, circularity and centre.

    Areas and circularity are measured on each residue's guidance plane (thesis 3.2.2).
    """
    rows = []
    for r in residues:
        if not isinstance(r, Residue):
            raise TypeError(f"residues must hold Residue objects, got {type(r).__name__}")
        c = r.centroid
        rows.append({
            "id": r.id,
            "shape": r.label,
            "area_mm2": r.area_mm2,
            "eq_diameter_mm": r.equivalent_diameter_mm,
            "circularity": r.circularity,
            "centre_x_mm": c[0],
            "centre_y_mm": c[1],
            "centre_z_mm": c[2],
            "n_contour": len(r.contour),
            "n_interior": len(r.interior),
        })
    return pd.DataFrame(rows).set_index("id")
