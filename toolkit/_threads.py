"""Running one step over many frames or frame pairs in threads, when the machine allows."""

from __future__ import annotations

import cv2

__all__ = ["in_threads"]


def in_threads(fn, items) -> list:
    """``[fn(x) for x in items]``, in as many threads as OpenCV may use (``cv2.getNumThreads()``:
    the machine's cores, or the one a trial worker is held to, where this is a plain loop). The
    steps run in OpenCV and numpy, which release the interpreter; the results come in order, so
    they are the loop's exactly."""
    from concurrent.futures import ThreadPoolExecutor

    items = list(items)
    n = min(len(items), max(1, cv2.getNumThreads()))
    if n <= 1:
        return [fn(x) for x in items]
    with ThreadPoolExecutor(n) as pool:
        return list(pool.map(fn, items))
