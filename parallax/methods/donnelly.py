"""``donnelly``: sphere tracing through a Euclidean distance map (Donnelly, GPU Gems 2, ch. 8, 2005).

A 3-D map over the relief volume stores at every voxel the distance to the nearest solid point
(:mod:`parallax.bakers.euclidean`); the ray steps by it (read nearest, to where it leaves the voxel
and then the voxel's value: every point of the voxel is at least that far from the solid).  The kernel,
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

Example scene snippet (a material's ``method`` and ``params``, ``docs/scenes.md``)::

    [materials.bricks]
    albedo = "textures/bricks_ambientcg/Bricks076C_diffuse.png"
    height = "textures/bricks_ambientcg/Bricks076C_height.png"
    depth = 0.08
    method = "donnelly"
    params = { iterations = 16, finish = 32 }

Cost model: ``iterations`` = map steps plus finish steps; ``map_fetches`` = one map read per step
(a read touches one voxel, nearest, for the safe map; eight, trilinear, for the textbook one), and
one more per finish step, of the block maximum (one value of a 2-D array of a quarter of the height
map's texels: the finish's block step); ``height_fetches`` = one bilinear read per finish step (the
map-independent stopping test and the exact in-cell step share it).  Every descending ray reports a hit (the relief has a floor): its answer after the budget.
The bake (``prepare``) goes through the on-disk cache (:mod:`parallax.bakers.cache`).
"""

from __future__ import annotations

from dataclasses import dataclass, field

from raster import limits

from ..heightfield import HeightField
from ..method import SweepPoint
from ..registry import register
from ._distance_common import (STOP_MODES, STORAGES, DistanceMapMethod, check_common, finish_block_maxima, kernel_maps,
                               normalise_map_size)

__all__ = ["DonnellyParallax"]


@register("donnelly")
class DonnellyParallax(DistanceMapMethod):
    """Sphere tracing through the Euclidean distance map."""

    display_name = "Donnelly (Euclidean distance map)"
    colour = "tab:orange"
    smoke_params = {"map_size": [32, 32, 8]}  # a smoke run must not bake full-resolution maps
    mode_styles = {**DistanceMapMethod.mode_styles, "textbook-fixed": ("P", (0, (1, 3))),
                   "textbook-adaptive": ("X", (0, (5, 2, 1, 2)))}
    #: Donnelly's original (textbook, ``safe = false``) map, ``map_xy`` texels by this many layers
    #: (Donnelly's 256 x 256 x 16 with the default ``map_xy``), kept to compare against a GPU port:
    #: ``textbook-fixed`` (no finish) and ``textbook-adaptive``.
    TEXTBOOK_LAYERS = 16
    SWEEP_TEXTBOOK_ITERATIONS = (4, 16, 64)
    SWEEP_TEXTBOOK_TOLERANCES = (1.0, 0.25)

    @classmethod
    def sweep(cls, quick: bool = False, map_xy=(256, 256)) -> list[SweepPoint]:
        size = [int(map_xy[0]), int(map_xy[1]), cls.TEXTBOOK_LAYERS]
        out = super().sweep(quick, map_xy)
        out += [SweepPoint(cls.name, "textbook-fixed", "iterations", k,
                           {"map_size": size, "iterations": k, "stop": "fixed", "finish": 0, "safe": False})
                for k in ((16,) if quick else cls.SWEEP_TEXTBOOK_ITERATIONS)]
        out += [SweepPoint(cls.name, "textbook-adaptive", "tolerance", tol,
                           {"map_size": size, "iterations": cls.ADAPTIVE_STEPS, "stop": "adaptive", "tolerance": tol,
                            "safe": False})
                for tol in ((0.25,) if quick else cls.SWEEP_TEXTBOOK_TOLERANCES)]
        return out

    @dataclass(frozen=True)
    class Params:
        """See the module docstring's parameter table."""

        map_size: tuple | str = field(default="auto", metadata={"validate": normalise_map_size})
        iterations: int = field(default=16, metadata={"min": 1, "limit": ("MAX_STEPS", limits.MAX_STEPS)})
        finish: int = field(default=32, metadata={"min": 0, "limit": ("MAX_STEPS", limits.MAX_STEPS)})
        stop: str = field(default="fixed", metadata={"choices": STOP_MODES})
        tolerance: float = field(default=0.25, metadata={"gt": 0.0})
        storage: str = field(default="uint8", metadata={"choices": STORAGES})
        safe: bool = True

        def __post_init__(self):
            check_common(self)

    def prepare(self, heightfield: HeightField):
        return kernel_maps(finish_block_maxima(heightfield), self.euclidean_map(heightfield))
