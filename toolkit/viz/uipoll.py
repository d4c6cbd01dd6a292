"""Widget clicks while a cell runs: a running cell holds the kernel, so a button's click waits
until it ends, unless the cell hands the kernel its pending events now and then
(jupyter-ui-poll)."""

from __future__ import annotations

import contextlib

__all__ = ["kernel_events"]


@contextlib.contextmanager
def kernel_events():
    """A context yielding ``poll(n)``: handle up to ``n`` pending widget events now (a no-op
    outside a Jupyter kernel)."""
    try:
        from IPython import get_ipython
        from jupyter_ui_poll import ui_events

        shell = get_ipython()
        in_kernel = shell is not None and hasattr(shell, "kernel")
    except ImportError:
        in_kernel = False
    if not in_kernel:
        yield lambda n: None
        return
    if not hasattr(shell.kernel, "do_one_iteration"):
        raise RuntimeError("this kernel cannot hand widget clicks to a running cell (ipykernel 7 removed "
                           "do_one_iteration, which jupyter-ui-poll needs): install 'ipykernel<7', as the "
                           "toolkit's requirements say, or run the work in a thread")
    with ui_events() as poll:
        yield poll
