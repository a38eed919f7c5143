"""``refined``: Donnelly's sphere tracing through refined distance maps: the paper's (Romanyuk,
Dudnyk and Romanyuk, 2017) and direction-binned ones.

A refined map stores at ``P`` the shortest distance to the surface along the view directions that
the map is baked for, which is at least the Euclidean distance.  The tracing loop is Donnelly's,
unchanged — the same kernel, ``_distance_trace.pyx`` — only the data differ.  ``omega`` chooses the
directions:

* ``"hemisphere"`` — the paper's map: every direction within ``max_angle`` of the normal, with the
  paper's visibility rule (only directions that reach ``P`` unblocked count;
  :mod:`parallax.bakers.refined`).  On real relief it hardly differs from the Euclidean map.
* ``"cone"`` — one bin: the directions within ``bin_angle`` of ``axis`` (:mod:`parallax.bakers.cone`).
* ``"auto"`` — bins of ``bin_angle`` on a fixed lattice of directions, chosen to cover the rays being
  traced (at fragment level the material's tangent-space view vectors in the frame, at ray level the
  ``view`` array); each ray reads the bin that holds its direction.

A ray outside every bin reads the Euclidean map, and so does (with ``clamp`` addressing) any point
outside the tile, so every answer stays correct.

Parameters
----------

==============  ===============  =============  ====================================================
name            type             default        meaning
==============  ===============  =============  ====================================================
``map_size``    [int, int, int]  "auto"         as ``donnelly``
                or str
``iterations``  int              16             as ``donnelly``
``finish``      int              32             as ``donnelly``
``stop``        str              "fixed"        as ``donnelly``
``tolerance``   float            0.25           as ``donnelly``
``storage``     str              "uint8"        as ``donnelly`` (a bin map's uint8 range is 16
                                                depths)
``safe``        bool             true           ``false``: the paper's map built the textbook way
                                                (only with ``omega = "hemisphere"``)
``omega``       str              "auto"         ``"auto"``, ``"cone"`` or ``"hemisphere"``
``bin_angle``   float            10.0           half-angle (degrees) of a bin, in (0, 45]
``axis``        [float x 3]      [0, 0, -1]     ``"cone"``: the bin's axis, a tangent-space view
                                                direction (eye to fragment, ``z < 0``)
``max_bins``    int              32             ``"auto"``: the most bins one batch of rays may use
                                                (the most populous are kept)
``directions``  int              64             ``"hemisphere"``: direction samples of ``Omega``
                                                (at most ``raster.limits.MAX_DIRECTIONS``, 256)
``max_angle``   float            70.0           ``"hemisphere"``: degrees from the normal that
                                                ``Omega`` spans, in [0, 89]
==============  ===============  =============  ====================================================

Example scene snippet (a material's ``method`` and ``params``, ``docs/scenes.md``)::

    [materials.rock]
    albedo = "textures/rock_ambientcg/Rock20_diffuse.png"
    height = "textures/rock_ambientcg/Rock20_height.png"
    depth = 0.1
    method = "refined"
    params = { omega = "auto", bin_angle = 10, stop = "adaptive", iterations = 64 }

Cost model: as ``donnelly``.  ``prepare`` bakes the Euclidean map (every ray's fallback); the
refined maps are baked when first needed (a bin when a batch of rays first falls in it), all through
the on-disk cache.
"""

from __future__ import annotations

import hashlib
import time
from collections import OrderedDict
from dataclasses import dataclass, field

import numpy as np

from raster import limits

from ..bakers.cache import cached_bake
from ..bakers.cone import Bin, bake_cone, bin_sample, choose_bins, cone_params, lower_float32, patch_max_table
from ..bakers.euclidean import bake_euclidean, box_distances, map_grid, resolve_map_size
from ..bakers.refined import bake_refined, refined_params
from ..heightfield import HeightField
from ..method import RayBuffers, SweepPoint
from ..registry import register
from ..vectors import unit_vector
from ._distance_common import DistanceMapMethod, KernelMaps, finish_block_maxima, kernel_maps
from .donnelly import DonnellyParallax

__all__ = ["RefinedParallax", "OMEGAS"]

OMEGAS = ("auto", "cone", "hemisphere")
#: Bin sets whose stacked maps a method keeps in memory, the least recently used dropped first.  A
#: frame may trace its material more than once (the camera's rays, then each light's rays for a
#: self-shadowing effect), each batch with its own bins; with room for two sets, a scene with a
#: camera and two lights rebuilt its camera stack every frame (650 ms of a rock scene's stage).
#: Eight sets hold a camera and its lights with room to spare; a set of one bin costs two maps.
STACKS_KEPT = 8


def normalise_axis(value) -> tuple:
    """A finite, non-zero 3-vector that descends (``z < 0``), as a tuple of floats."""
    try:
        a = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"axis must be three numbers, got {value!r}") from None
    if a.shape != (3,) or unit_vector(a) is None or not a[2] < 0:
        raise ValueError(f"axis must be three finite numbers with z < 0 (a view direction, eye to fragment), got {value!r}")
    return tuple(float(x) for x in a)


@register("refined")
class RefinedParallax(DistanceMapMethod):
    """Sphere tracing through refined (direction-restricted) distance maps."""

    display_name = "refined (direction-restricted distance maps)"
    colour = "tab:green"
    smoke_params = {"map_size": [32, 32, 8]}  # a smoke run must not bake full-resolution maps
    mode_styles = {**DistanceMapMethod.mode_styles, "hemisphere-fixed": ("D", "-."),
                   "hemisphere-adaptive": ("d", (0, (3, 1, 1, 1, 1, 1)))}
    #: The paper's map (``omega = "hemisphere"``, its defaults) beside the bins of the default:
    #: ``hemisphere-fixed`` (16 map steps, the default finish) and ``hemisphere-adaptive`` (0.25 texel).
    HEMISPHERE_ITERATIONS = 16
    HEMISPHERE_TOLERANCE = 0.25

    @classmethod
    def sweep(cls, quick: bool = False, map_xy=(256, 256)) -> list[SweepPoint]:
        return super().sweep(quick, map_xy) + [
            SweepPoint(cls.name, "hemisphere-fixed", "iterations", cls.HEMISPHERE_ITERATIONS,
                       {"omega": "hemisphere", "iterations": cls.HEMISPHERE_ITERATIONS, "stop": "fixed"}),
            SweepPoint(cls.name, "hemisphere-adaptive", "tolerance", cls.HEMISPHERE_TOLERANCE,
                       {"omega": "hemisphere", "iterations": cls.ADAPTIVE_STEPS, "stop": "adaptive",
                        "tolerance": cls.HEMISPHERE_TOLERANCE}),
        ]

    @dataclass(frozen=True)
    class Params(DonnellyParallax.Params):
        """See the module docstring's parameter table: donnelly's tracer parameters plus the bake's."""

        omega: str = field(default="auto", metadata={"choices": OMEGAS})
        bin_angle: float = field(default=10.0, metadata={"gt": 0.0, "max": 45.0})
        axis: tuple = field(default=(0.0, 0.0, -1.0), metadata={"validate": normalise_axis})
        max_bins: int = field(default=32, metadata={"min": 1, "limit": ("MAX_BINS", limits.MAX_BINS)})
        directions: int = field(default=64, metadata={"min": 1, "limit": ("MAX_DIRECTIONS", limits.MAX_DIRECTIONS)})
        max_angle: float = field(default=70.0, metadata={"min": 0.0, "max": 89.0})

        def __post_init__(self):
            super().__post_init__()
            if not self.safe and self.omega != "hemisphere":
                raise ValueError("safe = false (the textbook construction) exists for omega = 'hemisphere' only")

    # -- maps -----------------------------------------------------------------------------------
    def refined_map(self, heightfield: HeightField, num_threads=None):
        """The paper's map over the hemisphere up to ``max_angle``."""
        p = self.params
        size = resolve_map_size(heightfield, p.map_size)
        key = refined_params(size, p.storage, p.safe, p.directions, p.max_angle)
        return cached_bake(heightfield, "refined", key, lambda: bake_refined(
            heightfield, size, p.storage, p.safe, p.directions, p.max_angle, num_threads))

    def bake_euclidean_map(self, heightfield: HeightField, size, num_threads=None):
        """As ``donnelly``'s, but with ``omega = "auto"`` the bake keeps its box distances for the
        bins baked right after it (one computation for both; :meth:`bin_maps` lets them go)."""
        p = self.params
        if not (p.safe and p.omega == "auto"):
            return super().bake_euclidean_map(heightfield, size, num_threads)
        start = time.perf_counter()
        box = box_distances(heightfield, map_grid(heightfield, size), num_threads)
        dm = bake_euclidean(heightfield, size, p.storage, p.safe, num_threads, box=box)
        dm.bake_seconds = time.perf_counter() - start  # the box distances included
        self._kept_box = (heightfield.digest(), size, lower_float32(box))
        return dm

    def bin_map(self, heightfield: HeightField, axis, half_angle: float, num_threads=None, inputs=None):
        """The map of the cone ``half_angle`` degrees around ``axis``; ``inputs``: a callable giving
        ``(box, table)``, the Euclidean box distances and the patch-maximum table, if a bake is
        needed (so several bins share one computation of each)."""
        p = self.params
        size = resolve_map_size(heightfield, p.map_size)
        key = cone_params(size, p.storage, unit_vector(axis), half_angle)

        def bake():
            box, table = inputs() if inputs else (None, None)
            return bake_cone(heightfield, axis, half_angle, size, p.storage, num_threads, box, table)

        return cached_bake(heightfield, "cone", key, bake)

    def prepare(self, heightfield: HeightField):
        p = self.params
        e = self.euclidean_map(heightfield)
        if p.omega == "hemisphere":
            return kernel_maps(finish_block_maxima(heightfield), e,
                               [(self.refined_map(heightfield), (0.0, 0.0, -1.0), p.max_angle)])
        if p.omega == "cone":
            return kernel_maps(finish_block_maxima(heightfield), e,
                               [(self.bin_map(heightfield, p.axis, p.bin_angle), p.axis, p.bin_angle)])
        # the block maxima once per height field, for every stack of bins it is traced with
        return {"euclidean": e, "block_max": finish_block_maxima(heightfield), "stacks": OrderedDict(),
                "choices": OrderedDict()}

    def kernel_maps_for(self, prepared, heightfield: HeightField, rays: RayBuffers, num_threads: int) -> KernelMaps:
        if isinstance(prepared, KernelMaps):
            return prepared
        bins = self._bins_of(prepared, rays.view)
        stacks = prepared["stacks"]
        if bins not in stacks:
            stacks[bins] = kernel_maps(prepared["block_max"], prepared["euclidean"],
                                       self.bin_maps(heightfield, bins, num_threads))
            while len(stacks) > STACKS_KEPT:
                stacks.popitem(last=False)
        stacks.move_to_end(bins)
        return stacks[bins]

    def _bins_of(self, prepared, view) -> tuple:
        """:func:`choose_bins` for ``view``, remembered by the bytes of the rays it looks at: a frame
        that traces the same rays again (a still camera, its lights) skips the choice, which costs
        more than a millisecond of NumPy per batch."""
        sample = np.ascontiguousarray(bin_sample(view))
        key = (sample.dtype.str, sample.shape, hashlib.blake2b(sample.tobytes(), digest_size=16).digest())
        choices = prepared["choices"]
        if key not in choices:
            choices[key] = tuple(choose_bins(sample, self.params.bin_angle, self.params.max_bins))
            while len(choices) > STACKS_KEPT:
                choices.popitem(last=False)
        choices.move_to_end(key)
        return choices[key]

    def bins_for(self, view) -> list[Bin]:
        """The bins ``omega = "auto"`` would choose for rays along ``view`` (N, 3)."""
        return choose_bins(np.asarray(view), self.params.bin_angle, self.params.max_bins)

    def bin_maps(self, heightfield: HeightField, bins, num_threads=None) -> list:
        """``(map, axis, half_angle)`` for each of ``bins``, from the cache or baked from one shared
        computation of the Euclidean box distances and of the patch-maximum table."""
        size = resolve_map_size(heightfield, self.params.map_size)
        kept = getattr(self, "_kept_box", None)
        box = kept[2] if kept is not None and kept[:2] == (heightfield.digest(), size) else None
        self._kept_box = None

        table = None

        def shared_inputs():
            nonlocal box, table
            if box is None:
                box = lower_float32(box_distances(heightfield, map_grid(heightfield, size), num_threads))
            if table is None:
                table = patch_max_table(heightfield)
            return box, table

        out = []
        for b in bins:
            axis = b.axis
            out.append((self.bin_map(heightfield, axis, b.half_angle, num_threads, shared_inputs), axis, b.half_angle))
        return out
