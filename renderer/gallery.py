"""The README's gallery: every bundled scene rendered at its own size, then scaled to a thumbnail.

    python -m renderer.gallery                     # every bundled scene: scenes/bench.toml -> docs/gallery/bench.png, ...
    python -m renderer.gallery --scenes bench,rock # a subset

Each scene renders exactly as ``raster render scenes/bench.toml -o bench.png`` renders it (no counters,
the scene's own method and thread count); the frame is then reduced to :data:`THUMB_WIDTH` pixels
wide (the height keeps the aspect) by Pillow's Lanczos filter, which Pillow (imageio's PNG backend)
already brings.  The thumbnails are documentation, not test references: the scenes' full-size PNGs
are what the image checks compare.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
from PIL import Image

from raster.io import write_png

from .pipeline import render_scene

ROOT = Path(__file__).resolve().parent.parent
SCENES = ROOT / "scenes"
GALLERY = ROOT / "docs" / "gallery"
#: Thumbnail width in pixels.
THUMB_WIDTH = 320


def thumbnail(frame: np.ndarray, width: int = THUMB_WIDTH) -> np.ndarray:
    """``frame`` (H, W, 3) uint8 scaled to ``width`` pixels wide (Lanczos), the aspect kept."""
    if frame.ndim != 3 or frame.shape[2] != 3 or frame.dtype != np.uint8:
        raise ValueError(f"thumbnail: expected an (H, W, 3) uint8 frame, got {frame.shape} {frame.dtype}")
    height = max(1, round(frame.shape[0] * width / frame.shape[1]))
    return np.asarray(Image.fromarray(frame).resize((width, height), Image.LANCZOS))


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description="Render the README's gallery (a thumbnail of every bundled scene).")
    parser.add_argument("--scenes", help="comma-separated scene names (file stems); default: every bundled scene")
    args = parser.parse_args(argv)
    names = sorted(p.stem for p in SCENES.glob("*.toml"))
    if args.scenes:
        wanted = [n.strip() for n in args.scenes.split(",") if n.strip()]
        unknown = sorted(set(wanted) - set(names))
        if unknown:
            parser.error(f"--scenes: no scene file scenes/NAME.toml for {', '.join(unknown)} "
                         f"(bundled: {', '.join(names)})")
        names = wanted
    GALLERY.mkdir(parents=True, exist_ok=True)
    for name in names:
        result = render_scene(SCENES / f"{name}.toml", counters=False)
        out = GALLERY / f"{name}.png"
        write_png(out, thumbnail(result.srgb8()), what="gallery thumbnail")
        print(f"wrote {out.relative_to(ROOT)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
