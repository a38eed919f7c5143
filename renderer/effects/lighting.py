"""``lighting``: Lambert diffuse plus Blinn-Phong specular from every light of the scene.

==========  =====  =======  =========================================================
parameter   type   default  meaning
==========  =====  =======  =========================================================
``ambient`` float  0.1      light reaching every fragment regardless of the lights
==========  =====  =======  =========================================================

Example::

    [effects.lighting]
    ambient = 0.08

Colour of a fragment: ``albedo * ambient + sum over lights of shadow * radiance *
(albedo * max(0, N.L) + specular * max(0, N.H)^shininess)`` (the specular term only where
``N.L > 0``), with ``H = normalize(L + E)``, ``E`` the unit vector to the eye.  ``radiance`` is
``colour * intensity`` for a directional light, and ``colour * intensity / d^2`` for a point light
at distance ``d`` (scene units).  ``specular`` and ``shininess`` are material keys.

Normals, per material, in this order of preference:

* the material's ``normal_map`` (tangent space, OpenGL convention: green points up the image,
  i.e. along ``-B``), read at the **resolved** uv;
* the height map, at the **resolved** uv: central differences one texel apart of the bilinear
  surface (the surface every method traces), ``n = (-depth dh/du, -depth dh/dv, 1)`` in tangent
  space (``depth`` in the same texture units as ``u`` and ``v``), 4 bilinear reads;
* the interpolated geometric normal.

A tangent-space normal reaches world space through the fragment's frame: ``n.x T + n.y B + n.z N``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from raster import limits
from raster.counters import declare_counter

__all__ = ["Params", "read_params", "normals_from_height", "normals_from_map", "to_world", "light_vectors",
           "shade", "HEIGHT_FETCHES", "NORMAL_MAP_FETCHES"]

HEIGHT_FETCHES = declare_counter(
    "lighting/height_fetches", "bilinear height reads to derive the fragment's relief normal", __name__
)
NORMAL_MAP_FETCHES = declare_counter("lighting/normal_map_fetches", "bilinear normal-map reads", __name__)


@dataclass(frozen=True)
class Params:
    ambient: float = 0.1


def read_params(table) -> Params:
    return Params(ambient=table.number("ambient", 0.1, min=0.0, max=limits.MAX_COLOUR))


def normals_from_height(height_texture, depth: float, uv, pixel=None, counters=None, num_threads=None) -> np.ndarray:
    """(N, 3) float32 unit tangent-space normals of the bilinear height surface at ``uv`` (N, 2).

    ``height_texture``: the height field's heights as a one-channel :class:`raster.Texture` with the
    material's addressing (the same bilinear surface the methods trace); ``depth`` in texture units.
    """
    H, W = height_texture.shape[:2]
    n = uv.shape[0]
    eu, ev = 1.0 / W, 1.0 / H
    shifts = np.array([[eu, 0.0], [-eu, 0.0], [0.0, ev], [0.0, -ev]], dtype=np.float64)
    pts = (np.asarray(uv, dtype=np.float64)[None, :, :] + shifts[:, None, :]).reshape(-1, 2)
    h = height_texture.sample(pts, filter="bilinear", num_threads=num_threads)[:, 0].reshape(4, n).astype(np.float64)
    out = np.empty((n, 3), dtype=np.float64)
    out[:, 0] = -depth * (h[0] - h[1]) / (2 * eu)
    out[:, 1] = -depth * (h[2] - h[3]) / (2 * ev)
    out[:, 2] = 1.0
    out /= np.linalg.norm(out, axis=1, keepdims=True)
    if counters is not None and n:
        counters.add_at(HEIGHT_FETCHES, pixel, 4, num_threads=num_threads)
    return out.astype(np.float32)


def normals_from_map(normal_texture, uv, pixel=None, counters=None, num_threads=None) -> np.ndarray:
    """(N, 3) float32 unit tangent-space normals from an OpenGL-convention normal map at ``uv``."""
    s = normal_texture.sample(uv, filter="bilinear", num_threads=num_threads)[:, :3].astype(np.float64) * 2.0 - 1.0
    s[:, 1] = -s[:, 1]  # green points up the image; B = dP/dv points down it
    s /= np.linalg.norm(s, axis=1, keepdims=True).clip(1e-12)
    if counters is not None and len(uv):
        counters.add_at(NORMAL_MAP_FETCHES, pixel, 1, num_threads=num_threads)
    return s.astype(np.float32)


def to_world(n_tangent, tangent, bitangent, normal) -> np.ndarray:
    """World-space unit normals ``n.x T + n.y B + n.z N`` (all (N, 3))."""
    w = n_tangent[:, 0:1] * tangent + n_tangent[:, 1:2] * bitangent + n_tangent[:, 2:3] * normal
    return (w / np.linalg.norm(w, axis=1, keepdims=True).clip(1e-12)).astype(np.float32)


def light_vectors(light, position) -> tuple[np.ndarray, np.ndarray]:
    """``(L, radiance)``: unit vectors from each fragment toward ``light`` (N, 3) and the RGB
    radiance arriving there (N, 3), for fragments at world ``position`` (N, 3)."""
    colour = np.asarray(light.colour, dtype=np.float64) * light.intensity
    n = position.shape[0]
    if light.type == "directional":
        d = -np.asarray(light.direction, dtype=np.float64)
        d /= np.linalg.norm(d)
        return np.broadcast_to(d, (n, 3)).astype(np.float32), np.broadcast_to(colour, (n, 3)).astype(np.float32)
    v = np.asarray(light.position, dtype=np.float64)[None, :] - position
    dist2 = np.sum(v * v, axis=1, keepdims=True).clip(1e-12)
    return (v / np.sqrt(dist2)).astype(np.float32), (colour[None, :] / dist2).astype(np.float32)


def shade(albedo, normal, position, eye, lights, specular: float, shininess: float, ambient: float,
          shadows=None) -> np.ndarray:
    """Linear RGB (N, 3) float32; ``shadows``: per light an (N,) visibility in [0, 1], or None."""
    albedo = np.asarray(albedo, dtype=np.float32)
    colour = albedo * np.float32(ambient)
    to_eye = np.asarray(eye, dtype=np.float32)[None, :] - position
    to_eye /= np.linalg.norm(to_eye, axis=1, keepdims=True).clip(1e-12)
    for k, light in enumerate(lights):
        L, radiance = light_vectors(light, position)
        ndl = np.sum(normal * L, axis=1)
        lit = np.clip(ndl, 0.0, None)[:, None]
        term = albedo * lit
        if specular > 0.0:
            h = L + to_eye
            h /= np.linalg.norm(h, axis=1, keepdims=True).clip(1e-12)
            ndh = np.clip(np.sum(normal * h, axis=1), 0.0, None)
            term = term + (np.float32(specular) * np.where(ndl > 0, ndh ** np.float32(shininess), 0.0))[:, None]
        if shadows is not None and shadows[k] is not None:
            term = term * shadows[k][:, None]
        colour += radiance * term
    return colour.astype(np.float32)
