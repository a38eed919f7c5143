"""``steep``: steep parallax mapping in plain NumPy — the template for a new method.

This module is the smallest complete method, and the one to copy (``docs/adding_a_method.md``). It
marches every ray through ``layers`` equal layers, as ``layered`` does with
``min_layers = max_layers = layers`` and ``refine = "none"`` (McGuire & McGuire 2005): the ray (unit
view ``V``, eye to fragment, ``V.z < 0``) is sampled at heights ``w_k = 1 - k / layers``, that is at
``uv_k = uv0 + (1 - w_k) * depth * V.xy / (-V.z)``, for ``k = 0, 1, ..., layers``, and the answer is
the first sample inside the solid (``w_k <= h(uv_k)``).  The sample ``k = layers`` (``w = 0``) always
stops it, so every descending ray hits.  ``tests/parallax/test_steep.py`` checks it against
``layered``, ray for ray.

The loop is the shape the Cython kernels use, written in NumPy: the whole batch of rays advances one
layer at a time (step-major), and a ray that has stopped is masked out.  It is about 20x slower than
``layered``'s kernel, and as easy to read and change as NumPy code gets.

Parameters
----------

==========  ====  =======  ==================================================================
name        type  default  meaning
==========  ====  =======  ==================================================================
``layers``  int   16       layers of the march (samples ``layers + 1``), 1 to
                           ``raster.limits.MAX_LAYERS``
==========  ====  =======  ==================================================================

Example scene snippet (a material's ``method`` and ``params``, ``docs/scenes.md``)::

    [materials.bricks]
    height = "textures/bricks_ambientcg/Bricks076C_height.png"
    method = "steep"

    [materials.bricks.params]
    layers = 32

Cost model: ``iterations`` = ``height_fetches`` = the samples taken (one bilinear read each).
Results: ``uv``, ``w`` and ``t`` of the first sample inside the solid, a point of the ray.  A ray that
does not descend (``V.z >= 0`` or a zero view) follows the shared convention: one fetch at ``uv0``,
a hit at ``t = 0`` iff ``h(uv0) = 1``, else a miss.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from raster import limits

from ..heightfield import HeightField
from ..method import ParallaxMethod, RayBuffers, SweepPoint
from ..registry import register

__all__ = ["SteepParallax"]


@register("steep")
class SteepParallax(ParallaxMethod):
    """Steep parallax mapping, NumPy only (see the module docstring)."""

    display_name = "steep parallax (NumPy template)"
    colour = "tab:purple"

    @dataclass(frozen=True)
    class Params:
        layers: int = field(default=16, metadata={"min": 1, "limit": ("MAX_LAYERS", limits.MAX_LAYERS)})

    @classmethod
    def sweep(cls, quick: bool = False, map_xy=(256, 256)) -> list[SweepPoint]:
        """The knob a trade-off sweeps: the number of layers."""
        return [SweepPoint(cls.name, "", "layers", n, {"layers": n}) for n in ((4, 32) if quick else (4, 8, 16, 32, 64))]

    def record_capacity(self, heightfield: HeightField) -> int:
        """Every sample of the march."""
        return self.params.layers + 1

    def run(self, prepared, heightfield: HeightField, rays: RayBuffers, num_threads: int) -> None:
        view = rays.view.astype(np.float64)
        uv0 = rays.uv0.astype(np.float64)
        scale = np.abs(view).max(axis=1, keepdims=True)  # normalise without under- or overflow
        view = np.divide(view, scale, out=np.zeros_like(view), where=scale > 0)
        view /= np.maximum(np.linalg.norm(view, axis=1, keepdims=True), 1e-300)
        down = -view[:, 2] > 0
        # As in layered's kernel, a descent below 1e-290 per unit length counts as 1e-290, so that
        # depth / (-V.z) stays finite (such a ray never gets anywhere).
        descent = np.maximum(-view[:, 2], 1e-290)
        # uv travelled per unit of height lost: depth * V.xy / (-V.z) (0 for rays that do not descend).
        slope = np.zeros_like(uv0)
        slope[down] = heightfield.depth * view[down, :2] / descent[down, None]
        n = self.params.layers
        active = np.ones(len(uv0), dtype=bool)  # rays still marching
        w = np.ones(len(uv0))
        for k in range(n + 1):
            w_k = 1.0 - k / n
            uv_k = uv0[active] + (1.0 - w_k) * slope[active]
            # Beyond 1e15 texture units a float64 coordinate has no texel left to resolve; clipping
            # there keeps the sampler's integer conversion in range for the slowest descents.
            h = heightfield.sample(np.clip(uv_k, -1e15, 1e15))
            idx = np.flatnonzero(active)
            rays.iterations[idx] += 1
            rays.height_fetches[idx] += 1
            if rays.path is not None:
                rays.path[idx, k, :2] = uv_k
                rays.path[idx, k, 2] = w_k
                rays.path_len[idx] = k + 1
            inside = w_k <= h
            stopped = idx[inside | ~down[idx]]  # a ray that does not descend stops at its first sample
            w[stopped] = w_k
            rays.uv[stopped] = uv_k[inside | ~down[idx]]
            rays.hit[stopped] = inside[inside | ~down[idx]]
            active[stopped] = False
            if not active.any():
                break
        rays.w[...] = w
        rays.t[...] = np.where(down, (1.0 - w) * heightfield.depth / np.where(down, descent, 1.0), 0.0)
