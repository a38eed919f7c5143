"""``silhouette``: discard fragments whose parallax ray leaves the texture or finds no surface.

For a material with ``clamp`` addressing, a fragment whose resolved uv lies outside the texture
(``[0, 1]^2``, after ``uv_scale``) is discarded, and so is any fragment whose ray missed (every
addressing).  The relief then shows in the outline of a cube's faces instead of a flat polygon
edge.  Discarded pixels show what lies behind: the background, or, with ``depth_offset``, the next
object along the ray.

==========  ====  =======  ==========================================================
parameter   type  default  meaning
==========  ====  =======  ==========================================================
(none)
==========  ====  =======  ==========================================================

Example: ``[effects]`` ``silhouette = true``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from raster.counters import declare_counter

__all__ = ["Params", "read_params", "keep_mask", "DISCARDED"]

DISCARDED = declare_counter(
    "silhouette/discarded", "1 where the fragment was discarded (its ray left the texture or missed)", __name__
)


@dataclass(frozen=True)
class Params:
    pass


def read_params(table) -> Params:
    return Params()


def keep_mask(uv, hit, addressing: str, pixel, counters=None) -> np.ndarray:
    """Bool (N,): the fragments to keep.  ``uv`` resolved (N, 2), ``hit`` (N,) bool."""
    keep = np.asarray(hit, dtype=bool).copy()
    if addressing == "clamp":
        keep &= (uv[:, 0] >= 0.0) & (uv[:, 0] <= 1.0) & (uv[:, 1] >= 0.0) & (uv[:, 1] <= 1.0)
    if counters is not None:
        dropped = ~keep
        if dropped.any():
            counters.array(DISCARDED).reshape(-1)[pixel[dropped]] += 1
    return keep
