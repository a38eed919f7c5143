"""``relaxed_cone``: relaxed cone stepping (Policarpo & Oliveira, GPU Gems 3, ch. 18, 2007), with
relaxed cones bounded on the bilinear surface.

A relaxed cone is wider than a free one: the ray may enter the relief inside it, but it never leaves
the relief again before the cone's edge, so the step that lands in the solid holds the first hit and a
binary search over that step finds it.  Policarpo's bake tests rays from the top of the relief through
texel centres; this one (:mod:`parallax.bakers.cone_step`, "The relaxed cone") keeps his condition
(rays from the top of the cone's axis) but bounds every cell where such a ray could leave the solid,
for every apex of the region, on the bilinear surface (the concern of Bán, Valasek, Bálint and Vad,
"Robust Cone Step Mapping", EGSR 2024).  It is not a safety guarantee for every ray: its error is
measured against ``exact`` (``tests/parallax/test_cone_methods.py``).  The kernel, ``_cone_trace.pyx``, is shared with ``cone``.

Reads: the cone map nearest (the region holding the point), the apex height bilinear (the surface
under the point), which is also the test of whether the point is in the solid.  A step is at least
the distance to where the ray leaves its height-map cell or descends to the surface's height under
it, whichever is first: near a slope that its cones cannot cross a ray would otherwise creep towards
it geometrically and never enter (the end of every step is tested, so this least step can only miss
a crossing inside one cell).  And a step descends at least ``LEAST_DESCENT`` (1/128) of the relief's
depth, as a 128-layer march would: over a flat stretch the cone steps shrink geometrically (each
covers about a third of the height left on the bench view), and this floor ends the approach once
the ray is that close (it can miss a crossing that a 128-layer march misses).  Once a ray is in the
solid its last step ``[lo, t]`` brackets the hit: ``binary_steps`` bisections halve it, and the
answer is where the ray's line through the bracket's ends, at their heights above the surface, meets
it (the linear step of parallax occlusion mapping; no fetch).

Parameters
----------

================  =====  =======  =========================================================================
name              type   default  meaning
================  =====  =======  =========================================================================
``iterations``    int    24       the most cone steps; a ray stops stepping at its first point in the solid
``binary_steps``  int    0        bisections of the last step once a ray is in the solid (0 to 64), before
                                  the linear step between the bracket's ends
``map_scale``     int    1        cells (bilinear patches) per side of a cone-map region (1 to 64)
================  =====  =======  =========================================================================

The defaults (2026-12-16, bench view, Bricks076C 1024 x 1024, ``benchmarks/test_cone_bench.py``):
mean hit error 0.48 texel with 8.4 cone steps on average; 24 steps because a ray costs its own steps
(the kernel's pool, ``_cone_trace.pyx``), so the budget only bounds the few that still creep.  One
bisection: 0.39 texel for one more height fetch per ray; the former defaults (16 steps, 6
bisections, the solid end as the answer) reached 0.98 texel with 14 fetches of the heights.

Example scene snippet (a material's ``method`` and ``params``, ``docs/scenes.md``)::

    [materials.bricks]
    albedo = "textures/bricks_ambientcg/Bricks076C_diffuse.png"
    height = "textures/bricks_ambientcg/Bricks076C_height.png"
    depth = 0.08
    method = "relaxed_cone"
    params = { iterations = 24, binary_steps = 1 }

Cost model: ``iterations`` = cone steps taken (each one bilinear height read, ``height_fetches``,
and one cone-map read, ``map_fetches``) plus bisections (one height read each).  A ray that has not
reached the solid after ``iterations`` steps answers its last point (above the surface).  Every
descending ray reports a hit.  The bake goes through the on-disk cache, keyed by the heights and
addressing, not the depth.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from raster import limits

from ..heightfield import HeightField
from ..method import SweepPoint
from ..registry import register
from .cone import MAX_MAP_SCALE, ConeMapMethod

__all__ = ["RelaxedConeParallax"]


@register("relaxed_cone")
class RelaxedConeParallax(ConeMapMethod):
    """Relaxed cone stepping with a final search of the last step (bisections, then the linear step)."""

    display_name = "relaxed cone stepping"
    colour = "tab:pink"
    mode_styles = {"fixed": ("o", "-"), "binary": ("s", "--")}
    smoke_params = {"map_scale": 8}
    #: The knobs a trade-off sweeps: ``iterations`` with the default bisections (``fixed``), and
    #: ``binary_steps`` at the default iterations (``binary``).
    SWEEP_ITERATIONS = (4, 8, 12, 16, 24, 32)
    SWEEP_BINARY = (0, 2, 4, 8)
    #: The least descent of a cone step, in w (a fraction of the relief's depth; module docstring).
    #: Bench view: 1/128 takes 8.4 steps at 0.48 texel, none 9.8 at 0.41, 1/64 7.8 at 0.66.
    LEAST_DESCENT = 1.0 / 128.0

    @dataclass(frozen=True)
    class Params:
        """See the module docstring's parameter table."""

        iterations: int = field(default=24, metadata={"min": 1, "limit": ("MAX_STEPS", limits.MAX_STEPS)})
        binary_steps: int = field(default=0, metadata={"min": 0, "max": 64})
        map_scale: int = field(default=1, metadata={"min": 1, "max": MAX_MAP_SCALE})

    @classmethod
    def sweep(cls, quick: bool = False, map_xy=(256, 256)) -> list[SweepPoint]:
        m = cls.name
        out = [SweepPoint(m, "fixed", "iterations", k, {"iterations": k})
               for k in ((8, 16) if quick else cls.SWEEP_ITERATIONS)]
        out += [SweepPoint(m, "binary", "binary_steps", b, {"binary_steps": b})
                for b in ((2, 8) if quick else cls.SWEEP_BINARY)]
        return out

    def construction(self) -> str:
        return "relaxed"

    def kernel_options(self) -> dict:
        p = self.params
        return {"mode": 1, "iterations": p.iterations, "finish": 0, "binary_steps": p.binary_steps,
                "tolerance": 0.25, "least_descent": self.LEAST_DESCENT}

    def record_capacity(self, heightfield: HeightField) -> int:
        """Every sampled point and the answer."""
        return self.params.iterations + self.params.binary_steps + 2
