"""``exact``: the first hit on the bilinear surface, found exactly — the project's ground truth.

The surface is the bilinear interpolation of texel heights at texel centres, so in texel-centre
space (``x = u * W - 0.5``, ``y = v * H - 0.5``) it is a grid of bilinear patches, one per *cell*
``[i, i + 1] x [j, j + 1]`` with the four texels at its corners.  Along the ray
(``u = u0 + V.x t``, ``v = v0 + V.y t``, ``w = 1 + V.z t / depth``) the height of the ray above a
patch is a quadratic in ``t``, so the first hit in a cell is the smallest root of that quadratic in
the cell's ``t``-interval.  The method walks the cells the ray crosses in order (a 2-D DDA) and
solves each one:

* the root finder brackets the first sign change from the quadratic's ends and vertex (so a nearly
  linear quadratic, ``a ~ 0``, a tangent root and a ray that starts in the solid are all handled),
  then takes the cancellation-free quadratic formula (bisection if rounding misplaces it);
* the walk starts where the ray comes down to the map's largest height (``w = max h``; nothing is
  hit above) and ends where it reaches the smallest (``w = min h``; the ray is in the solid there,
  so the hit is certain by then);
* ``repeat`` addressing: a maximum-height pyramid (Tevs, Ihrke & Seidel 2008, "maximum mipmaps")
  lets the walk skip whole blocks of ``2^k x 2^k`` cells under which the ray stays above the
  block's largest height, and cells whose four corners are all below the ray (a bilinear patch
  never exceeds its largest corner), so skipping is exact.  Levels exist for every ``2^k`` that
  divides both ``W`` and ``H`` (while at least 2 blocks remain each way); level 0 (per-cell
  maxima) always exists.  The start point is wrapped into the first tile, so uv far outside
  ``[0, 1]`` stays precise;
* ``clamp`` addressing: outside the map the surface is the clamped extension, so cell ``-1`` and
  cell ``W - 1`` (likewise rows) reach to infinity with patches constant across the unbounded
  direction; the walk visits every cell (no pyramid).

Parameters
----------

=============  ====  =========  ==============================================================
name           type  default    meaning
=============  ====  =========  ==============================================================
``max_cells``  int   1000000    walk steps (cells or pyramid blocks) before giving up; a ray
                                that gives up is a miss (``hit = False``)
=============  ====  =========  ==============================================================

Example scene snippet (a material's ``method``, ``docs/scenes.md``)::

    [materials.bricks]
    height = "textures/bricks_ambientcg/Bricks076C_height.png"
    method = "exact"

Cost model: ``iterations`` = walk steps (each a cell or a pyramid block tested against the ray:
one read of a stored maximum, or, in ``clamp`` mode, a cell solved); ``height_fetches`` = cells
whose four corner heights were read and solved (one bilinear read's worth of texels each).

Results: ``uv``, ``w`` and ``t`` of the first hit (a point of the ray on the surface, up to double
rounding).  ``max_cells`` bounds the work of near-horizontal rays: at ``V.z = -1e-9`` the ray
crosses ~1e9 cells before reaching the bottom of a repeating map and the walk gives up (a miss);
over a flat map (``min h = max h``) the start and the end coincide and it hits at once.  A ray that
does not descend (``V.z >= 0`` or a zero view) hits at ``t = 0`` iff ``h(uv0) = 1`` (one fetch;
none when no texel is 1) and otherwise misses.  With ``record = True`` the path holds the entry
point, the entry point of every solved cell, then the hit; it is cut after
``min(max_cells, 4096) + 2`` points (the result is unaffected).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..heightfield import HeightField, block_maxima
from ..method import ParallaxMethod, RayBuffers, SweepPoint
from ..registry import register
from ._exact import exact_kernel

__all__ = ["ExactParallax", "max_pyramid"]

#: Longest recorded path (points) besides the entry point and the hit.
RECORD_LIMIT = 4096


def max_pyramid(heights: np.ndarray):
    """Maximum-height pyramid of a repeating map: ``(data, offsets, nx, ny)``.

    Level 0 is ``(H, W)``: cell ``(i, j)`` (texel-centre space ``[i, i+1] x [j, j+1]``) holds the
    largest of texels ``(i, j), (i+1, j), (i, j+1), (i+1, j+1)`` (wrapping).  Level ``k`` holds the
    largest over blocks of ``2^k x 2^k`` cells, for every ``2^k`` dividing ``W`` and ``H`` with at
    least two blocks each way.  ``data`` is float32, levels concatenated row-major.
    """
    levels = [block_maxima(heights, repeat=True, shift=0)]
    while True:
        top = levels[-1]
        ny, nx = top.shape
        if ny % 2 or nx % 2 or ny < 4 or nx < 4:
            break
        levels.append(top.reshape(ny // 2, 2, nx // 2, 2).max(axis=(1, 3)))
    sizes = [lv.size for lv in levels]
    offsets = np.concatenate([[0], np.cumsum(sizes)[:-1]]).astype(np.int64)
    data = np.ascontiguousarray(np.concatenate([lv.ravel() for lv in levels]), dtype=np.float32)
    nx = np.array([lv.shape[1] for lv in levels], dtype=np.int64)
    ny = np.array([lv.shape[0] for lv in levels], dtype=np.int64)
    return data, offsets, nx, ny


@dataclass(frozen=True)
class _Prepared:
    hmin: float
    hmax: float
    pyramid: np.ndarray
    offsets: np.ndarray
    nx: np.ndarray
    ny: np.ndarray


@register("exact")
class ExactParallax(ParallaxMethod):
    """Exact first hit on the bilinear surface (cell walk, quadratic per cell, max pyramid)."""

    display_name = "exact (the reference)"
    colour = "black"
    # A ray reads its uv0 when its trace starts and stores its answer and both counts at the end.
    uv_in_place = True
    counts_assigned = True

    @classmethod
    def sweep(cls, quick: bool = False, map_xy=(256, 256)) -> list[SweepPoint]:
        """One point: the reference every other point is measured against."""
        return [SweepPoint(cls.name, "", "reference", 0, {})]

    @dataclass(frozen=True)
    class Params:
        """``max_cells``: walk steps before a ray gives up (a miss)."""

        max_cells: int = field(default=1_000_000, metadata={"min": 1, "max": 2**31 - 1})

    def prepare(self, heightfield: HeightField) -> _Prepared:
        """Height range, and the maximum pyramid for ``repeat`` addressing (cheap: ~1.4 x texels)."""
        h = heightfield.heights
        if heightfield.addressing == "repeat":
            data, offsets, nx, ny = max_pyramid(h)
        else:
            data = np.zeros(1, dtype=np.float32)
            offsets = nx = ny = np.zeros(0, dtype=np.int64)
        return _Prepared(float(h.min()), float(h.max()), data, offsets, nx, ny)

    def record_capacity(self, heightfield: HeightField) -> int:
        """Entry point, up to ``min(max_cells, 4096)`` solved cells, and the hit."""
        return min(self.params.max_cells, RECORD_LIMIT) + 2

    def run(self, prepared: _Prepared, heightfield: HeightField, rays: RayBuffers, num_threads: int) -> None:
        exact_kernel(rays, heightfield, hmin=prepared.hmin, hmax=prepared.hmax, pyramid=prepared.pyramid,
                     level_offset=prepared.offsets, level_nx=prepared.nx, level_ny=prepared.ny,
                     max_cells=self.params.max_cells, num_threads=num_threads)
