"""``self_shadow``: shadow rays toward each light through the relief, traced by the material's method.

For a fragment whose view ray hit the relief at ``(u, v, w)`` and a light in tangent-space
direction ``L`` (toward the light, ``L.z > 0``), the light's ray enters the top of the relief volume
(``w = 1``) at ``uv + s L.xy`` with ``s = (1 - w) depth / L.z`` (the physical distance from the hit
up to the top) and travels along ``-L``.  The material's own method traces it
(:meth:`parallax.ParallaxMethod.trace`); the fragment is in shadow if that ray's first hit comes
earlier than ``s`` by more than a tolerance (``bias`` texels plus 2 % of ``s``: an approximate
method's hits scatter by about a layer, and the tolerance keeps lit surfaces from shadowing
themselves).  A light below the polygon's horizon (``L.z <= 0``) shadows the fragment.

==============  =====  =======  =====================================================================
parameter       type   default  meaning
==============  =====  =======  =====================================================================
``penumbra``    float  0.0      angular radius of the light, degrees, in [0, 45]; 0 = hard shadows
``samples``     int    8        light directions per fragment when ``penumbra > 0`` (1..64)
``seed``        int    0        seed of the jittered directions (the same for every fragment, so
                                renders are deterministic)
``bias``        float  1.0      tolerance in texels (of the height map) before a hit counts as a blocker
==============  =====  =======  =====================================================================

Example::

    [effects.self_shadow]
    penumbra = 3.0
    samples = 8

Soft shadows: the directions are stratified over the light's disc (``samples`` rings x sectors,
jittered with ``seed``) around ``L``; visibility is the fraction of unblocked directions.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from raster.counters import declare_counter

__all__ = ["Params", "read_params", "directions", "visibility", "RAYS", "ITERATIONS", "FETCHES"]

RAYS = declare_counter("shadow/rays", "shadow rays traced through the relief for the fragment", __name__)
ITERATIONS = declare_counter("shadow/iterations", "iterations of the method's loop over the fragment's shadow rays", __name__)
FETCHES = declare_counter("shadow/fetches", "height and distance-map reads of the fragment's shadow rays", __name__)


@dataclass(frozen=True)
class Params:
    penumbra: float = 0.0
    samples: int = 8
    seed: int = 0
    bias: float = 1.0


def read_params(table) -> Params:
    return Params(
        penumbra=table.number("penumbra", 0.0, min=0.0, max=45.0),
        samples=table.integer("samples", 8, min=1, max=64),
        seed=table.integer("seed", 0, min=0),
        bias=table.number("bias", 1.0, min=0.0),
    )


def directions(params: Params) -> np.ndarray:
    """(K, 2) offsets in the light's disc, as tangents of the angle (unit: radians-ish slope).

    ``K = 1`` (the centre) for hard shadows.  Fixed ``seed``: the same offsets every render.
    """
    if params.penumbra <= 0.0:
        return np.zeros((1, 2))
    k = params.samples
    rng = np.random.default_rng(params.seed)
    j = (np.arange(k) + rng.random(k)) / k  # stratified in area
    phi = 2 * math.pi * (np.arange(k) * 0.6180339887498949 + rng.random(k) / k)
    r = math.tan(math.radians(params.penumbra)) * np.sqrt(j)
    return np.column_stack([r * np.cos(phi), r * np.sin(phi)])


def visibility(method, heightfield, uv, w, light_tangent, params: Params, pixel=None, counters=None,
               num_threads=None) -> np.ndarray:
    """(N,) float32 fraction of the light that reaches the hit points ``(uv, w)``.

    ``light_tangent`` (N, 3): unit vector toward the light in each fragment's tangent frame.
    """
    n = uv.shape[0]
    L = np.asarray(light_tangent, dtype=np.float64)
    # Basis of the light's disc, per fragment: a, b perpendicular to L.
    helper = np.where(np.abs(L[:, 2:3]) < 0.9, [[0.0, 0.0, 1.0]], [[1.0, 0.0, 0.0]])
    a = np.cross(L, helper)
    a /= np.linalg.norm(a, axis=1, keepdims=True).clip(1e-12)
    b = np.cross(L, a)
    offsets = directions(params)
    depth = heightfield.depth
    tol_uv = params.bias / heightfield.texel_scale
    lit = np.zeros(n, dtype=np.float64)
    rays = np.zeros(n, dtype=np.int64)
    iters = np.zeros(n, dtype=np.int64)
    fetches = np.zeros(n, dtype=np.int64)
    uv64 = np.asarray(uv, dtype=np.float64)
    w64 = np.asarray(w, dtype=np.float64)
    for ox, oy in offsets:
        Lj = L + ox * a + oy * b
        Lj /= np.linalg.norm(Lj, axis=1, keepdims=True)
        up = Lj[:, 2]
        ok = up > 1e-6
        if not ok.any():
            continue
        s = (1.0 - w64[ok]) * depth / up[ok]
        entry = uv64[ok] + s[:, None] * Lj[ok, :2]
        res = method.trace(heightfield, entry, -Lj[ok], num_threads=num_threads)
        blocked = res.hit & (res.t < s - (tol_uv + 0.02 * s))
        lit[ok] += ~blocked
        rays[ok] += 1
        iters[ok] += res.iterations
        fetches[ok] += res.fetches
    if counters is not None and n:
        for name, values in ((RAYS, rays), (ITERATIONS, iters), (FETCHES, fetches)):
            counters.add_at(name, pixel, values, num_threads=num_threads)
    return (lit / len(offsets)).astype(np.float32)
