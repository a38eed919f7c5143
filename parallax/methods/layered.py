"""``layered``: steep parallax (McGuire & McGuire 2005), parallax occlusion mapping (Tatarchuk 2006)
and relief mapping (Policarpo et al. 2005) — one linear search through equal layers, three endings.

The ray (unit view ``V``, eye to fragment, ``V.z < 0``) reaches height ``w`` at
``t = (1 - w) * depth / (-V.z)``, i.e. at ``uv = uv0 + (1 - w) * depth * V.xy / (-V.z)``.  The march
takes ``n = round(lerp(max_layers, min_layers, |V.z|))`` layers (clamped to
``[min_layers, max_layers]``: many layers at grazing views, few head-on) and samples the ray at
``w_k = 1 - k / n`` for ``k = 0, 1, ..., n``, stopping at the first sample inside the solid
(``w_k <= h(uv_k)``).  Since ``h >= 0`` the sample ``k = n`` (``w = 0``) always stops it, so every
descending ray hits.  Then:

* ``refine = "none"`` (steep parallax): that first sample is the answer;
* ``refine = "linear"`` (POM): the surface is taken as linear between the last two samples; the
  answer is where the ray segment between them crosses it, from their differences
  ``w - h`` (positive above, non-positive below) — no extra fetch;
* ``refine = "binary"`` (relief mapping): ``binary_steps`` bisections of the bracket between the last
  two samples; the answer is the bracket's end inside the solid.

A feature thinner than a layer can fall between two samples and is stepped through: the march only
sees heights at the samples (``tests/parallax/test_layered.py`` builds such a case).

Parameters
----------

================  ====  ========  ============================================================
name              type  default   meaning
================  ====  ========  ============================================================
``min_layers``    int   8         layers for a view along the normal (``|V.z| = 1``), >= 1
``max_layers``    int   32        layers at grazing views (``V.z -> 0``), >= ``min_layers``,
                                  at most ``raster.limits.MAX_LAYERS`` (1024)
``refine``        str   "linear"  ``"none"`` (steep), ``"linear"`` (POM) or ``"binary"`` (relief)
``binary_steps``  int   5         bisections with ``refine = "binary"``, >= 0
================  ====  ========  ============================================================

Example scene snippet (a material's ``method`` and ``params``, ``docs/scenes.md``)::

    [materials.bricks]
    height = "textures/bricks_ambientcg/Bricks076C_height.png"
    method = "layered"

    [materials.bricks.params]
    max_layers = 32
    refine = "linear"

Cost model: ``iterations`` = march samples + refinement steps (``linear`` counts one step, with no
fetch; ``binary`` counts one per bisection); ``height_fetches`` = every bilinear read (one per march
sample and one per bisection).  A ray stopped by its first sample (``w = 1`` already solid) is not
refined.  Results: ``uv``, ``w`` and ``t`` are those of the answer, a point of the ray.

Grazing views: nothing is clamped.  At ``V.z = -1e-9`` the samples lie ``~1e9 * depth`` texture
units away; the height map's addressing (wrap or clamp) reads them, and ``uv`` and ``t`` are large
but finite.  (Only a descent below ``1e-290`` per unit length, ``-V.z < 1e-290``, is taken as
``1e-290``, so that ``depth / (-V.z)`` stays a finite double; such a ray never gets anywhere.)  A ray that does not descend (``V.z >= 0`` or a zero view) follows the shared
convention: one fetch at ``uv0``, hit at ``t = 0`` iff ``h(uv0) = 1``, else a miss.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from raster import limits

from ..heightfield import HeightField
from ..method import ParallaxMethod, RayBuffers, SweepPoint
from ..registry import register
from ._layered import layered_kernel

__all__ = ["LayeredParallax", "REFINE_MODES"]

#: ``refine`` values, in the order of the kernel's enum.
REFINE_MODES = ("none", "linear", "binary")


@register("layered")
class LayeredParallax(ParallaxMethod):
    """Linear search through equal layers, then no / linear / binary refinement."""

    display_name = "layered (steep / POM / relief)"
    colour = "tab:blue"
    # The kernel copies a tile's uv0 in its set-up, writes the answers at the end, and assigns both
    # counts of every ray (the set-up's answer or the last loop's).
    uv_in_place = True
    counts_assigned = True
    mode_styles = {"none": ("v", ":"), "linear": ("o", "-"), "binary": ("s", "--")}
    #: The knob a trade-off sweeps: ``max_layers`` (with ``min_layers = max_layers / 4``, the
    #: defaults' ratio 8:32), for each ``refine`` mode.
    SWEEP_LAYERS = (4, 8, 16, 32, 64, 128, 256)
    QUICK_LAYERS = (4, 32)

    @classmethod
    def sweep(cls, quick: bool = False, map_xy=(256, 256)) -> list[SweepPoint]:
        return [SweepPoint(cls.name, refine, "max_layers", n, {"max_layers": n, "min_layers": max(1, n // 4),
                                                               "refine": refine})
                for refine in REFINE_MODES for n in (cls.QUICK_LAYERS if quick else cls.SWEEP_LAYERS)]

    @dataclass(frozen=True)
    class Params:
        """See the module docstring's parameter table."""

        min_layers: int = field(default=8, metadata={"min": 1, "limit": ("MAX_LAYERS", limits.MAX_LAYERS)})
        max_layers: int = field(default=32, metadata={"min": 1, "limit": ("MAX_LAYERS", limits.MAX_LAYERS)})
        refine: str = field(default="linear", metadata={"choices": REFINE_MODES})
        binary_steps: int = field(default=5, metadata={"min": 0, "max": 64})

        def __post_init__(self):
            # Each field is checked once, by its metadata (ParallaxMethod.from_params); only the
            # relation between two fields is checked here.
            if self.min_layers > self.max_layers:
                raise ValueError(
                    f"min_layers ({self.min_layers}) must not exceed max_layers ({self.max_layers})"
                )

    def record_capacity(self, heightfield: HeightField) -> int:
        """March samples (at most ``max_layers + 1``), bisections, and the refined answer."""
        p = self.params
        extra = {"none": 0, "linear": 1, "binary": p.binary_steps + 1}[p.refine]
        return p.max_layers + 1 + extra

    def run(self, prepared, heightfield: HeightField, rays: RayBuffers, num_threads: int) -> None:
        p = self.params
        layered_kernel(rays, heightfield, min_layers=p.min_layers, max_layers=p.max_layers,
                       refine=REFINE_MODES.index(p.refine), binary_steps=p.binary_steps, num_threads=num_threads)
