"""Suction ablation and the ground-truth outcome (thesis section 6.1.2).

The suction tool clears a Ø3 mm disc of residue when it is within about 1 mm of the surface.
The tissue's state lives on the phantom's texture grid (0.025 mm cells by default), and the
texture the SFE renders is updated, so the SFE sees what was removed. Removed healthy tissue
shows as a darker, ablated patch. A tip that pushes into the wall is a collision, recorded with
its time, position and depth (thesis trial #9 failed this way).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

__all__ = ["Tissue", "Outcome", "Collision"]


@dataclass(frozen=True)
class Collision:
    time: float
    position: tuple
    depth_mm: float


@dataclass(frozen=True)
class Outcome:
    """What the ablation achieved, in ground truth."""

    residual_tumor_mm2: dict  # residue id -> area still there
    initial_tumor_mm2: dict
    healthy_removed_mm2: float
    collisions: tuple = field(default_factory=tuple)
    residual_in_zones_mm2: dict = field(default_factory=dict)  # residue id -> left out of reach of forbidden zones

    @property
    def residual_total_mm2(self) -> float:
        return float(sum(self.residual_tumor_mm2.values()))

    @property
    def removed_fraction(self) -> float:
        total = sum(self.initial_tumor_mm2.values())
        return 1.0 - self.residual_total_mm2 / total if total else 1.0


class Tissue:
    """The cavity wall's tissue state under the suction tool.

    Parameters
    ----------
    phantom : Phantom
    disc_diameter_mm : float
        Diameter cleared by the suction tool (3 mm).
    reach_mm : float
        The tool clears tissue when its tip is at most this far above the wall (1 mm).
    contact_tolerance_mm : float
        A tip deeper than this below the wall is a collision.
    offset : callable, optional
        Returns how far the tissue has moved from the phantom's definition [mm] (3,): tissue
        drift. None: it stays put.
    """

    def __init__(self, phantom, *, disc_diameter_mm: float = 3.0, reach_mm: float = 1.0,
                 contact_tolerance_mm: float = 0.2, offset=None):
        self.phantom = phantom
        self.offset = offset
        self.radius = disc_diameter_mm / 2.0
        self.reach = float(reach_mm)
        self.tolerance = float(contact_tolerance_mm)
        self.labels = phantom.labels
        self.remaining = phantom.labels > 0
        self.removed_healthy = np.zeros(self.labels.shape, bool)
        self.collisions: list[Collision] = []
        self.ppm = phantom.px_per_mm
        self.cell_mm2 = 1.0 / self.ppm**2
        ids = [r.id for r in phantom.residues]
        self._initial = {i: float(np.count_nonzero(self.labels == i)) * self.cell_mm2 for i in ids}
        self._dirty = False
        self.version = 0  # bumped whenever the tissue changes
        self._texture = np.array(phantom.texture)
        r_px = int(np.ceil(self.radius * self.ppm)) + 1
        dy, dx = np.mgrid[-r_px:r_px + 1, -r_px:r_px + 1]
        self._offsets = (dy, dx)
        self._last = None  # (x, y, z, surface) of the last tip that cleared: clearing again there changes nothing

    def apply_tool(self, tip, *, time: float = 0.0) -> bool:
        """The suction tool's tip is at ``tip`` (world, mm): clear what is in reach. True if it cleared."""
        x, y, z = (float(v) for v in tip)
        if self.offset is not None:  # in the tissue's own (phantom) frame
            dx, dy, dz = (float(v) for v in self.offset())
            x, y, z = x - dx, y - dy, z - dz
        last = self._last
        same = last is not None and last[0] == x and last[1] == y
        surface = last[3] if same else float(self.phantom.height(x, y))
        gap = z - surface
        if gap < -self.tolerance:
            self.collisions.append(Collision(time, tuple(float(v) for v in tip), -gap))
        if gap > self.reach:
            return False
        if same and last[2] == z:  # a tool at rest (a check, a settle): its disc is already cleared
            return True
        self._last = (x, y, z, surface)
        col, row = self.phantom.texture_pixel(x, y)
        dy, dx = self._offsets
        rows = np.round(row).astype(int) + dy
        cols = np.round(col).astype(int) + dx
        # cell centres within the disc (measured in the XY plane under the tip)
        cx, cy = self.phantom.texture_pixel_centre(rows, cols)
        inside = (cx - x) ** 2 + (cy - y) ** 2 <= self.radius**2
        h, w = self.labels.shape
        inside &= (rows >= 0) & (rows < h) & (cols >= 0) & (cols < w)
        r, c = rows[inside], cols[inside]
        tumor = self.remaining[r, c]
        healthy = (self.labels[r, c] == 0) & ~self.removed_healthy[r, c]
        if tumor.any() or healthy.any():
            self.remaining[r[tumor], c[tumor]] = False
            self.removed_healthy[r[healthy], c[healthy]] = True
            self._dirty = True
            self.version += 1
        return True

    def on_robot_step(self, robot) -> None:
        """Listener for :class:`SimRaven`: ablate at the true tool tip at every motion step."""
        self.apply_tool(robot.true_tip_pose()[:3, 3], time=robot.time)

    @property
    def texture(self) -> np.ndarray:
        """The texture as it now looks: uncovered tissue where residue was removed, ablated healthy darker."""
        if self._dirty:
            base = self.phantom.base_texture
            tex = np.array(self.phantom.texture)
            cleared = (self.labels > 0) & ~self.remaining
            tex[cleared] = base[cleared]
            tex[self.removed_healthy] = (base[self.removed_healthy] * np.array([0.75, 0.6, 0.6])).astype(np.uint8)
            self._texture = tex
            self._dirty = False
        return self._texture

    def outcome(self, forbidden_zones=()) -> Outcome:
        """The tissue now. With ``forbidden_zones``, also the tumor left within
        ``toolkit.zones.OUT_OF_REACH_MM`` of them (out of the tool's reach by the surgeon's choice)."""
        residual = {i: float(np.count_nonzero((self.labels == i) & self.remaining)) * self.cell_mm2 for i in self._initial}
        in_zones = {}
        if forbidden_zones:
            from ..zones import OUT_OF_REACH_MM, zone_clearance

            rows, cols = np.nonzero(self.remaining)
            x, y = self.phantom.texture_pixel_centre(rows, cols)
            pts = np.column_stack([x, y, self.phantom.height(x, y)])
            if self.offset is not None:  # the tissue moved with the drift
                pts = pts + np.asarray(self.offset(), float)
            near = zone_clearance(pts, forbidden_zones) < OUT_OF_REACH_MM if len(pts) else np.zeros(0, bool)
            labels = self.labels[rows, cols]
            in_zones = {i: float(np.count_nonzero(near & (labels == i))) * self.cell_mm2 for i in self._initial}
        return Outcome(residual, dict(self._initial), float(np.count_nonzero(self.removed_healthy)) * self.cell_mm2,
                       tuple(self.collisions), in_zones)
