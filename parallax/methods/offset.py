"""``offset``: offset-limited parallax mapping (Kaneko et al. 2001; Welsh 2004).

One bilinear height fetch at the entry point ``uv0``, then one shift along the view direction:

* ``limit = true`` (Welsh's offset limiting, the default): ``uv1 = uv0 + (c - h(uv0)) * depth * V.xy``;
* ``limit = false`` (the paper's classic formula ``T1 = T0 + h * v_xy / v_z`` in this project's
  conventions): ``uv1 = uv0 + (c - h(uv0)) * depth * V.xy / (-V.z)``,

with ``c = 1`` (the reference plane is the polygon) or, with ``scale_bias = true``, ``c = 0.5``
(Welsh's scale-and-bias ``h * s + b`` with ``s = depth``, ``b = -s / 2``: the reference plane sits at
mid-depth, so the shift is centred and can point backwards where ``h > 0.5``).  ``V`` is the unit
tangent-space view vector (eye to fragment).

Parameters
----------

==============  ======  =======  ===============================================================
name            type    default  meaning
==============  ======  =======  ===============================================================
``limit``       bool    true     drop the ``1 / (-V.z)`` factor: the shift never exceeds the relief
                                 depth and stays stable at grazing angles
``scale_bias``  bool    false    Welsh's mid-depth reference plane: shift by ``(0.5 - h)`` instead
                                 of ``(1 - h)``
==============  ======  =======  ===============================================================

Example scene snippet (a material's ``method`` and ``params``, ``docs/scenes.md``)::

    [materials.bricks]
    height = "textures/bricks_ambientcg/Bricks076C_height.png"
    method = "offset"

    [materials.bricks.params]
    limit = true

Results.  ``uv`` is the offset point; ``w = h(uv0)`` (the height that was read); ``t`` is the ray
parameter whose uv is the offset point, ``uv = uv0 + t * V.xy``: ``t = (c - h(uv0)) * depth`` with
``limit`` and ``t = (c - h(uv0)) * depth / max(-V.z, 1e-3)`` without (negative where the
scale-and-bias shift points backwards).  The offset point is an *estimate*: it is generally not on
the surface, and ``(uv, w)`` is generally not a point of the ray (``w`` is the height read at
``uv0``).  On a flat surface of height ``c0`` the classic formula is exact and the limited one
stops short by the factor ``-V.z``.

Grazing clamp (``limit = false``): the divisor ``-V.z`` is clamped to at least ``1e-3`` (a view
89.94 degrees from the normal), so the shift stays below ``1000 * depth`` and every value finite.

Cost: ``iterations = 1`` and ``height_fetches = 1`` for every ray (``depth = 0`` runs nothing).
A ray that does not descend (``V.z >= 0`` or a zero view) follows the shared convention: it hits at
``t = 0`` iff ``h(uv0) = 1`` and otherwise misses (``uv = uv0``, ``w = 1``, ``t = 0``).  Every
descending ray reports ``hit = True``.
"""

from __future__ import annotations

from dataclasses import dataclass

from ..heightfield import HeightField
from ..method import ParallaxMethod, RayBuffers, SweepPoint
from ..registry import register
from ._offset import offset_kernel

__all__ = ["OffsetParallax"]

#: Smallest ``-V.z`` that the classic formula divides by (the kernel's MIN_COS).
GRAZING_CLAMP = 1e-3


@register("offset")
class OffsetParallax(ParallaxMethod):
    """Offset-limited parallax mapping: one fetch, one shift (see the module docstring)."""

    display_name = "offset-limited parallax"
    colour = "tab:gray"
    # The kernel copies a block's uv0 before it writes the block's answers, and assigns both counts.
    uv_in_place = True
    counts_assigned = True
    mode_styles = {"limited": ("o", "-"), "classic": ("x", "-")}

    @classmethod
    def sweep(cls, quick: bool = False, map_xy=(256, 256)) -> list[SweepPoint]:
        """Its two forms: Welsh's limited shift and the classic one."""
        return [SweepPoint(cls.name, "limited", "limit", 1, {"limit": True}),
                SweepPoint(cls.name, "classic", "limit", 0, {"limit": False})]

    @dataclass(frozen=True)
    class Params:
        """``limit``: Welsh's offset limiting; ``scale_bias``: mid-depth reference plane."""

        limit: bool = True
        scale_bias: bool = False

    def record_capacity(self, heightfield: HeightField) -> int:
        """The entry sample ``(uv0, 1)`` and the offset point ``(uv1, h(uv0))``."""
        return 2

    def run(self, prepared, heightfield: HeightField, rays: RayBuffers, num_threads: int) -> None:
        offset_kernel(rays, heightfield, limit=self.params.limit, scale_bias=self.params.scale_bias,
                      num_threads=num_threads)
