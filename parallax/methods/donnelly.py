"""``donnelly``: sphere tracing through a Euclidean distance map (Donnelly, GPU Gems 2, ch. 8, 2005).

A 3-D map over the relief volume stores at every voxel the distance to the nearest solid point
(:mod:`parallax.bakers.euclidean`); the ray steps ``t += dist(P(t))``.  The kernel,
``_distance_trace.pyx``, is shared with ``refined``: the two methods differ only in their data.

Parameters
----------

==============  ===============  =============  ====================================================
name            type             default        meaning
==============  ===============  =============  ====================================================
``map_size``    [int, int, int]  "auto"         voxels ``[W, H, D]`` of the map; ``"auto"``: voxels
                or str                          of one texel (maps up to 256²) or two, layers as
                                                tall as a voxel is wide (4..64); ``"match"``: one
                                                voxel per texel, the same layers
``iterations``  int              16             the most map steps (``fixed``; a read of 0 ends
                                                them: the ray would not move) or the most finish
                                                steps (``adaptive``)
``finish``      int              32             ``fixed`` only: the most finish steps after the
                                                map steps (0: none, Donnelly's original)
``stop``        str              "fixed"        ``"fixed"``: ``iterations`` map steps, no early
                                                exit (as a GPU runs it), then the finish;
                                                ``"adaptive"``: finish steps until the ray is
                                                ``tolerance`` texels above the surface or on it
``tolerance``   float            0.25           texels above the surface that end a finish; > 0
``storage``     str              "uint8"        ``"uint8"`` (rounded down, range ``depth``) or
                                                ``"float32"``
``safe``        bool             true           the exact box-distance map, read nearest;
                                                ``false``: Donnelly's textbook map (distances
                                                between voxel centres, read trilinearly)
==============  ===============  =============  ====================================================

Example scene snippet (a material's ``parallax`` table, ``docs/scenes.md``)::

    [materials.bricks]
    albedo = "textures/bricks_ambientcg/Bricks076C_diffuse.png"
    height = "textures/bricks_ambientcg/Bricks076C_height.png"
    depth = 0.08
    parallax = { method = "donnelly", iterations = 16, finish = 32 }

Cost model: ``iterations`` = map steps plus finish steps; ``map_fetches`` = one map read per step
(a read touches one voxel, nearest, for the safe map; eight, trilinear, for the textbook one); ``height_fetches`` = one
bilinear read per finish step (the map-independent stopping test and the exact in-cell step share
it).  Every descending ray reports a hit (the relief has a floor): its answer after the budget.
The bake (``prepare``) goes through the on-disk cache (:mod:`parallax.bakers.cache`).
"""

from __future__ import annotations

from dataclasses import dataclass, field

from ..heightfield import HeightField
from ..registry import register
from ._distance_common import STOP_MODES, STORAGES, DistanceMapMethod, check_common, kernel_maps, normalise_map_size

__all__ = ["DonnellyParallax"]


@register("donnelly")
class DonnellyParallax(DistanceMapMethod):
    """Sphere tracing through the Euclidean distance map."""

    @dataclass(frozen=True)
    class Params:
        """See the module docstring's parameter table."""

        map_size: tuple | str = field(default="auto", metadata={"validate": normalise_map_size})
        iterations: int = field(default=16, metadata={"min": 1, "max": 100_000})
        finish: int = field(default=32, metadata={"min": 0, "max": 100_000})
        stop: str = field(default="fixed", metadata={"choices": STOP_MODES})
        tolerance: float = field(default=0.25, metadata={"gt": 0.0})
        storage: str = field(default="uint8", metadata={"choices": STORAGES})
        safe: bool = True

        def __post_init__(self):
            check_common(self)

    def prepare(self, heightfield: HeightField):
        return kernel_maps(self.euclidean_map(heightfield))
