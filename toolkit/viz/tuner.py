"""The segmentation tuner: every option of ``segment_fluorescence`` on *your* image, live.

:class:`SegmentationTuner` shows one image at a time, segmented with the options its widgets
hold, grouped as the routine runs (the method; crosstalk; smoothing and morphology; Chan-Vese;
reflections; regions and T/B). Every change re-segments the image shown: a generated frame, a
file (a path, or an upload), or an array. With a truth mask it reports Dice, without one the
regions' count, areas and T/B. :meth:`~SegmentationTuner.export` writes the options file that
``segment_fluorescence(options=...)``, ``ProcedureOptions(segmentation_options=...)``,
``python -m toolkit --segmentation-options`` and ``python -m toolkit.imaging segment`` take.

The widgets are ipywidgets, built when first shown; everything the tuner does is also a
method, so tests and scripts drive it without a browser.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

__all__ = ["SegmentationTuner", "TUNER_GROUPS"]


def _methods():
    from ..imaging.segmentation import METHODS  # imported when a widget is made, not with the package

    return METHODS


#: the options by group, as the routine of Fig. 4.4 (and the local extras) runs them
TUNER_GROUPS = {
    "method": ("method", "fov"),
    "crosstalk (eq. 4.13)": ("b", "g"),
    "smoothing and morphology": ("median_px", "open_px", "close_px"),
    "Chan-Vese (eq. 4.12)": ("mu", "nu", "lambda1", "lambda2", "dt", "max_iter", "tol", "init", "init_size_px"),
    "reflections (local)": ("glare_level", "glare_grow_px"),
    "regions and T/B": ("band_px", "min_area_px", "min_tb"),
}

# (kind, low, high, step) of each option's widget
_RANGES = {
    "b": ("float", 0.0, 2.0, 0.05), "g": ("float", 0.0, 2.0, 0.05),
    "median_px": ("odd", 0, 15, 2), "open_px": ("odd", 0, 31, 2), "close_px": ("odd", 0, 41, 2),
    "mu": ("log", -2, 3, 0.1), "nu": ("float", 0.0, 20000.0, 125.0), "lambda1": ("float", 0.5, 5.0, 0.1),
    "lambda2": ("float", 0.5, 5.0, 0.1), "dt": ("float", 0.01, 1.0, 0.01), "max_iter": ("int", 1, 100, 1),
    "tol": ("float", 0.0, 1.0, 0.01), "init_size_px": ("float", 5.0, 200.0, 5.0),
    "glare_level": ("float", 150.0, 255.0, 1.0), "glare_grow_px": ("int", 0, 20, 1),
    "band_px": ("int", 1, 60, 1), "min_area_px": ("int", 0, 2000, 10), "min_tb": ("float", 1.0, 3.0, 0.05),
}


def _read(source, what: str) -> np.ndarray:
    from ..sensors.images import load_image

    if isinstance(source, np.ndarray):
        return source
    return load_image(source)


class SegmentationTuner:
    """Tune :func:`toolkit.imaging.segment_fluorescence` on an image (see the module notes).

    Parameters
    ----------
    image : array, path, or object with ``rgb`` (and ``tumor``), optional
        The first image (a :func:`toolkit.imaging.make_fluorescence_image` frame brings its
        truth along).
    truth : array or path, optional
        Its true tumor mask (non-zero is tumor).
    **options
        Starting values (default the function's own defaults).
    """

    def __init__(self, image=None, *, truth=None, **options):
        from ..imaging.options import SEGMENTATION_OPTIONS, segmentation_options

        segmentation_options({})  # fills SEGMENTATION_OPTIONS
        self.defaults = dict(SEGMENTATION_OPTIONS)
        self.values = {**self.defaults, **segmentation_options(options)}
        self.image = None
        self.truth = None
        self.name = ""
        self.result = None
        self._widgets = None
        self._out = None
        if image is not None:
            self.set_image(image, truth=truth)

    # ---------------------------------------------------------------- the image

    def set_image(self, image, *, truth=None, name: str | None = None) -> "SegmentationTuner":
        """Show ``image`` (an array, a path, or a generated frame with ``rgb`` and ``tumor``),
        with its ``truth`` mask when there is one, and segment it."""
        if hasattr(image, "rgb"):
            truth = getattr(image, "tumor", None) if truth is None else truth
            name = name or "generated frame"
            image = image.rgb
        img = _read(image, "image")
        if img.ndim == 3 and img.shape[2] == 4:
            raise ValueError(f"image {name or image!r} is RGBA: an SFE frame is RGB or grey")
        self.image = img
        self.name = name or (Path(image).name if not isinstance(image, np.ndarray) else "array")
        self.truth = None
        if truth is not None:
            self.set_truth(truth)
        self.update()
        return self

    def set_truth(self, truth) -> "SegmentationTuner":
        """The true tumor mask of the image shown (an array or a path; non-zero is tumor)."""
        mask = _read(truth, "truth")
        if mask.ndim == 3:
            mask = mask.max(axis=2)
        mask = np.asarray(mask) > 0
        if self.image is not None and mask.shape != self.image.shape[:2]:
            raise ValueError(f"truth must have the image's shape {self.image.shape[:2]}, got {mask.shape}")
        self.truth = mask
        self.update()
        return self

    # ---------------------------------------------------------------- the options

    @property
    def options(self) -> dict:
        """The options that differ from the defaults (what :meth:`export` writes)."""
        return {k: v for k, v in self.values.items() if v != self.defaults[k]}

    def set(self, **options) -> "SegmentationTuner":
        """Change options (as moving the widgets does) and segment again."""
        from ..imaging.options import segmentation_options

        self.values.update(segmentation_options(options))
        if self._widgets is not None:
            for k, v in options.items():
                w = self._widgets.get(k)
                if w is not None and w.value != v:
                    w.value = v  # its observer segments again
        self.update()
        return self

    def export(self, path) -> Path:
        """Write the tuned options (those that differ from the defaults) as an options file."""
        from ..imaging.options import save_segmentation_options

        return save_segmentation_options(self.options, path)

    # ---------------------------------------------------------------- segmenting

    def update(self) -> None:
        """Segment the image shown with the current options, and redraw."""
        from ..imaging import dice, segment_fluorescence

        if self.image is None:
            return
        t0 = time.perf_counter()
        try:
            seg = segment_fluorescence(self.image, **self.values)
        except (TypeError, ValueError) as exc:
            self.result = {"error": str(exc)}
        else:
            self.result = {"segmentation": seg, "ms": 1e3 * (time.perf_counter() - t0), "regions": seg.n_regions,
                           "area_px": int(seg.mask.sum()),
                           "dice": None if self.truth is None else float(dice(seg.mask, self.truth)),
                           "tb": [float(r.tb_ratio) for r in seg.regions]}
        self._draw()

    def summary(self) -> str:
        r = self.result or {}
        if "error" in r:
            return f"{self.name}: {r['error']}"
        if not r:
            return "no image yet"
        tb = ", ".join(f"{t:.2f}" for t in r["tb"][:5]) or "-"
        quality = f"Dice {r['dice']:.3f}" if r["dice"] is not None else "no truth mask"
        return (f"{self.name}: {r['ms']:.0f} ms, {quality}, {r['regions']} region(s), {r['area_px']} px, "
                f"T/B {tb}")

    # ---------------------------------------------------------------- the widgets

    def _make_widgets(self):
        import ipywidgets as W

        out = {}
        for name, v in self.values.items():
            desc = name
            if name == "method":
                out[name] = W.Dropdown(options=list(_methods()), value=v, description=desc)
            elif name == "fov":  # the field of view: found from the black border, or the whole image
                out[name] = W.Dropdown(options=[("found (auto)", "auto"), ("whole image", None)], value=v,
                                       description="field")
            elif name == "init":
                out[name] = W.Dropdown(options=["circle", "chessboard"], value=v, description=desc)
            elif name == "min_tb":
                out[name] = W.FloatSlider(value=1.0 if v is None else v, min=1.0, max=3.0, step=0.05,
                                          description=desc)
            else:
                kind, lo, hi, step = _RANGES[name]
                if kind == "log":
                    out[name] = W.FloatLogSlider(value=v, base=10, min=lo, max=hi, step=step, description=desc)
                elif kind in ("int", "odd"):
                    out[name] = W.IntSlider(value=int(v), min=lo, max=hi, step=1, description=desc)
                else:
                    out[name] = W.FloatSlider(value=float(v), min=lo, max=hi, step=step, description=desc)
        for name, w in out.items():
            w.observe(lambda change, name=name: self._moved(name, change["new"]), names="value")
        return out

    def _moved(self, name: str, value) -> None:
        if name in ("median_px", "open_px", "close_px") and value % 2 == 0 and value > 0:
            value += 1  # odd windows
        if self.values.get(name) == value:
            return
        self.values[name] = value
        self.update()

    def widget(self):
        """The tuner as one ipywidgets box: the image (upload or path), the grouped options,
        the segmented image and its figures, and an export button."""
        import ipywidgets as W

        if self._widgets is None:
            self._widgets = self._make_widgets()
            self._out = W.Output()
        upload = W.FileUpload(accept="image/*", multiple=False, description="your image")
        upload_truth = W.FileUpload(accept="image/*", multiple=False, description="truth mask")
        path = W.Text(placeholder="or a path: frames/f001.tif", description="path")
        load = W.Button(description="load")
        save_to = W.Text(value="tuned.json", description="export to")
        save = W.Button(description="export")
        status = W.HTML()

        def decode(item):
            import cv2

            buf = np.frombuffer(bytes(item["content"]), np.uint8)
            img = cv2.imdecode(buf, cv2.IMREAD_UNCHANGED)
            if img is None:
                raise ValueError(f"could not read {item['name']} as an image")
            return img[..., ::-1].copy() if img.ndim == 3 and img.shape[2] == 3 else img

        def guarded(fn):
            def run(*args):
                try:
                    fn(*args)
                except (OSError, ValueError, TypeError) as exc:
                    status.value = f"<b>{exc}</b>"
            return run

        upload.observe(guarded(lambda c: c["new"] and self.set_image(decode(c["new"][0]), name=c["new"][0]["name"])),
                       names="value")
        upload_truth.observe(guarded(lambda c: c["new"] and self.set_truth(decode(c["new"][0]))), names="value")
        load.on_click(guarded(lambda _: self.set_image(path.value.strip())))
        save.on_click(guarded(lambda _: setattr(status, "value", f"written: {self.export(save_to.value)}")))
        groups = W.Accordion(children=[W.VBox([self._widgets[k] for k in keys if k in self._widgets])
                                       for keys in TUNER_GROUPS.values()])
        for i, title in enumerate(TUNER_GROUPS):
            groups.set_title(i, title)
        groups.selected_index = 3
        self._draw()
        return W.VBox([W.HBox([upload, upload_truth]), W.HBox([path, load]),
                       W.HBox([groups, self._out]), W.HBox([save_to, save]), status])

    def _ipython_display_(self):
        from IPython.display import display

        display(self.widget())

    def _draw(self) -> None:
        if self._out is None:
            return
        import matplotlib.pyplot as plt

        from .imaging import plot_segmentation

        with self._out:
            self._out.clear_output(wait=True)
            r = self.result or {}
            if "segmentation" in r:
                fig, ax = plt.subplots(figsize=(5.5, 5.5))
                shown = self.image if self.image.dtype == np.uint8 else \
                    np.clip(self.image / (257.0 if self.image.dtype == np.uint16 else 1.0), 0, 255).astype(np.uint8)
                plot_segmentation(shown, r["segmentation"], ax=ax, truth=self.truth, title=self.summary())
                plt.show()
            else:
                print(self.summary())
