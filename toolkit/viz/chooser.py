"""The plan chooser: the surgeon's panel at the select action, in JupyterLab (thesis §2.3.2, step 4).

:class:`PlanChooser` is a :class:`toolkit.procedure.Surgeon`. When the procedure reaches
select, the panel shows the residue and its ranked plans:

- every plan over the SFE mosaic of the residue (the scan's frames on its guidance plane,
  :func:`toolkit.reconstruction.plane_mosaic`), and on the guidance plane with its tool discs;
- the metrics table, styled (the picked plan highlighted);
- a meshcat view of the plans on the reconstructed points;
- forbidden zones: open *Forbidden zones* and type a disc (centre and radius) or a polygon (its
  vertices), in the mosaic's millimetres; it is previewed on the images as it is typed, and
  *Add zone* keeps it;
- *Approve* the picked plan, *Re-plan* (with the stepover given, and the zones), *Skip* the
  residue, or *Halt* the procedure.

``choose`` waits for a click, with no timeout: approval waits on the person. It runs in the
select worker's thread, while the tree keeps ticking; for the clicks to reach the kernel while
a cell runs the procedure, tick it inside :meth:`PlanChooser.ui_ticks`. Code can drive the
panel as a person would (``pick``, ``add_disc``, ``approve_button.click()``), which is how
tests and notebooks under test decide.
"""

from __future__ import annotations

import contextlib
import html
import io
import threading

import ipywidgets as W
import numpy as np

from ..planning.outline import read_outline
from ..decision import Decision
from ..zones import ForbiddenZone

__all__ = ["PlanChooser"]

_COLOURS = {"small_area": "#ff5cf4", "zigzag": "#00e5ff", "contour_parallel": "#ffffff", "mixed": "#ff9100"}


def _png(fig) -> bytes:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=80)
    import matplotlib.pyplot as plt

    plt.close(fig)
    return buf.getvalue()


class PlanChooser:
    """An ipywidgets panel that decides at the select action (see the module notes).

    Parameters
    ----------
    meshcat : bool
        Show the 3D view (starts a meshcat server on first use; :meth:`close` stops it).
    mosaic_px_mm : float
        Pixel size of the SFE mosaic [mm].
    margin_mm : float
        The mosaic shows this much around the residue.
    surgeon : str
        Who approves: each approval (:class:`toolkit.robot.Approval`, in ``Decision.approval``)
        carries the name, the time and the plan's digest.

    Attributes
    ----------
    panel : ipywidgets.VBox
        The panel (displaying the chooser displays it).
    decisions : list of Decision
        Every decision taken, in order.
    """

    def __init__(self, *, meshcat: bool = True, mosaic_px_mm: float = 0.05, margin_mm: float = 3.0,
                 surgeon: str = "surgeon in the plan chooser"):
        if not isinstance(surgeon, str) or not surgeon.strip():
            raise ValueError(f"surgeon must name who approves, got {surgeon!r}")
        self.surgeon = surgeon
        self.meshcat = bool(meshcat)
        self.mosaic_px_mm = float(mosaic_px_mm)
        self.margin_mm = float(margin_mm)
        self.decisions: list = []
        self.zones: list = []
        self._vis = None
        self._lock = threading.Lock()
        self._decided = threading.Event()
        self._shown = threading.Event()
        self._decision = None
        self._residue, self._plans, self._mosaic, self._context = None, [], None, {}
        self._known_zones = ()

        self.header = W.HTML("<b>Plan chooser</b>: waiting for the procedure to reach <i>select</i>.")
        self.plan_picker = W.ToggleButtons(options=[], description="Plan", style={"button_width": "150px"})
        self.figure = W.Image(format="png", layout=W.Layout(max_width="100%"))
        self.table = W.HTML()
        self.view3d = W.HTML(layout=W.Layout(width="100%"))
        self.zone_kind = W.ToggleButtons(options=["disc", "polygon"], value="disc", description="Zone")
        self.zone_u = W.FloatText(value=0.0, step=0.1, description="u [mm]", layout=W.Layout(width="160px"))
        self.zone_v = W.FloatText(value=0.0, step=0.1, description="v [mm]", layout=W.Layout(width="160px"))
        self.zone_r = W.BoundedFloatText(value=1.0, min=0.05, max=20.0, step=0.1, description="radius",
                                         layout=W.Layout(width="160px"))
        self.zone_vertices = W.Text(placeholder="u1 v1, u2 v2, u3 v3, ... [mm]", description="vertices",
                                    layout=W.Layout(width="420px"))
        self.zone_label = W.Text(value="", placeholder="vessel", description="label", layout=W.Layout(width="220px"))
        self.add_zone_button = W.Button(description="Add zone", icon="ban", button_style="warning")
        self.clear_zones_button = W.Button(description="Clear new zones")
        self.stepover = W.FloatText(value=0.0, description="stepover", tooltip="0: the default",
                                    layout=W.Layout(width="160px"))
        self.approve_button = W.Button(description="Approve", icon="check", button_style="success")
        self.replan_button = W.Button(description="Re-plan", icon="refresh", button_style="info")
        self.skip_button = W.Button(description="Skip residue", icon="forward")
        self.halt_button = W.Button(description="Halt", icon="stop", button_style="danger")
        self.status = W.HTML()
        zone_row = W.VBox([W.HBox([self.zone_kind, self.zone_label]),
                           W.HBox([self.zone_u, self.zone_v, self.zone_r]), self.zone_vertices,
                           W.HBox([self.add_zone_button, self.clear_zones_button])])
        decide_row = W.HBox([self.approve_button, self.replan_button, self.stepover, self.skip_button,
                             self.halt_button])
        self.zone_section = W.Accordion(children=[zone_row], titles=("Forbidden zones",))
        self.panel = W.VBox([self.header, self.plan_picker, self.figure, self.table, self.zone_section, decide_row,
                             self.status, self.view3d])
        self._buttons = [self.approve_button, self.replan_button, self.skip_button, self.halt_button,
                         self.add_zone_button, self.clear_zones_button]
        self._enable(False)

        self.plan_picker.observe(lambda _: self._redraw(), names="value")
        for w in (self.zone_kind, self.zone_u, self.zone_v, self.zone_r, self.zone_vertices):
            w.observe(lambda _: self._redraw(), names="value")
        self.zone_section.observe(lambda _: self._redraw(), names="selected_index")
        self.add_zone_button.on_click(lambda _: self._add_zone())
        self.clear_zones_button.on_click(lambda _: self._clear_zones())
        self.approve_button.on_click(lambda _: self._decide("approve"))
        self.replan_button.on_click(lambda _: self._decide("replan"))
        self.skip_button.on_click(lambda _: self._decide("skip"))
        self.halt_button.on_click(lambda _: self._decide("halt"))

    # ------------------------------------------------------------------ the Surgeon protocol

    def choose(self, residue, plans, context) -> Decision:
        """Show ``residue`` and its ``plans``, and wait for the person's decision."""
        cancel = context.get("cancel")
        with self._lock:
            self._decided.clear()
            self._decision = None
            self._residue, self._plans, self._context = residue, list(plans), dict(context)
            self._mosaic = self._make_mosaic(residue, plans, context.get("blackboard"))
            known = tuple(context.get("blackboard", {}).get("forbidden_zones", ())) if context.get("blackboard") else ()
            self._known_zones = known
            self.zones = []
            self._show()
        self._shown.set()
        try:
            while not self._decided.wait(0.1):  # the person decides; only a halt of the procedure ends it
                if cancel is not None and cancel.is_set():
                    return Decision.halt("the procedure was halted while the surgeon chose")
            return self._decision
        finally:
            self._shown.clear()
            self._enable(False)

    # ------------------------------------------------------------------ driving it from code

    @property
    def pending(self) -> bool:
        """A residue is shown and waits for a decision."""
        return self._shown.is_set()

    def wait_shown(self, timeout: float | None = None) -> bool:
        """Wait until a residue is shown (for code that clicks, as a person would)."""
        return self._shown.wait(timeout)

    def pick(self, rank: int) -> None:
        """Pick the plan of ``rank`` (1: the best), as clicking its button does."""
        options = list(self.plan_picker.options)
        if not 1 <= int(rank) <= len(options):
            raise ValueError(f"rank must be in 1..{len(options)}, got {rank!r}")
        self.plan_picker.value = options[int(rank) - 1]

    def add_disc(self, u: float, v: float, radius_mm: float, label: str = "") -> ForbiddenZone:
        """Add a disc zone on the residue's guidance plane (the mosaic's mm)."""
        self.zone_section.selected_index = 0
        self.zone_kind.value = "disc"
        self.zone_u.value, self.zone_v.value, self.zone_r.value = float(u), float(v), float(radius_mm)
        self.zone_label.value = label
        return self._add_zone()

    def add_polygon(self, vertices, label: str = "") -> ForbiddenZone:
        """Add a polygon zone on the residue's guidance plane (``(N, 2)`` vertices [mm])."""
        self.zone_section.selected_index = 0
        self.zone_kind.value = "polygon"
        self.zone_vertices.value = ", ".join(f"{float(a):g} {float(b):g}" for a, b in np.asarray(vertices, float))
        self.zone_label.value = label
        return self._add_zone()

    @contextlib.contextmanager
    def ui_ticks(self, view=None):
        """A context that yields an ``on_tick(tree)`` for :func:`toolkit.procedure.run_procedure`:
        at every tick it updates ``view`` (an ``ipywidgets.HTML``, with the tree) and lets the
        kernel handle pending widget events, so the panel's clicks arrive while the cell runs."""
        from .uipoll import kernel_events

        stack = contextlib.ExitStack()
        poll = stack.enter_context(kernel_events())

        def on_tick(tree):
            if view is not None:
                view.value = tree.to_html()
            poll(20)

        with stack:
            yield on_tick

    def close(self) -> None:
        """Stop the meshcat server, if one was started."""
        if self._vis is not None:
            from .scene import close_visualizer

            close_visualizer(self._vis)
            self._vis = None

    def _ipython_display_(self):
        from IPython.display import display

        display(self.panel)

    # ------------------------------------------------------------------ internals

    def _enable(self, on: bool) -> None:
        for b in self._buttons:
            b.disabled = not on

    def _picked(self):
        if not self._plans:
            return None
        options = list(self.plan_picker.options)
        k = options.index(self.plan_picker.value) if self.plan_picker.value in options else 0
        return self._plans[k]

    def _plane(self):
        return getattr(self._residue, "guidance_plane", None) if not self._plans else self._plans[0].plane

    def _zone_preview(self):
        """The zone being typed, or None (and why) when it is not valid yet."""
        plane = self._plane()
        if plane is None:
            return None, "no residue shown"
        try:
            if self.zone_kind.value == "disc":
                return ForbiddenZone.from_disc([self.zone_u.value, self.zone_v.value], self.zone_r.value, plane=plane,
                                               label=self.zone_label.value), ""
            pairs = [p.split() for p in self.zone_vertices.value.replace(";", ",").split(",") if p.strip()]
            vertices = np.array([[float(a), float(b)] for a, b in pairs])
            return ForbiddenZone.from_polygon(vertices, plane=plane, label=self.zone_label.value), ""
        except (ValueError, TypeError) as exc:
            return None, str(exc)

    def _add_zone(self):
        zone, why = self._zone_preview()
        if zone is None:
            self.status.value = f"<span style='color:#b00'>zone not added: {html.escape(why)}</span>"
            return None
        self.zones.append(zone)
        self.status.value = (f"{len(self.zones)} new zone(s): <b>Re-plan</b> to plan around them "
                             f"(approving a plan that enters one re-plans too).")
        self._redraw()
        return zone

    def _clear_zones(self):
        self.zones = []
        self.status.value = "new zones cleared"
        self._redraw()

    def _decide(self, action: str) -> None:
        if not self._shown.is_set():
            return
        zones = tuple(self.zones)
        if action == "approve":
            plan = self._picked()
            if plan is None:
                self.status.value = "<span style='color:#b00'>no plan to approve: re-plan or skip</span>"
                return
            decision = Decision.approve(plan, f"approved in the plan chooser (rank "
                                              f"{self._plans.index(plan) + 1}, {plan.pattern})", forbidden_zones=zones,
                                      approved_by=self.surgeon)
        elif action == "replan":
            options = {"stepover": float(self.stepover.value)} if self.stepover.value > 0 else {}
            decision = Decision.replan("re-plan asked in the plan chooser", forbidden_zones=zones, **options)
        elif action == "skip":
            decision = Decision.skip("skipped in the plan chooser")
        else:
            decision = Decision.halt("halted in the plan chooser")
        self._enable(False)
        self._decision = decision
        self.decisions.append(decision)
        self.status.value = f"decided: <b>{html.escape(decision.action)}</b> {html.escape(decision.reason)}"
        self._decided.set()

    def _make_mosaic(self, residue, plans, bb):
        if bb is None or "frames" not in bb or "model" not in bb or not plans:
            return None
        from ..reconstruction import plane_mosaic

        plane = plans[0].plane
        region = read_outline(plane.plane_from_world(residue.contour), ordered=None)
        u0, v0, u1, v1 = region.bounds
        m = self.margin_mm
        try:
            frames = bb["model"].refined_frames(bb["frames"])
            return plane_mosaic(frames, plane, (u0 - m, v0 - m, u1 + m, v1 + m), surface=bb.get("surface"),
                                px_mm=self.mosaic_px_mm)
        except (ValueError, KeyError):
            return None

    def _show(self) -> None:
        r = self._residue
        ctx = self._context
        area = getattr(r, "area_mm2", float("nan"))
        self.header.value = (f"<b>Round {ctx.get('round', 1)}, residue {getattr(r, 'id', '?')}</b> "
                             f"({html.escape(str(getattr(r, 'label', '') or ''))} {area:.1f} mm²), "
                             f"attempt {ctx.get('attempt', 0) + 1}: {len(self._plans)} plan(s), best first. "
                             f"Pick one and approve, or mark zones and re-plan.")
        self.plan_picker.options = [f"{k} {p.pattern.replace('_', ' ')}" for k, p in enumerate(self._plans, 1)]
        if self._plans:
            self.plan_picker.value = self.plan_picker.options[0]
        self.status.value = "waiting for your decision" if self._plans else "no plan: re-plan or skip"
        self._redraw()
        if self.meshcat:
            self._show_3d()
        self._enable(True)

    def _redraw(self) -> None:
        if self._residue is None:
            return
        self.figure.value = self._figure_png()
        self.table.value = self._table_html()

    def _table_html(self) -> str:
        from .planning import plan_table

        if not self._plans:
            return ""
        t = plan_table(self._plans, residue_id=getattr(self._residue, "id", None))
        picked = self._plans.index(self._picked())
        style = (t.style.format(precision=2)
                 .apply(lambda row: ["background-color: #ffe9a8" if row.name == picked else "" for _ in row], axis=1)
                 .bar(subset=["healthy_swept_mm2"], color="#f4a3a3")
                 .bar(subset=["est_time_s"], color="#a3c4f4")
                 .hide(axis="index"))
        return style.to_html()

    def _figure_png(self) -> bytes:
        import matplotlib.pyplot as plt
        from matplotlib.patches import Polygon as MplPolygon

        from .planning import plot_plan

        plans = self._plans
        n = max(1, len(plans))
        fig, axes = plt.subplots(2, n, figsize=(3.6 * n, 7.0), squeeze=False, layout="constrained")
        picked = self._picked()
        preview = self._zone_preview()[0] if self.zone_section.selected_index == 0 else None  # while marking
        zones = list(self._known_zones) + list(self.zones) + ([preview] if preview is not None else [])
        plane = self._plane()
        for k in range(n):
            top, bottom = axes[0, k], axes[1, k]
            if self._mosaic is not None:
                top.imshow(self._mosaic.image, extent=self._mosaic.extent)
            if not plans:
                top.set_title("no plan")
                bottom.axis("off")
                continue
            p = plans[k]
            o = np.vstack([p.outline, p.outline[:1]])
            top.plot(o[:, 0], o[:, 1], color="#ffd700", lw=1.0)
            colour = _COLOURS.get(p.pattern, "#ffffff")
            for g in p.segments_2d:
                g = np.asarray(g)
                if len(g) == 1:
                    top.plot(g[:, 0], g[:, 1], "o", color=colour, ms=4)
                else:
                    top.plot(g[:, 0], g[:, 1], "-", color=colour, lw=2.2 if p is picked else 1.2)
            bold = p is picked
            top.set_title(f"{k + 1} {p.pattern.replace('_', ' ')}" + ("  (picked)" if bold else ""),
                          fontweight="bold" if bold else "normal", fontsize=9)
            for spine in top.spines.values():
                spine.set_edgecolor("#e0a800" if bold else "#888")
                spine.set_linewidth(3 if bold else 1)
            plot_plan(p, ax=bottom)
            bottom.title.set_fontsize(8)
            for z, ax in ((z, ax) for z in zones for ax in (top, bottom)):
                poly = z.on_plane(plane)
                new = z is preview
                ax.add_patch(MplPolygon(np.asarray(poly.exterior.coords), closed=True, facecolor="#ff0000",
                                        alpha=0.25 if new else 0.4, edgecolor="#ff0000", hatch="//" if new else None))
            if self._mosaic is not None:
                top.set_xlim(self._mosaic.extent[:2])
                top.set_ylim(self._mosaic.extent[2:])
            top.set_xlabel("u [mm]", fontsize=8)
            top.set_ylabel("v [mm]", fontsize=8)
        fig.suptitle("SFE mosaic on the guidance plane (top) and the tool discs (bottom); red: forbidden zones",
                     fontsize=9)
        return _png(fig)

    def _show_3d(self) -> None:
        from .scene import add_plan, add_points, add_polyline, frame_view, open_visualizer

        bb = self._context.get("blackboard") or {}
        model = bb.get("model") if hasattr(bb, "get") else None
        try:
            if self._vis is None:
                self._vis = open_visualizer()
            vis = self._vis
            vis["toolkit"].delete()
            c = np.asarray(self._residue.centroid, float)
            if model is not None:
                pts = np.asarray(model.points)
                near = np.flatnonzero(np.linalg.norm(pts[:, :2] - c[:2], axis=1) < 10.0)
                near = near[:: max(1, len(near) // 12000)]  # enough to read the wall; the page stays small
                colors = None if model.colors is None else np.asarray(model.colors)[near] / 255.0
                add_points(vis, "toolkit/model", pts[near], colors=colors, size_mm=0.4)
            add_polyline(vis, "toolkit/residue", self._residue.contour, closed=True, color=0xffd700)
            for k, p in enumerate(self._plans, 1):
                add_plan(vis, f"toolkit/plans/{k}_{p.pattern}", p, lift_mm=0.15)
            for k, z in enumerate(list(self._known_zones) + list(self.zones)):
                add_polyline(vis, f"toolkit/zones/{k}", z.outline_world(), closed=True, color=0xff0000)
            frame_view(vis, c, distance_mm=22.0, elevation_rad=1.0, azimuth_rad=-2.4)
            page = vis.static_html()
            self.view3d.value = (f'<iframe srcdoc="{html.escape(page, quote=True)}" '
                                 f'style="width:100%;height:420px;border:1px solid #ccc"></iframe>')
        except Exception as exc:  # the 3D view is a help, never a reason to lose the decision
            self.view3d.value = f"<i>3D view unavailable: {html.escape(str(exc))}</i>"
