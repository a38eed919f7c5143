"""``raster bake`` and ``raster inspect``: distance maps from the command line.

``raster bake HEIGHTMAP --method refined -o MAP`` bakes the map a distance method traces
(``donnelly``: the Euclidean map, ``refined``: the paper's refined map) with the bakers of
:mod:`parallax.bakers` and writes it atomically; ``raster inspect MAP`` prints what a baked map
holds (size, storage, bake parameters, value ranges, bake time).
"""

from __future__ import annotations

from pathlib import Path

__all__ = ["add_commands", "KINDS"]

#: ``--method`` -> (map kind, bakers module, bake function)
KINDS = {"donnelly": ("euclidean", "euclidean", "bake_euclidean"), "refined": ("refined", "refined", "bake_refined")}


def _bakers():
    import importlib

    import parallax.bakers  # noqa: F401

    return {name: importlib.import_module(f"parallax.bakers.{mod}") for name, (_, mod, _f) in KINDS.items()}


def _size3(text: str):
    import argparse

    parts = text.lower().replace("x", ",").split(",")
    try:
        w, h, d = (int(p) for p in parts)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not W,H,D (e.g. 256,256,16)") from None
    if min(w, h, d) < 1 or max(w, h, d) > 4096:
        raise argparse.ArgumentTypeError(f"{text!r}: each of W, H, D must be in 1..4096")
    return (w, h, d)


def _bake(args) -> int:
    import time

    import parallax

    from .cli import UsageError, _check_output

    _check_output(args.output, "distance map")
    if not args.depth > 0 or args.depth != args.depth or args.depth == float("inf"):
        raise UsageError(f"--depth must be a positive finite number, got {args.depth!r}")
    hf = parallax.HeightField.from_image(args.heightmap, args.depth, args.addressing, invert=args.invert)
    module = _bakers()[args.method]
    kind, _, func = KINDS[args.method]
    bake = getattr(module, func)
    kwargs = {"map_size": args.size, "storage": args.storage}
    if args.method == "refined":
        kwargs.update(directions=args.directions, max_angle=args.max_angle, num_threads=args.threads, progress=None)
    t0 = time.perf_counter()
    dm = bake(hf, **kwargs)
    dm.save(args.output)
    print(f"wrote {args.output}: {dm!r} ({time.perf_counter() - t0:.2f} s)")
    return 0


def _inspect(args) -> int:
    import numpy as np

    from parallax.bakers.distance_map import DistanceMap

    from .cli import UsageError

    path = Path(args.map)
    if not path.is_file():
        raise UsageError(f"{path}: distance map not found")
    try:
        dm = DistanceMap.load(path)
    except (ValueError, KeyError) as exc:
        raise UsageError(f"{path}: {' '.join(str(exc).split())}") from None
    D, H, W = dm.shape
    values = dm.values
    dist = dm.distances()
    print(f"file           {path} ({path.stat().st_size / 2**20:.2f} MiB on disk)")
    print(f"kind           {dm.kind}")
    print(f"size           {W} x {H} x {D} voxels (u x v x w), {values.dtype}, {dm.nbytes / 2**20:.2f} MiB")
    print(f"parameters     " + ", ".join(f"{k}={v}" for k, v in dm.params.items()))
    print(f"stored values  min {values.min()}  max {values.max()}  (scale {dm.scale:.6g} texture units per unit)")
    print(f"distances      min {dist.min():.6g}  mean {dist.mean():.6g}  max {dist.max():.6g}  (texture units)")
    print(f"zero voxels    {100.0 * np.mean(dist == 0):.1f} % (inside the solid or on the surface)")
    print(f"bake time      {dm.bake_seconds:.2f} s")
    print(f"height field   sha256 {dm.heightfield_digest[:16]}...")
    if dm.extra:
        print(f"extra          " + ", ".join(f"{k}={v}" for k, v in dm.extra.items()))
    return 0


def add_commands(sub, positive_int) -> None:
    bk = sub.add_parser("bake", help="bake a distance map (donnelly's Euclidean or the refined map) from a height map")
    bk.add_argument("heightmap", type=Path, help="8/16-bit grey height image (white = high)")
    bk.add_argument("--method", required=True, choices=tuple(KINDS), help="the method whose map to bake")
    bk.add_argument("-o", "--output", required=True, type=Path, help="distance map file to write (.npz)")
    bk.add_argument("--depth", type=float, default=0.05, help="relief depth in texture units (default 0.05)")
    bk.add_argument("--addressing", choices=("repeat", "clamp"), default="repeat")
    bk.add_argument("--invert", action="store_true", help="the image is a depth map (white = deep)")
    bk.add_argument("--size", type=_size3, default=(256, 256, 16), metavar="W,H,D", help="voxels (default 256,256,16)")
    bk.add_argument("--storage", choices=("float32", "uint8"), default="float32")
    bk.add_argument("--directions", type=positive_int, default=256, help="refined: view directions sampled")
    bk.add_argument("--max-angle", type=float, default=70.0, help="refined: widest view angle from -N, degrees")
    bk.add_argument("--threads", type=positive_int, default=None)
    bk.set_defaults(run=_bake)

    ins = sub.add_parser("inspect", help="print what a baked distance map holds")
    ins.add_argument("map", type=Path)
    ins.set_defaults(run=_inspect)
