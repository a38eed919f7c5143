"""What ``donnelly`` and ``refined`` share: parameter checks, baking through the cache, the kernel call."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..bakers.cache import cached_bake
from raster import limits

from ..bakers.euclidean import bake_euclidean, check_voxels, euclidean_params, resolve_map_size
from ..heightfield import HeightField, block_grid, block_maxima
from ..vectors import unit_vector
from ..method import ParallaxMethod, RayBuffers, SweepPoint
from ._distance_trace import distance_trace

STOP_MODES = ("fixed", "adaptive")
STORAGES = ("float32", "uint8")
#: Most voxels one map may have: :data:`raster.limits.MAX_BAKE_VOXELS` (the bake's working arrays
#: must fit the memory budget, not only the map).
MAX_MAP_VOXELS = limits.MAX_BAKE_VOXELS


def normalise_map_size(value):
    """``"auto"``, ``"match"`` or a tuple of three positive ints (a TOML list is accepted); else
    ``ValueError``."""
    if isinstance(value, str):
        if value not in ("auto", "match"):
            raise ValueError(f"map_size must be 'auto', 'match' or [W, H, D], got {value!r}")
        return value
    if not isinstance(value, (list, tuple)) or len(value) != 3:
        raise ValueError(f"map_size must be 'auto', 'match' or three positive integers [W, H, D], got {value!r}")
    out = []
    for x in value:
        if isinstance(x, (bool, np.bool_)) or not isinstance(x, (int, np.integer)) or x < 1:
            raise ValueError(f"map_size must be 'auto', 'match' or three positive integers [W, H, D], got {value!r}")
        out.append(int(x))
    return check_voxels(tuple(out))


def check_common(params) -> None:
    object.__setattr__(params, "map_size", normalise_map_size(params.map_size))


#: The finish's blocks (``finish_block_maxima``) are ``2^BLOCK_SHIFT`` height cells a side: two, the width
#: of the default map's voxels on a large height map (larger blocks were measured to take more steps:
#: ``docs/performance.md``, "Distance maps, sixth session").
BLOCK_SHIFT = 1


def finish_block_maxima(heightfield: HeightField) -> np.ndarray:
    """The finish's block maxima of ``heightfield``: :func:`parallax.heightfield.block_maxima` over
    blocks of ``2^BLOCK_SHIFT`` cells (``parallax_block_step_f32`` in ``_distance_finish.h``)."""
    return block_maxima(heightfield.heights, heightfield.addressing == "repeat", BLOCK_SHIFT)


def block_maxima_nbytes(heightfield: HeightField) -> int:
    """Bytes of :func:`finish_block_maxima` for ``heightfield`` (float32), without computing them."""
    _, _, bw, bh = block_grid(heightfield.shape, heightfield.addressing == "repeat", BLOCK_SHIFT)
    return 4 * bw * bh


@dataclass
class KernelMaps:
    """What the kernel reads: ``values`` ``(M, D, H, W)`` (map 0 the Euclidean map, then the
    refined maps), one ``scale`` each, each refined map's cone (``axes`` (M, 3) unit, ``cos_half``
    (M,); row 0 unused), whether the maps are read trilinearly (textbook) or nearest (safe), and
    the height field's block maxima for the finish (:func:`finish_block_maxima`)."""

    values: np.ndarray
    scales: np.ndarray
    axes: np.ndarray
    cos_half: np.ndarray
    trilinear: bool
    block_max: np.ndarray

    @property
    def nbytes(self) -> int:
        return int(self.values.nbytes + self.block_max.nbytes)


def kernel_maps(block_max: np.ndarray, euclidean, refined=()) -> KernelMaps:
    """Stack ``euclidean`` and the ``(map, axis, half_angle_deg)`` triples of ``refined`` into one
    array, so the kernel picks a ray's map by an offset; with the height field's block maxima
    (:func:`finish_block_maxima`, computed once per height field by the caller)."""
    maps = [euclidean] + [m for m, _, _ in refined]
    first = euclidean.values
    if any(m.values.shape != first.shape or m.values.dtype != first.dtype for m in maps):
        raise ValueError("the Euclidean and refined maps must have the same shape and storage")
    shape = (len(maps),) + first.shape
    # 4 spare bytes after the data: the kernel reads uint8 voxels through 32-bit loads
    flat = np.zeros(int(np.prod(shape)) * first.itemsize + 4, dtype=np.uint8)
    values = flat[: flat.size - 4].view(first.dtype).reshape(shape)
    for k, m in enumerate(maps):
        values[k] = m.values
    axes = np.zeros((len(maps), 3))
    cos_half = np.full(len(maps), 2.0)  # row 0: never chosen
    for k, (_, axis, half) in enumerate(refined, start=1):
        a = unit_vector(axis)
        if a is None:
            raise ValueError(f"refined map {k}: its axis {axis!r} has no direction (zero or not finite)")
        axes[k] = a
        cos_half[k] = math.cos(math.radians(half))
    return KernelMaps(values, np.array([m.scale for m in maps], dtype=np.float64), axes, cos_half,
                      euclidean.extra.get("read") == "trilinear", block_max)


class DistanceMapMethod(ParallaxMethod):
    """Base of the two distance-map methods.  A subclass's :meth:`prepare` returns what
    :meth:`kernel_maps_for` turns into :class:`KernelMaps` for a batch of rays."""

    # A ray's uv0 is read when it enters a tile, and its answer, every count included, is stored
    # when it retires (``_distance_trace.pyx``).
    uv_in_place = True
    counts_assigned = True

    mode_styles = {"fixed": ("o", "-"), "fixed-nofinish": ("^", ":"), "adaptive": ("s", "--")}
    #: The knobs a trade-off sweeps, on maps of the resolution policy: ``fixed``, ``iterations`` map
    #: steps then the default finish; ``fixed-nofinish``, ``iterations`` with ``finish = 0`` (pure
    #: sphere tracing, Donnelly's loop on the new map); ``adaptive``, ``tolerance`` texels with
    #: ``stop = "adaptive"`` and at most :attr:`ADAPTIVE_STEPS` finish steps.
    SWEEP_ITERATIONS = (1, 2, 4, 8, 16, 32, 64)
    SWEEP_NOFINISH_ITERATIONS = (16, 64)
    SWEEP_TOLERANCES = (4.0, 2.0, 1.0, 0.5, 0.25, 0.1)
    QUICK_ITERATIONS = (4, 16)
    QUICK_TOLERANCES = (1.0, 0.25)
    #: The most finish steps of an adaptive point (every ray should stop well before).
    ADAPTIVE_STEPS = 256

    @classmethod
    def sweep(cls, quick: bool = False, map_xy=(256, 256)) -> list[SweepPoint]:
        m = cls.name
        out = [SweepPoint(m, "fixed", "iterations", k, {"iterations": k, "stop": "fixed"})
               for k in (cls.QUICK_ITERATIONS if quick else cls.SWEEP_ITERATIONS)]
        out += [SweepPoint(m, "fixed-nofinish", "iterations", k, {"iterations": k, "stop": "fixed", "finish": 0})
                for k in cls.SWEEP_NOFINISH_ITERATIONS]
        out += [SweepPoint(m, "adaptive", "tolerance", tol,
                           {"iterations": cls.ADAPTIVE_STEPS, "stop": "adaptive", "tolerance": tol})
                for tol in (cls.QUICK_TOLERANCES if quick else cls.SWEEP_TOLERANCES)]
        return out

    def euclidean_map(self, heightfield: HeightField, num_threads=None):
        p = self.params
        size = resolve_map_size(heightfield, p.map_size)
        key = euclidean_params(size, p.storage, p.safe)
        return cached_bake(heightfield, "euclidean", key, lambda: self.bake_euclidean_map(heightfield, size, num_threads))

    def bake_euclidean_map(self, heightfield: HeightField, size, num_threads=None):
        """The bake behind :meth:`euclidean_map` (on a cache miss); a subclass may keep by-products."""
        p = self.params
        return bake_euclidean(heightfield, size, p.storage, p.safe, num_threads)

    def record_capacity(self, heightfield: HeightField) -> int:
        """Every sampled point, the crossing and the answer."""
        p = self.params
        return p.iterations + (p.finish if p.stop == "fixed" else 0) + 2

    def kernel_maps_for(self, prepared, heightfield: HeightField, rays: RayBuffers, num_threads: int) -> KernelMaps:
        """The maps for these rays (the prepared ones; ``refined`` may pick bins from the rays)."""
        return prepared

    def run(self, prepared, heightfield: HeightField, rays: RayBuffers, num_threads: int) -> None:
        km = self.kernel_maps_for(prepared, heightfield, rays, num_threads)
        p = self.params
        adaptive = p.stop == "adaptive"
        distance_trace(rays, heightfield, maps=km.values, scales=km.scales, axes=km.axes, cos_half=km.cos_half,
                       trilinear=km.trilinear, block_max=km.block_max, block_shift=BLOCK_SHIFT, iterations=p.iterations, finish=0 if adaptive else p.finish,
                       adaptive=adaptive, tolerance=p.tolerance, num_threads=num_threads)
