"""Regenerate the sample data in data/ from the seeded default phantom.

Run: ``.venv/bin/python data/make_samples.py``. Everything it writes is deterministic.

- ``scan_default_3x3/``: a 3x3 SFE raster scan (4 mm spacing) of the default phantom on the
  simulated RAVEN II with the default error model (seed 0): PNG frames plus ``frames.json``
  with believed and true poses and intrinsics.
"""

from pathlib import Path

from toolkit.frames import save_frames
from toolkit.sim import World

HERE = Path(__file__).resolve().parent


def main():
    with World(seed=0) as world:
        frames = world.scan(n=3)
    out = save_frames(frames, HERE / "scan_default_3x3")
    print(f"wrote {len(frames)} frames to {out}")


if __name__ == "__main__":
    main()
