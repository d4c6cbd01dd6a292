"""A live status panel for the hardware cell, with its E-stop.

``CellPanel(cell)`` shows what the cell commands and sees: its mode (dry run or armed), the
runlevel, the sequence number, packets sent, dry-run, refused and clamped, faults, the
tracked distance to the current target and the last reason given; and three buttons: arm,
disarm and a red **E-STOP**. :meth:`CellPanel.run` runs a long call (``send_plan``) in a
thread and keeps the panel fresh and its buttons live while the cell runs: an E-stop click
stops the robot within one packet period.
"""

from __future__ import annotations

import html
import threading

__all__ = ["CellPanel"]


class CellPanel:
    """The status panel of a :class:`toolkit.robot.RavenItpRobot` (display it, or ``.panel``)."""

    def __init__(self, cell, *, refresh_s: float = 0.25):
        import ipywidgets as widgets

        for name in ("status", "estop", "arm", "disarm"):
            if not callable(getattr(cell, name, None)):
                raise TypeError(f"cell must be a RavenItpRobot (with {name}()), got {type(cell).__name__}")
        self.cell = cell
        self.refresh_s = float(refresh_s)
        self.status = widgets.HTML()
        self.estop_button = widgets.Button(description="E-STOP", button_style="danger", icon="stop",
                                           layout=widgets.Layout(width="160px", height="48px"))
        self.arm_button = widgets.Button(description="arm", icon="play")
        self.disarm_button = widgets.Button(description="disarm", icon="pause")
        self.estop_button.on_click(lambda _: self.cell.estop("E-stop button"))
        self.arm_button.on_click(lambda _: self._arm())
        self.disarm_button.on_click(lambda _: (self.cell.disarm("disarm button"), self.refresh()))
        self.panel = widgets.VBox([widgets.HTML("<b>Hardware cell</b>"), self.status,
                                   widgets.HBox([self.estop_button, self.arm_button, self.disarm_button])])
        self.refresh()

    def _arm(self) -> None:
        """The arm button: a refusal (no ITP registration yet) shows as the last reason."""
        try:
            self.cell.arm()
        except PermissionError as exc:  # NotRegistered
            self.cell.last_reason = str(exc)
        self.refresh()

    def refresh(self) -> None:
        s = self.cell.status()
        colour = {"E_STOP": "#b00", "PEDAL_DN": "#070", "PEDAL_UP": "#333", "INIT": "#666"}[s["runlevel"]]
        mode = "ARMED" if s["armed"] else "dry run (nothing sent)"
        err = s["tracked_error_mm"]
        rows = [("mode", mode), ("runlevel", f"<b style='color:{colour}'>{s['runlevel']}</b>"),
                ("sequence", s["sequence"]), ("packets sent", s["sent"]), ("dry-run packets", s["dry_run"]),
                ("ITP registration", "yes" if s.get("registered") else "<b style='color:#b00'>none: arm() refuses</b>"),
                ("refused", s["refused"]), ("clamped", s["clamped"]), ("faults", s["faults"]),
                ("tracked error", "—" if err != err else f"{err:.2f} mm"),
                ("last reason", html.escape(str(s["last_reason"]) or "—"))]
        cells = "".join(f"<tr><td style='padding-right:1em'>{k}</td><td>{v}</td></tr>" for k, v in rows)
        self.status.value = f"<table style='font-family:monospace'>{cells}</table>"

    def run(self, fn, *args, **kwargs):
        """``fn(*args, **kwargs)`` in a thread, the panel refreshed and its buttons live until it
        returns; returns its result (or raises its exception)."""
        from .uipoll import kernel_events

        box = {}

        def work():
            try:
                box["result"] = fn(*args, **kwargs)
            except BaseException as exc:  # handed to the caller below
                box["error"] = exc

        thread = threading.Thread(target=work, name="cell-panel", daemon=True)
        thread.start()
        with kernel_events() as poll:
            while thread.is_alive():
                poll(20)
                self.refresh()
                thread.join(self.refresh_s)
        self.refresh()
        if "error" in box:
            raise box["error"]
        return box.get("result")

    def _ipython_display_(self):
        from IPython.display import display

        display(self.panel)
