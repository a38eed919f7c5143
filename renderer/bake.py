"""``raster bake`` and ``raster inspect``: distance maps from the command line.

``raster bake HEIGHTMAP --method M -o MAP`` bakes one distance map with the bakers of
:mod:`parallax.bakers` and writes it atomically (:mod:`raster.outputs`; the name must end in
``.npz``):

* ``--method donnelly``: the Euclidean map (:func:`parallax.bakers.euclidean.bake_euclidean`), the
  map ``donnelly`` traces and every ``refined`` ray's fallback;
* ``--method refined``: the paper's refined map over the hemisphere (``omega = "hemisphere"``,
  :func:`parallax.bakers.refined.bake_refined`; ``--directions``, ``--max-angle``);
* ``--method cone``: one direction bin of ``refined`` (``omega = "cone"`` or one bin of ``"auto"``,
  :func:`parallax.bakers.cone.bake_cone`): the view directions within ``--bin-angle`` degrees of
  ``--axis`` (a tangent-space view direction, eye to fragment, ``z < 0``).

``--size`` is ``auto`` (the methods' default resolution policy), ``match`` (one voxel per texel) or
``W,H,D``; ``--storage`` ``uint8`` (the default) or ``float32``; ``--textbook`` bakes Donnelly's
textbook construction (``safe = false``; ``donnelly`` and ``refined`` only).  The same parameters
give the same map as the methods bake (and cache).

``raster inspect MAP`` prints what a baked map holds: kind, size, storage, memory, bake time, the
bake parameters, the value ranges and the map's extra figures (how it is read, a bin's axis and
half-angle, its mean gain over the Euclidean map, ...).
"""

from __future__ import annotations

import argparse
import math
import time
from pathlib import Path

import numpy as np

import parallax
from parallax.bakers.cone import bake_cone
from parallax.bakers.distance_map import STORAGES, DistanceMap
from parallax.bakers.euclidean import bake_euclidean
from parallax.bakers.refined import bake_refined
from parallax.methods._distance_common import normalise_map_size
from parallax.methods.refined import RefinedParallax, normalise_axis
from raster.outputs import OutputSet
from raster.text import one_line

from .cli_common import UsageError, check_output, positive_int

__all__ = ["add_commands", "KINDS"]

#: ``--method`` -> the kind of map it bakes.
KINDS = {"donnelly": "euclidean", "refined": "refined", "cone": "cone"}
#: What each kind is (``raster inspect``).
KIND_NAMES = {
    "euclidean": "Euclidean distance map (donnelly; every refined ray's fallback)",
    "refined": "refined map over the hemisphere (the paper's; refined, omega = \"hemisphere\")",
    "cone": "direction-bin map (refined, omega = \"cone\" or one bin of \"auto\")",
}


def _refined_defaults():
    """``refined``'s parameter defaults: those of the options that only some methods take."""
    return RefinedParallax.Params()


def _size_arg(text: str):
    """``auto``, ``match`` or ``W,H,D`` (``WxHxD``), at most 2^28 voxels."""
    word = text.strip().lower()
    if word in ("auto", "match"):
        return word
    parts = word.replace("x", ",").split(",")
    try:
        size = tuple(int(p) for p in parts)
    except ValueError:
        size = None
    if size is None or len(size) != 3:
        raise argparse.ArgumentTypeError(f"{text!r} is not auto, match or W,H,D (e.g. 256,256,16)")
    try:
        return normalise_map_size(size)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(f"{text!r}: {exc}") from None


def _axis_arg(text: str):
    """Three numbers ``X,Y,Z``, a descending direction (``z < 0``)."""
    try:
        values = [float(p) for p in text.split(",")]
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not X,Y,Z (e.g. 0,-0.5,-0.87)") from None
    try:
        return normalise_axis(values)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def _float_in(lo: float, hi: float, lo_open: bool):
    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
        low_ok = value > lo if lo_open else value >= lo
        if not (low_ok and value <= hi and math.isfinite(value)):
            raise argparse.ArgumentTypeError(f"{text!r} must be in {'(' if lo_open else '['}{lo:g}, {hi:g}]")
        return value

    return parse


def _bake(args) -> int:
    only = {"directions": "refined", "max_angle": "refined", "axis": "cone", "bin_angle": "cone"}
    for name, method in only.items():
        if getattr(args, name) is not None and args.method != method:
            raise UsageError(f"--{name.replace('_', '-')} applies to --method {method} only")
    if args.textbook and args.method == "cone":
        raise UsageError("--textbook applies to --method donnelly and refined only (a bin map is always safe)")
    with OutputSet() as outputs:  # checked now, before the bake; written whole at the end
        map_out = check_output(outputs, args.output, "npz", "distance map")
        if not (args.depth > 0 and math.isfinite(args.depth)):
            raise UsageError(f"--depth must be a positive finite number, got {args.depth!r}")
        hf = parallax.HeightField.from_image(args.heightmap, args.depth, args.addressing, invert=args.invert)
        safe = not args.textbook
        d = _refined_defaults()
        t0 = time.perf_counter()
        if args.method == "donnelly":
            dm = bake_euclidean(hf, args.size, args.storage, safe, args.threads)
        elif args.method == "refined":
            dm = bake_refined(hf, args.size, args.storage, safe,
                              d.directions if args.directions is None else args.directions,
                              d.max_angle if args.max_angle is None else args.max_angle, args.threads, progress=None)
        else:
            dm = bake_cone(hf, d.axis if args.axis is None else args.axis,
                           d.bin_angle if args.bin_angle is None else args.bin_angle, args.size, args.storage,
                           args.threads)
        map_out.write(dm.to_bytes())
    D, H, W = dm.shape
    print(f"wrote {args.output}: {dm.kind} map, {W} x {H} x {D} voxels, {dm.values.dtype}, "
          f"{dm.nbytes / 2**20:.2f} MiB, baked in {dm.bake_seconds:.2f} s ({time.perf_counter() - t0:.2f} s in all)")
    return 0


def _value(v) -> str:
    """A parameter or extra value, short: floats to 6 significant digits, lists element-wise."""
    if isinstance(v, bool) or v is None:
        return str(v)
    if isinstance(v, float):
        return f"{v:.6g}"
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{k}: {_value(x)}" for k, x in v.items()) + "}"
    return str(v)


def _inspect(args) -> int:
    path = Path(args.map)
    if not path.is_file():
        raise UsageError(f"{path}: distance map not found")
    try:
        dm = DistanceMap.load(path)
    except (ValueError, KeyError, TypeError) as exc:
        raise UsageError(f"{path}: {one_line(exc)}") from None
    values = dm.values
    if values.ndim != 3 or values.size == 0:
        raise UsageError(f"{path}: not a distance map (values of shape {values.shape})")
    D, H, W = dm.shape
    dist = dm.distances()
    if values.dtype == np.uint8:
        coding = "q = floor(255 sqrt(distance / range)), read as q^2 x scale, rounded down"
    else:
        coding = "the distance itself, rounded toward zero"
    print(f"file           {path} ({path.stat().st_size / 2**20:.2f} MiB on disk)")
    print(f"kind           {dm.kind}" + (f": {KIND_NAMES[dm.kind]}" if dm.kind in KIND_NAMES else ""))
    print(f"size           {W} x {H} x {D} voxels (u x v x w)")
    print(f"storage        {values.dtype} ({coding})")
    print(f"memory         {dm.nbytes / 2**20:.2f} MiB")
    print(f"bake time      {dm.bake_seconds:.2f} s")
    print("parameters     " + (", ".join(f"{k}={_value(v)}" for k, v in dm.params.items()) or "none"))
    lo, hi = (_value(float(x)) if values.dtype.kind == "f" else str(int(x)) for x in (values.min(), values.max()))
    print(f"stored values  min {lo}  max {hi}  (scale {dm.scale:.6g} texture units)")
    print(f"distances      min {dist.min():.6g}  mean {dist.mean():.6g}  max {dist.max():.6g}  (texture units)")
    print(f"zero voxels    {100.0 * np.mean(dist == 0):.1f} % (inside the solid or touching it)")
    print(f"height field   sha256 {dm.heightfield_digest[:16]}...")
    print("extra          " + (", ".join(f"{k}={_value(v)}" for k, v in dm.extra.items()) or "none"))
    return 0


def add_commands(sub) -> None:
    defaults = _refined_defaults()
    bk = sub.add_parser("bake", help="bake a distance map (donnelly's Euclidean map, the paper's refined map or one "
                                     "refined direction bin) from a height map")
    bk.add_argument("heightmap", type=Path, help="8/16-bit grey height image (white = high)")
    bk.add_argument("--method", required=True, choices=tuple(KINDS),
                    help="donnelly: the Euclidean map; refined: the paper's map (omega = hemisphere); "
                         "cone: one direction bin (--axis, --bin-angle)")
    bk.add_argument("-o", "--output", required=True, type=Path, help="distance map file to write (.npz)")
    bk.add_argument("--depth", type=float, default=0.05, help="relief depth in texture units (default 0.05)")
    bk.add_argument("--addressing", choices=("repeat", "clamp"), default="repeat")
    bk.add_argument("--invert", action="store_true", help="the image is a depth map (white = deep)")
    bk.add_argument("--size", type=_size_arg, default="auto", metavar="auto|match|W,H,D",
                    help="voxels: auto (the methods' default: one-texel voxels up to 256 texels a side, else two; "
                         "layers about as tall as a voxel is wide), match (one voxel per texel) or W,H,D")
    bk.add_argument("--storage", choices=STORAGES, default="uint8", help="default uint8")
    bk.add_argument("--textbook", action="store_true",
                    help="Donnelly's textbook construction (safe = false; donnelly and refined only)")
    bk.add_argument("--directions", type=positive_int, default=None,
                    help=f"refined: view directions sampled (default {defaults.directions})")
    bk.add_argument("--max-angle", type=_float_in(0.0, 89.0, False), default=None,
                    help=f"refined: widest view angle from the normal, degrees (default {defaults.max_angle:g})")
    bk.add_argument("--axis", type=_axis_arg, default=None, metavar="X,Y,Z",
                    help="cone: the bin's axis, a tangent-space view direction, eye to fragment, z < 0 "
                         f"(default {','.join(f'{x:g}' for x in defaults.axis)})")
    bk.add_argument("--bin-angle", type=_float_in(0.0, 45.0, True), default=None, metavar="DEG",
                    help=f"cone: the bin's half-angle in degrees, in (0, 45] (default {defaults.bin_angle:g})")
    bk.add_argument("--threads", type=positive_int, default=None)
    bk.set_defaults(run=_bake)

    ins = sub.add_parser("inspect", help="print what a baked distance map holds")
    ins.add_argument("map", type=Path)
    ins.set_defaults(run=_inspect)
