"""Result tables (pandas) for notebooks and the main job."""

from __future__ import annotations

import numpy as np
import pandas as pd

from ..residue import Residue

__all__ = ["residue_table", "residue_comparison"]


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


def residue_comparison(found, truth) -> pd.DataFrame:
    """Localized residues against the ground truth, one row per found residue.

    Each is matched to the true residue with the nearest centroid in the XY plane. Columns: the
    match, areas and equivalent diameters, the size error [%], the mean distance of the found
    contour to the true outline, and the centroid offset [mm]. Residues of the truth that no
    row names were missed; two rows naming one true residue mean one was split or invented.
    """
    from shapely import distance, points
    from shapely.geometry import Polygon

    rows = []
    for r in found:
        t = min(truth, key=lambda q: float(np.linalg.norm(q.centroid[:2] - r.centroid[:2])))
        dist = distance(Polygon(t.polygon).exterior, points(r.contour[:, :2]))
        rows.append({
            "residue": r.id,
            "true residue": f"#{t.id} {t.label}",
            "area_mm2": r.area_mm2,
            "true area_mm2": t.area_mm2,
            "eq_diameter_mm": r.equivalent_diameter_mm,
            "true eq_diameter_mm": t.equivalent_diameter_mm,
            "size error %": 100.0 * (r.equivalent_diameter_mm / t.equivalent_diameter_mm - 1.0),
            "mean contour distance mm": float(np.mean(dist)),
            "centroid offset mm": float(np.linalg.norm(r.centroid - t.centroid)),
        })
    return pd.DataFrame(rows).set_index("residue") if rows else pd.DataFrame(rows)
