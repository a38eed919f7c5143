"""``mipmap``: trilinear albedo filtering from the fragments' uv derivatives.

Without it the albedo is read bilinearly and the rasterizer interpolates no uv derivatives.

==========  ====  =======  ==========================================================
parameter   type  default  meaning
==========  ====  =======  ==========================================================
(none)
==========  ====  =======  ==========================================================

Example: ``[effects]`` ``mipmap = true``.

The derivatives are those of the polygon's uv (times the material's ``uv_scale``), not of the
resolved uv: parallax moves uv discontinuously at relief edges, and derivatives taken across
those jumps would blur the texture there (GPU shaders do the same with ``textureGrad``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from raster.counters import declare_counter

__all__ = ["Params", "read_params", "sample_albedo", "TEXEL_READS"]

TEXEL_READS = declare_counter(
    "mipmap/texel_reads", "albedo texels read by trilinear filtering (two mip levels, 4 texels each)", __name__
)


@dataclass(frozen=True)
class Params:
    pass


def read_params(table) -> Params:
    return Params()


def sample_albedo(texture, uv, duv_dx, duv_dy, pixel, counters=None, num_threads=None) -> np.ndarray:
    """(N, C) float32 trilinear albedo at ``uv`` with screen derivatives ``duv_dx``, ``duv_dy`` (uv per pixel)."""
    out = texture.sample(uv, filter="trilinear", duv_dx=duv_dx, duv_dy=duv_dy, num_threads=num_threads)
    if counters is not None and len(pixel):
        counters.add_at(TEXEL_READS, pixel, 8, num_threads=num_threads)
    return out
