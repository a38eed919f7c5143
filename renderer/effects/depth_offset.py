"""``depth_offset``: the parallax hit's depth goes to the z-buffer, so objects meet at the relief.

Without it, visibility is decided once, by the rasterizer, on the polygons: a sphere sunk into a
relief floor is cut along the floor's *polygon*.  With it, every object is rasterized on its own
(each with its own z-buffer, so a fragment hidden by another object's polygon survives), each
object's fragments are resolved by its material's method, each fragment's eye-space depth moves
by the hit distance along the view ray, and a per-pixel depth test keeps the nearest fragment.
The cut then lies on the relief surface.  Only scenes that ask pay for this: one rasterization per
object and one sort of all candidate fragments.

==========  ====  =======  ==========================================================
parameter   type  default  meaning
==========  ====  =======  ==========================================================
(none)
==========  ====  =======  ==========================================================

Example: ``[effects]`` ``depth_offset = true``.

Units: a method's hit distance ``t`` is in texture units (``docs/conventions.md``, "Rays": the
relief volume moves ``V.xy`` in uv per unit of ``t``).  A triangle maps
``k = sqrt(uv area / world area)`` texture units (times the material's ``uv_scale``) to one scene
unit, so the hit lies ``t / k`` scene units beyond the polygon along the view ray, and its eye-space depth is ``e (1 + t / (k |P - eye|))``.  ``t``
is recovered from the hit height: ``t = (1 - w) depth / (-V.z)`` (exact for every method whose hit
lies on its ray).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from raster.counters import declare_counter

__all__ = ["Params", "read_params", "triangle_texture_scale", "hit_distance", "offset_eye_depth", "nearest",
           "CANDIDATES"]

CANDIDATES = declare_counter(
    "depth_offset/candidates", "fragments (one per object) that took part in the post-parallax depth test", __name__
)


@dataclass(frozen=True)
class Params:
    pass


def read_params(table) -> Params:
    return Params()


def triangle_texture_scale(mesh, uv_scale) -> np.ndarray:
    """(T,) texture units per scene unit of each triangle of the (world-space) ``mesh``."""
    p = mesh.positions[mesh.indices]
    t = mesh.uvs[mesh.indices] * np.asarray(uv_scale, dtype=np.float64)
    area_world = np.linalg.norm(np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]), axis=1)
    d1, d2 = t[:, 1] - t[:, 0], t[:, 2] - t[:, 0]
    area_uv = np.abs(d1[:, 0] * d2[:, 1] - d1[:, 1] * d2[:, 0])
    return np.sqrt(area_uv / np.maximum(area_world, 1e-300))


def hit_distance(w, view, depth: float) -> np.ndarray:
    """(N,) physical distance (texture units) from the entry point to the hit at height ``w``."""
    down = np.maximum(-np.asarray(view[:, 2], dtype=np.float64), 1e-6)
    return (1.0 - np.asarray(w, dtype=np.float64)) * depth / down


def offset_eye_depth(position, eye, forward, distance_world) -> np.ndarray:
    """(N,) eye-space depth (along ``forward``) of the points ``distance_world`` beyond ``position``
    on the rays from ``eye``."""
    d = np.asarray(position, dtype=np.float64) - np.asarray(eye, dtype=np.float64)
    e = d @ np.asarray(forward, dtype=np.float64)
    r = np.linalg.norm(d, axis=1)
    return e * (1.0 + np.asarray(distance_world, dtype=np.float64) / np.maximum(r, 1e-300))


def nearest(pixel, eye_depth, counters=None) -> np.ndarray:
    """Indices of the nearest candidate of each pixel, in screen order (the per-fragment depth test)."""
    order = np.lexsort((eye_depth, pixel))
    p = pixel[order]
    first = np.ones(len(p), dtype=bool)
    first[1:] = p[1:] != p[:-1]
    if counters is not None and len(pixel):
        np.add.at(counters.array(CANDIDATES).reshape(-1), pixel, 1)
    return order[first]
