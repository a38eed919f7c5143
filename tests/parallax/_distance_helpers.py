"""Shared by the distance-map tests: the bundled height maps, downsampled, and random ray sweeps."""

from __future__ import annotations

import tomllib
from functools import lru_cache
from pathlib import Path

import numpy as np

from parallax import HeightField
from parallax.heightfield import load_height_image

ROOT = Path(__file__).resolve().parents[2]
TEXTURES = ROOT / "scenes" / "textures"

#: name -> (file, invert): every bundled height map, from scenes/textures/height_maps.toml.
HEIGHT_MAPS = {name: (entry["file"], entry["invert"])
               for name, entry in tomllib.loads((TEXTURES / "height_maps.toml").read_text()).items()}


def downsample(h: np.ndarray, n: int) -> np.ndarray:
    """Block mean to ``n x n`` (the image is cropped to a multiple of ``n`` first)."""
    H, W = h.shape
    fy, fx = H // n, W // n
    h = h[: fy * n, : fx * n]
    return h.reshape(n, fy, n, fx).mean(axis=(1, 3))


@lru_cache(maxsize=None)
def _heights(name: str, n: int) -> np.ndarray:
    rel, invert = HEIGHT_MAPS[name]
    return downsample(load_height_image(TEXTURES / rel, invert=invert), n)


def bundled(name: str, n: int = 64, depth: float = 0.08, addressing: str = "repeat") -> HeightField:
    """A bundled height map downsampled to ``n x n`` (runtime: the tests trace ~10^4 rays per map)."""
    return HeightField(_heights(name, n), depth, addressing, name=f"{name}@{n}")


def random_rays(n: int, max_angle_deg: float = 80.0, seed: int = 0, min_angle_deg: float = 0.0):
    """``(uv0, view)``: entry points uniform in the tile, directions uniform in solid angle between
    ``min_angle_deg`` and ``max_angle_deg`` from ``-N``."""
    rng = np.random.default_rng(seed)
    uv0 = rng.random((n, 2))
    c0, c1 = np.cos(np.radians(min_angle_deg)), np.cos(np.radians(max_angle_deg))
    cz = rng.uniform(c1, c0, n)
    sz = np.sqrt(1 - cz**2)
    ph = rng.uniform(0, 2 * np.pi, n)
    view = np.column_stack([sz * np.cos(ph), sz * np.sin(ph), -cz])
    return uv0, view


def overshoot(result, exact, heightfield) -> np.ndarray:
    """Per ray: the method's hit lies more than 0.5 texel beyond the exact first hit along the ray."""
    return (result.t - exact.t) * heightfield.texel_scale > 0.5


def trilinear(values: np.ndarray, scale: float, uvw: np.ndarray, repeat: bool) -> np.ndarray:
    """NumPy trilinear read of a (D, H, W) map at points (N, 3), as the tracer reads it."""
    D, H, W = values.shape
    u, v, w = uvw[:, 0], uvw[:, 1], uvw[:, 2]
    if repeat:
        u = u - np.floor(u)
        v = v - np.floor(v)
    x, y, z = u * W - 0.5, v * H - 0.5, np.clip(w * D - 0.5, 0, D - 1)
    if not repeat:
        x, y = np.clip(x, 0, W - 1), np.clip(y, 0, H - 1)
    x0, y0, z0 = np.floor(x), np.floor(y), np.floor(z)
    fx, fy, fz = x - x0, y - y0, z - z0
    x0, y0, z0 = x0.astype(int), y0.astype(int), z0.astype(int)
    if repeat:
        x0, y0 = x0 % W, y0 % H
        x1, y1 = (x0 + 1) % W, (y0 + 1) % H
    else:
        x1, y1 = np.minimum(x0 + 1, W - 1), np.minimum(y0 + 1, H - 1)
    z1 = np.minimum(z0 + 1, D - 1)
    m = values.astype(np.float64) * scale
    out = 0.0
    for zi, wz in ((z0, 1 - fz), (z1, fz)):
        for yi, wy in ((y0, 1 - fy), (y1, fy)):
            for xi, wx in ((x0, 1 - fx), (x1, fx)):
                out = out + m[zi, yi, xi] * wz * wy * wx
    return out


def nearest(dm, uvw: np.ndarray, repeat: bool) -> np.ndarray:
    """NumPy nearest read of a safe :class:`DistanceMap` at points (N, 3): the value (texture
    units) of the voxel box holding each point, as the tracer reads it (wrapped or clamped in
    ``u, v``, clamped in ``w``)."""
    values = dm.distances()
    D, H, W = values.shape
    u, v, w = uvw[:, 0], uvw[:, 1], uvw[:, 2]
    if repeat:
        u = u - np.floor(u)
        v = v - np.floor(v)
    i = np.clip(np.floor(u * W), 0, W - 1).astype(int)
    j = np.clip(np.floor(v * H), 0, H - 1).astype(int)
    k = np.clip(np.floor(w * D), 0, D - 1).astype(int)
    return values[k, j, i]
