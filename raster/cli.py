"""The ``raster`` command line.

Every command prints errors as one line on stderr (naming the file, key or value) and exits with
code 2 on bad input; 0 on success.  Outputs are written atomically.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from . import __version__

__all__ = ["main", "bundled_scenes_dir"]


class UsageError(Exception):
    """Bad input detected by the command line itself."""


def bundled_scenes_dir() -> Path:
    """The repository's ``scenes/`` folder (the package is used from a source checkout)."""
    return Path(__file__).resolve().parent.parent / "scenes"


def _example(args) -> int:
    import numpy as np

    from . import Camera, DirectionalLight, Mesh, Texture, rasterize, shade, to_srgb8, write_png

    albedo_path = bundled_scenes_dir() / "textures" / "bricks_ambientcg" / "Bricks076C_diffuse.png"
    width, height = args.width, args.height
    cam = Camera(eye=(0.0, -0.9, 0.52), target=(0.0, 0.0, 0.0), up=(0, 0, 1), fov_y=30.0, aspect=width / height)
    t0 = time.perf_counter()
    tex = Texture.from_image(albedo_path)
    fr = rasterize(Mesh.plane(size=1.0), cam, width, height, attributes=("uv", "normal"), num_threads=args.threads)
    colour = shade(fr, tex, light=DirectionalLight(direction=(0.3, 0.5, -1.0)), ambient=0.15, num_threads=args.threads)
    image = to_srgb8(fr, colour, background=(0.02, 0.02, 0.03), num_threads=args.threads)
    write_png(args.output, image)
    print(f"wrote {args.output} ({width}x{height}, {fr.count} fragments, {1e3 * (time.perf_counter() - t0):.0f} ms)")
    return 0 if np.isfinite(colour).all() else 1


def _positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
    if value <= 0:
        raise argparse.ArgumentTypeError(f"{text!r} must be positive")
    return value


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="raster", description="Reference software rasterizer for parallax mapping.")
    parser.add_argument("--version", action="version", version=f"raster {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    ex = sub.add_parser("example", help="render the built-in example (a lit brick plane) to a PNG")
    ex.add_argument("-o", "--output", required=True, type=Path, help="PNG file to write")
    ex.add_argument("--width", type=_positive_int, default=960)
    ex.add_argument("--height", type=_positive_int, default=540)
    ex.add_argument("--threads", type=_positive_int, default=None, help="kernel threads (default: all cores)")
    ex.set_defaults(run=_example)
    return parser


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "run", None):
        parser.print_help(sys.stderr)
        return 2
    try:
        return args.run(args)
    except KeyboardInterrupt:
        print("raster: interrupted", file=sys.stderr)
        return 130
    except (UsageError, ValueError, TypeError, KeyError, OSError, MemoryError) as exc:
        print(f"raster {args.command}: error: {exc}", file=sys.stderr)
        return 2
