"""``python -m toolkit.imaging segment PATTERN --out DIR [--options FILE]``: segment your images.

Every image that ``PATTERN`` matches (a glob, a folder or a file: PNG, JPEG, TIFF 8 or 16 bit
and multi-page, or a video, every frame) is segmented with
:func:`toolkit.imaging.segment_fluorescence`, with the tuner's options file when given
(``--options``, see :mod:`toolkit.imaging.options`). It writes ``DIR/<image stem>_mask.png``
(0 and 255; ``<stem>_<frame>_mask.png`` for a file of several frames) and ``DIR/regions.csv``:
one row per region with its image, frame, label, area [px], T/B (smoothed red and
crosstalk-corrected) and centroid [px]. Exit status 0 when every image was segmented, 1 when
some could not be (each named, the rest written), 2 for a bad input (one line).
"""

from __future__ import annotations

import argparse
import csv
import sys
from pathlib import Path

import cv2
import numpy as np


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m toolkit.imaging", description=__doc__.split("\n\n")[0])
    sub = p.add_subparsers(dest="command", required=True)
    s = sub.add_parser("segment", help="segment fluorescence images into masks and a table of regions")
    s.add_argument("pattern", help="images: a glob ('frames/*.png'), a folder, a file or a video")
    s.add_argument("--out", required=True, type=Path, help="folder for the masks and regions.csv")
    s.add_argument("--options", type=Path, default=None, help="segmentation options (the tuner's JSON export)")
    s.add_argument("--quiet", action="store_true", help="no progress bar")
    return p


def _files(pattern: str) -> list[Path]:
    import glob

    from ..sensors.images import IMAGE_SUFFIXES, VIDEO_SUFFIXES

    p = Path(pattern)
    if p.is_dir():
        files = sorted(f for f in p.iterdir() if f.suffix.lower() in IMAGE_SUFFIXES + VIDEO_SUFFIXES)
    elif p.is_file():
        files = [p]
    else:
        files = sorted(Path(f) for f in glob.glob(pattern))
    if not files:
        raise FileNotFoundError(f"no image or video matches {pattern!r}")
    return files


def segment_command(args) -> int:
    from tqdm import tqdm

    from ..sensors.images import load_images
    from .options import segmentation_options
    from .segmentation import segment_fluorescence

    options = segmentation_options(args.options) if args.options is not None else None
    files = _files(args.pattern)
    try:
        args.out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ValueError(f"--out {args.out}: {exc.strerror or exc}") from None
    failed, bad_files = [], set()
    rows = []
    for f in tqdm(files, desc="segment", unit="file", disable=args.quiet):
        try:
            frames = load_images([f])
        except (OSError, ValueError) as exc:
            failed.append(f"{f}: {exc}")
            bad_files.add(f)
            continue
        for k, img in enumerate(frames):
            name = f.stem if len(frames) == 1 else f"{f.stem}_{k:04d}"
            try:
                seg = segment_fluorescence(img, options=options)
            except (TypeError, ValueError) as exc:
                failed.append(f"{f}{'' if len(frames) == 1 else f' frame {k}'}: {exc}")
                bad_files.add(f)
                continue
            if not cv2.imwrite(str(args.out / f"{name}_mask.png"), seg.mask.astype(np.uint8) * 255):
                raise ValueError(f"--out {args.out}: cannot write {name}_mask.png")
            for r in seg.regions:
                rows.append({"image": f.name, "frame": k, "region": r.label, "area_px": r.area_px,
                             "tb_ratio": round(float(r.tb_ratio), 4),
                             "tb_ratio_corrected": round(float(r.tb_ratio_corrected), 4),
                             "centroid_x": round(float(r.centroid[0]), 2), "centroid_y": round(float(r.centroid[1]), 2)})
    with open(args.out / "regions.csv", "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=["image", "frame", "region", "area_px", "tb_ratio", "tb_ratio_corrected",
                                           "centroid_x", "centroid_y"])
        w.writeheader()
        w.writerows(rows)
    print(f"{len(files) - len(bad_files)} of {len(files)} file(s) segmented: {len(rows)} "
          f"region(s); masks and regions.csv in {args.out}")
    for line in failed:
        print(f"not segmented: {line}", file=sys.stderr)
    return 1 if failed else 0


def main(argv=None) -> int:
    args = _parser().parse_args(argv)
    try:
        return segment_command(args)
    except (OSError, ValueError, TypeError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
