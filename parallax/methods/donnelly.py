"""``donnelly``: sphere tracing through a Euclidean distance map (Donnelly, GPU Gems 2, ch. 8, 2005).

A 3-D map over the relief volume stores at every voxel the distance to the nearest solid point
(:mod:`parallax.bakers.euclidean`); the ray steps ``t += dist(P(t))``.  The kernel,
``_distance_trace.pyx``, is shared with ``refined``: the two methods differ only in their data.

Parameters
----------

==============  ===============  =============  ====================================================
name            type             default        meaning
==============  ===============  =============  ====================================================
``map_size``    [int, int, int]  [256,256,16]   voxels ``[W, H, D]`` of the map, or ``"match"``: the
                or "match"                      height map's ``W x H`` with 16 layers
``iterations``  int              16             steps (``fixed``) or the most steps (``adaptive``)
``stop``        str              "fixed"        ``"fixed"``: exactly ``iterations`` steps, no early
                                                exit (as a GPU runs it); ``"adaptive"``: stop when
                                                the ray is ``tolerance`` texels above the surface
``tolerance``   float            0.25           texels; ``adaptive`` only; > 0
``storage``     str              "float32"      ``"float32"`` or ``"uint8"`` (rounded down; 1 MiB at
                                                256x256x16)
``safe``        bool             true           margin so that trilinear reads never overstate the
                                                distance; ``false``: Donnelly's textbook map
==============  ===============  =============  ====================================================

Example scene snippet::

    [materials.bricks.parallax]
    method = "donnelly"
    map_size = [256, 256, 16]
    iterations = 16
    stop = "fixed"
    storage = "uint8"

Cost model: ``iterations`` = loop iterations; ``map_fetches`` = one trilinear read per iteration;
``height_fetches`` = one bilinear read per iteration with ``stop = "adaptive"`` (the
map-independent stopping test and the exact in-cell step share it), none with ``"fixed"``.  Every
descending ray reports a hit (the relief has a floor): its answer after the budget.  The bake
(``prepare``) goes through the on-disk cache (:mod:`parallax.bakers.cache`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from ..heightfield import HeightField
from ..registry import register
from ._distance_common import STOP_MODES, STORAGES, DistanceMapMethod, check_common, kernel_maps

__all__ = ["DonnellyParallax"]


@register("donnelly")
class DonnellyParallax(DistanceMapMethod):
    """Sphere tracing through the Euclidean distance map."""

    @dataclass(frozen=True)
    class Params:
        """See the module docstring's parameter table."""

        map_size: tuple = (256, 256, 16)
        iterations: int = field(default=16, metadata={"min": 1, "max": 100_000})
        stop: str = field(default="fixed", metadata={"choices": STOP_MODES})
        tolerance: float = field(default=0.25, metadata={"gt": 0.0})
        storage: str = field(default="float32", metadata={"choices": STORAGES})
        safe: bool = True

        def __post_init__(self):
            check_common(self)

    def prepare(self, heightfield: HeightField):
        maps, scales = kernel_maps(self.euclidean_map(heightfield))
        return (maps, scales, math.inf)
