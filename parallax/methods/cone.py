"""``cone``: cone step mapping (Dummer 2006) with cones that stay clear of the bilinear surface.

Per region of the height map (a bilinear cell, or ``map_scale x map_scale`` of them) a cone map
stores the ratio of the widest upward cone, apex at the surface under any point of the region, that
holds no relief (:mod:`parallax.bakers.cone_step`, which proves it; after Bán, Valasek, Bálint and
Vad, "Robust Cone Step Mapping", EGSR 2024, who show that Dummer's cones from texel-centre heights,
read bilinearly, are not safe).  The tracer steps to the cone's edge: the part of the ray inside a
free cone is free, so a step never passes the surface and the method needs no final search.  Cone
steps approach the surface geometrically; the finish (the distance tracer's exact in-cell step,
``parallax/methods/_cell_step.h``, called from ``_cone_finish.h``) lands on it.  The kernel,
``_cone_trace.pyx``, is shared with ``relaxed_cone``.

Reads: the cone map nearest (the region holding the point), the apex height bilinear (the surface
under the point).  ``safe = false`` is Dummer's textbook map instead: ratios between texel centres,
read bilinearly like the heights, no finish by default in the sweep; it steps through thin
features (``tests/parallax/test_cone_safety.py``).

Parameters
----------

==============  =====  =======  ===========================================================================
name            type   default  meaning
==============  =====  =======  ===========================================================================
``iterations``  int    16       cone steps (a fixed count, as a GPU runs it)
``finish``      int    32       the most finish steps after them: the exact step across the height-map cell
                                under the ray, or the cone step when longer; 0: Dummer's loop alone
``tolerance``   float  0.25     texels above the surface that end a finish; > 0
``map_scale``   int    1        cells (bilinear patches) per side of a cone-map region: 1 is one ratio per
                                cell; larger maps are smaller and their cones narrower (1 to 64)
``safe``        bool   true     the conservative cones of the bilinear surface, read nearest; ``false``:
                                Dummer's cones between texel centres, read bilinearly
==============  =====  =======  ===========================================================================

Example scene snippet (a material's ``method`` and ``params``, ``docs/scenes.md``)::

    [materials.bricks]
    albedo = "textures/bricks_ambientcg/Bricks076C_diffuse.png"
    height = "textures/bricks_ambientcg/Bricks076C_height.png"
    depth = 0.08
    method = "cone"
    params = { iterations = 16, finish = 32 }

Cost model: ``iterations`` = cone steps plus finish steps; each reads the surface under the point
(``height_fetches``: one bilinear read, the four texels of its cell, which the finish's in-cell test
uses too) and the cone map once (``map_fetches``; nearest, one value; the textbook map: four,
bilinear).  Every descending ray reports a hit (the relief has a floor): its answer after the
budget, never beyond the surface for the safe map.  The bake (``prepare``) goes through the on-disk
cache (:mod:`parallax.bakers.cache`), keyed by the heights and addressing, not the depth.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from raster import limits

from ..bakers.cone_step import CONSTRUCTIONS, cone_step_map
from ..heightfield import HeightField
from ..method import ParallaxMethod, RayBuffers, SweepPoint
from ..registry import register
from ._cone_trace import cone_trace

__all__ = ["ConeStepParallax", "ConeMapMethod", "MAX_MAP_SCALE"]

#: The largest ``map_scale``: a region of 64 x 64 cells (beyond it the cones are of little use).
MAX_MAP_SCALE = 64


class ConeMapMethod(ParallaxMethod):
    """What ``cone`` and ``relaxed_cone`` share: the bake through the cache and the kernel call."""

    # A ray's uv0 is read when its tile (cone) or chunk (relaxed) starts, and its answer, every
    # count included, is stored once it is done (``_cone_trace.pyx``).
    uv_in_place = True
    counts_assigned = True

    #: The construction of the map (``parallax.bakers.cone_step.CONSTRUCTIONS``) for these params.
    def construction(self) -> str:
        raise NotImplementedError

    def prepare(self, heightfield: HeightField):
        construction = self.construction()
        assert construction in CONSTRUCTIONS
        dm = cone_step_map(heightfield, construction, self.params.map_scale)
        return dm.values[0]

    def kernel_options(self) -> dict:
        raise NotImplementedError

    def run(self, prepared, heightfield: HeightField, rays: RayBuffers, num_threads: int) -> None:
        cone_trace(rays, heightfield, ratios=prepared, map_scale=self.params.map_scale,
                   num_threads=num_threads, **self.kernel_options())


@register("cone")
class ConeStepParallax(ConeMapMethod):
    """Cone step mapping through conservative cones (Dummer's with ``safe = false``)."""

    display_name = "cone step mapping (conservative cones)"
    colour = "tab:brown"
    mode_styles = {"fixed": ("o", "-"), "fixed-nofinish": ("^", ":"), "textbook": ("P", (0, (1, 3)))}
    #: A smoke run bakes a coarse map (8 x 8 cells a region): seconds become milliseconds.
    smoke_params = {"map_scale": 8}
    #: The knob a trade-off sweeps: ``iterations`` cone steps with the default finish (``fixed``),
    #: without it (``fixed-nofinish``, Dummer's loop on the safe map), and Dummer's textbook map
    #: (``textbook``: ``safe = false``, no finish).
    SWEEP_ITERATIONS = (2, 4, 8, 16, 32, 64)
    SWEEP_NOFINISH = (16, 64)
    SWEEP_TEXTBOOK = (16, 64)

    @dataclass(frozen=True)
    class Params:
        """See the module docstring's parameter table."""

        iterations: int = field(default=16, metadata={"min": 1, "limit": ("MAX_STEPS", limits.MAX_STEPS)})
        finish: int = field(default=32, metadata={"min": 0, "limit": ("MAX_STEPS", limits.MAX_STEPS)})
        tolerance: float = field(default=0.25, metadata={"gt": 0.0})
        map_scale: int = field(default=1, metadata={"min": 1, "max": MAX_MAP_SCALE})
        safe: bool = True

        def __post_init__(self):
            if not self.safe and self.map_scale != 1:
                raise ValueError(f"map_scale {self.map_scale} needs safe = true (Dummer's textbook map has one "
                                 "ratio per texel centre)")

    @classmethod
    def sweep(cls, quick: bool = False, map_xy=(256, 256)) -> list[SweepPoint]:
        m = cls.name
        out = [SweepPoint(m, "fixed", "iterations", k, {"iterations": k})
               for k in ((4, 16) if quick else cls.SWEEP_ITERATIONS)]
        out += [SweepPoint(m, "fixed-nofinish", "iterations", k, {"iterations": k, "finish": 0})
                for k in ((16,) if quick else cls.SWEEP_NOFINISH)]
        out += [SweepPoint(m, "textbook", "iterations", k, {"iterations": k, "finish": 0, "safe": False})
                for k in ((16,) if quick else cls.SWEEP_TEXTBOOK)]
        return out

    def construction(self) -> str:
        return "conservative" if self.params.safe else "dummer"

    def kernel_options(self) -> dict:
        p = self.params
        return {"mode": 0 if p.safe else 2, "iterations": p.iterations, "finish": p.finish, "binary_steps": 0,
                "tolerance": p.tolerance, "least_descent": 0.0}

    def record_capacity(self, heightfield: HeightField) -> int:
        """Every sampled point and the answer."""
        return self.params.iterations + self.params.finish + 2
