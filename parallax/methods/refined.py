"""``refined``: Donnelly's sphere tracing through the refined distance map of Romanyuk, Dudnyk and
Romanyuk (2017).

The map (:mod:`parallax.bakers.refined`) stores at ``P`` the shortest distance to the surface along
the view directions ``Omega`` (within ``max_angle`` of the normal) that reach ``P`` unblocked, which
is at least the Euclidean distance.  The tracing loop is Donnelly's, unchanged — the same kernel,
``_distance_trace.pyx`` — only the data differ.  A ray whose direction lies outside ``Omega`` is
traced through the Euclidean map instead (so it stays correct); with ``clamp`` addressing, so is
any point outside the tile.

Parameters
----------

==============  ===============  =============  ====================================================
name            type             default        meaning
==============  ===============  =============  ====================================================
``map_size``    [int, int, int]  [256,256,16]   voxels ``[W, H, D]``, or ``"match"`` (height map's
                or "match"                      ``W x H``, 16 layers)
``iterations``  int              16             steps (``fixed``) or the most steps (``adaptive``)
``stop``        str              "fixed"        ``"fixed"`` or ``"adaptive"`` (as ``donnelly``)
``tolerance``   float            0.25           texels above the surface; ``adaptive`` only; > 0
``storage``     str              "float32"      ``"float32"`` or ``"uint8"`` (rounded down)
``safe``        bool             true           conservative construction (see the baker);
                                                ``false``: the textbook one, which overshoots
``directions``  int              256            direction samples of ``Omega`` (sunflower in slope
                                                space), >= 1
``max_angle``   float            70.0           degrees from the normal that ``Omega`` spans,
                                                in [0, 89]
==============  ===============  =============  ====================================================

Example scene snippet::

    [materials.rock.parallax]
    method = "refined"
    map_size = [256, 256, 16]
    stop = "adaptive"
    iterations = 64
    tolerance = 0.25
    directions = 256
    max_angle = 70

Cost model: as ``donnelly`` (one trilinear fetch per iteration, plus one bilinear fetch per
iteration with ``stop = "adaptive"``).  ``prepare`` bakes both the refined and the Euclidean map
(the fallback), through the on-disk cache.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from ..bakers.cache import cached_bake
from ..bakers.euclidean import resolve_map_size
from ..bakers.refined import bake_refined, refined_params
from ..heightfield import HeightField
from ..registry import register
from ._distance_common import DistanceMapMethod, kernel_maps
from .donnelly import DonnellyParallax

__all__ = ["RefinedParallax"]


@register("refined")
class RefinedParallax(DistanceMapMethod):
    """Sphere tracing through the refined (visibility-aware) distance map."""

    @dataclass(frozen=True)
    class Params(DonnellyParallax.Params):
        """See the module docstring's parameter table: donnelly's tracer parameters plus the bake's."""

        directions: int = field(default=256, metadata={"min": 1, "max": 65_536})
        max_angle: float = field(default=70.0, metadata={"min": 0.0, "max": 89.0})

    def refined_map(self, heightfield: HeightField, num_threads=None):
        p = self.params
        size = resolve_map_size(heightfield, p.map_size)
        key = refined_params(size, p.storage, p.safe, p.directions, p.max_angle)
        return cached_bake(
            heightfield,
            "refined",
            key,
            lambda: bake_refined(heightfield, size, p.storage, p.safe, p.directions, p.max_angle, num_threads),
        )

    def prepare(self, heightfield: HeightField):
        maps, scales = kernel_maps(self.refined_map(heightfield), self.euclidean_map(heightfield))
        return (maps, scales, math.tan(math.radians(self.params.max_angle)))
