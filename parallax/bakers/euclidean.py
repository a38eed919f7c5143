"""The Euclidean distance map ``E`` of Donnelly (GPU Gems 2, ch. 8) over the relief volume.

Grid and units
--------------
``values[k, j, i]`` is voxel ``(i, j, k)`` of a ``(D, H, W)`` grid over ``(w, v, u)``; its centre
is ``c = ((i + .5) / W, (j + .5) / H, (k + .5) / D)``.  Distances are physical, in texture units:
the voxel spacing is ``(du, dv, dz) = (1 / W, 1 / H, depth / D)``.  The solid is
``w <= h(u, v)`` with ``h`` the *bilinear* surface of the height field (its addressing decides what
lies beyond the tile), and also everything below ``w = 0`` (the relief has a floor).

How the continuous solid is discretised (``safe=True``)
--------------------------------------------------------
A voxel *cell* (the box of size ``du x dv x dz`` around a centre) is flagged solid when it
intersects the solid, i.e. when its bottom ``k / D`` is at most the maximum of ``h`` over its
footprint.  That maximum is exact: the bilinear surface restricted to an axis-aligned rectangle
that lies inside one texel patch is extremal at the rectangle's corners, so the maximum over a cell
is the maximum over the grid formed by the cell's edges and the texel-centre lines crossing it
(:func:`column_extrema`).  An exact EDT (``scipy.ndimage.distance_transform_edt`` with the
anisotropic ``sampling``) then gives, at every centre, the distance ``EDT(c)`` to the nearest
flagged centre.  If ``Q`` is the solid point nearest to ``c``, its cell is flagged and its centre
is within the half voxel diagonal ``hd`` of ``Q``, so ``EDT(c) - hd <= E(c)``: a lower bound at
the centres, ``E_lb``.

Safety under trilinear reads (method.md §3)
-------------------------------------------
The tracer reads the map trilinearly at arbitrary points ``X``; the read is a convex combination of
the eight corners ``c`` of the cell around ``X``, so it never overstates when every corner's value
is at most ``E(X)`` for every ``X`` within one voxel of ``c`` along each axis.  Let ``Q`` be the solid
point nearest to such an ``X`` and ``n`` the offset, in voxels, from ``Q``'s (flagged) cell to ``c``.
Per axis ``|X - Q| >= max(|n| - 1.5, 0) h`` (``h`` the spacing), while the EDT from ``c`` to the flags
*dilated by one voxel along every axis* (a 3 x 3 x 3 dilation) is at most the norm of
``max(|n| - 1, 0) h``; the two vectors differ by at most ``h / 2`` per axis, so
``E(X) >= EDT_dilated(c) - hd``.  The stored value is ``max(EDT_dilated - hd, 0)``.  Compared with the
plain 1-Lipschitz margin (``EDT - hd - diag``) this gives back up to one voxel when the nearest solid
lies along an axis (a floor below, a wall beside) and equals it on the diagonal.  The same bound
holds in the half voxel beyond the outermost centres, where the read is clamped, and — for ``clamp``
addressing — beyond the tile, where the clamped surface is invariant along the outward normal so
``E`` only grows outward.  Each corner value is safe on its own (not only their combination), which
is what lets the refined map take ``max(R, E)`` voxel by voxel.  uint8 storage rounds down
(``distance_map.quantise``), which keeps the bound.

Wrapping
--------
``repeat``: the flags are evaluated on a domain extended beyond the tile by more than the largest
possible distance (every column has solid at most ``(D + 1) dz`` below any centre), with the height
field's own addressing, so the transform wraps across tile edges; the tile is then cropped.
``clamp``: the same, with the clamped surface beyond the edges (no wrap).

The textbook construction (``safe=False``)
------------------------------------------
Donnelly's: a voxel is solid when its *centre* is (``(k + .5) / D <= h(centre)``), the stored value
is the EDT between centres, no margin.  It overstates the distance to the continuous surface
between centres, so sphere tracing can step through thin features; kept to measure that
(``tests/parallax/test_overshoot.py``).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np
from scipy import ndimage

from .distance_map import STORAGES, DistanceMap, quantise

__all__ = ["MapGrid", "map_grid", "column_extrema", "volume_bounds", "bake_euclidean", "DEFAULT_MATCH_DEPTH"]

#: Depth resolution of ``map_size = "match"`` (the height map's W x H, this many layers).
DEFAULT_MATCH_DEPTH = 16


@dataclass(frozen=True)
class MapGrid:
    """Voxel grid geometry: ``W, H, D`` voxels; physical spacing ``du, dv, dz`` (texture units)."""

    W: int
    H: int
    D: int
    du: float
    dv: float
    dz: float

    @property
    def half_diag(self) -> float:
        return 0.5 * math.sqrt(self.du**2 + self.dv**2 + self.dz**2)

    @property
    def diag(self) -> float:
        return 2.0 * self.half_diag


def resolve_map_size(heightfield, map_size) -> tuple[int, int, int]:
    """``(W, H, D)`` from ``map_size`` (a 3-sequence of positive ints, or ``"match"``)."""
    if isinstance(map_size, str):
        if map_size != "match":
            raise ValueError(f"map_size must be 'match' or (W, H, D), got {map_size!r}")
        H, W = heightfield.shape
        return (W, H, DEFAULT_MATCH_DEPTH)
    W, H, D = (int(x) for x in map_size)
    if min(W, H, D) < 1:
        raise ValueError(f"map_size entries must be positive, got {map_size!r}")
    return (W, H, D)


def map_grid(heightfield, map_size) -> MapGrid:
    W, H, D = resolve_map_size(heightfield, map_size)
    return MapGrid(W, H, D, 1.0 / W, 1.0 / H, float(heightfield.depth) / D)


def _axis_points(n_map: int, n_tex: int, lo: int, hi: int):
    """Breakpoints of the cells ``lo .. hi - 1`` of an axis: cell edges and texel centres inside.

    Returns ``(points, starts, ends)``: cell ``k`` spans ``points[starts[k] : ends[k] + 1]``.
    """
    edges = np.arange(lo, hi + 1, dtype=np.float64) / n_map
    i_lo = math.floor(edges[0] * n_tex - 0.5)
    i_hi = math.ceil(edges[-1] * n_tex - 0.5)
    centres = (np.arange(i_lo, i_hi + 1, dtype=np.float64) + 0.5) / n_tex
    centres = centres[(centres > edges[0]) & (centres < edges[-1])]
    points = np.unique(np.concatenate([edges, centres]))
    starts = np.searchsorted(points, edges[:-1])
    ends = np.searchsorted(points, edges[1:])
    return points, starts, ends


def column_extrema(heightfield, W: int, H: int, pad: int):
    """``(hmax, hmin)``, shape ``(H + 2 pad, W + 2 pad)``: exact extrema of the bilinear surface
    over the footprint of every voxel column ``i in [-pad, W + pad)``, ``j in [-pad, H + pad)``,
    under the height field's addressing."""
    Hh, Wh = heightfield.shape
    xs, xs0, xs1 = _axis_points(W, Wh, -pad, W + pad)
    ys, ys0, ys1 = _axis_points(H, Hh, -pad, H + pad)
    uv = np.empty((ys.size, xs.size, 2))
    uv[..., 0] = xs[None, :]
    uv[..., 1] = ys[:, None]
    g = heightfield.sample(uv)
    out = []
    for ufunc in (np.maximum, np.minimum):
        r = ufunc(ufunc.reduceat(g, xs0, axis=1), g[:, xs1])
        r = ufunc(ufunc.reduceat(r, ys0, axis=0), r[ys1, :])
        out.append(r)
    return out[0], out[1]


def _centre_heights(heightfield, W: int, H: int, pad: int) -> np.ndarray:
    u = (np.arange(-pad, W + pad) + 0.5) / W
    v = (np.arange(-pad, H + pad) + 0.5) / H
    uv = np.empty((v.size, u.size, 2))
    uv[..., 0] = u[None, :]
    uv[..., 1] = v[:, None]
    return heightfield.sample(uv)


def edt_pad(grid: MapGrid) -> int:
    """Columns beyond the domain that can hold a voxel's nearest solid (or free) cell."""
    return int(math.ceil((grid.D + 1) * grid.dz / min(grid.du, grid.dv))) + 1


def volume_bounds(heightfield, grid: MapGrid, pad: int = 0, safe: bool = True) -> dict:
    """Distance bounds at the centres of the voxels ``i in [-pad, W + pad)`` (likewise ``j``),
    all ``k``; arrays ``(D, H + 2 pad, W + 2 pad)`` float64.

    ``safe=True``: ``"E_lb"`` (lower bound of the distance to the solid), ``"F_lb"`` (lower bound of
    the distance to free space; 0 in free cells) and ``"E_safe"`` (the EDT to the flags dilated by
    one voxel, minus half a voxel diagonal, clipped at 0: safe under trilinear reads).  ``safe=False``: ``"E_centres"`` (Donnelly's
    EDT between centres) and ``"solid_centres"`` (bool: the centre is in the solid).
    """
    e = edt_pad(grid)
    p = pad + e
    D = grid.D
    sampling = (grid.dz, grid.dv, grid.du)
    k = np.arange(-1, D + 1, dtype=np.float64)[:, None, None]  # one layer below, one above
    out = {}
    if safe:
        hmax, hmin = column_extrema(heightfield, grid.W, grid.H, p)
        solid = (k / D) <= hmax[None]
        free = ((k + 1) / D) > hmin[None]
        hd = grid.half_diag
        edt_solid = ndimage.distance_transform_edt(~solid, sampling=sampling)
        edt_free = ndimage.distance_transform_edt(~free, sampling=sampling)
        # the flags dilated by one voxel along every axis (3 x 3 x 3): see "Safety" above
        grown = ndimage.binary_dilation(solid, structure=np.ones((3, 3, 3), dtype=bool))
        edt_grown = ndimage.distance_transform_edt(~grown, sampling=sampling)
        crop = (slice(1, D + 1), slice(e, e + grid.H + 2 * pad), slice(e, e + grid.W + 2 * pad))
        out["E_lb"] = np.maximum(edt_solid[crop] - hd, 0.0)
        out["F_lb"] = np.maximum(edt_free[crop] - hd, 0.0)
        out["E_safe"] = np.maximum(edt_grown[crop] - hd, 0.0)
    else:
        hc = _centre_heights(heightfield, grid.W, grid.H, p)
        solid = ((k + 0.5) / D) <= hc[None]
        solid[0] = True  # below the floor
        edt_solid = ndimage.distance_transform_edt(~solid, sampling=sampling)
        crop = (slice(1, D + 1), slice(e, e + grid.H + 2 * pad), slice(e, e + grid.W + 2 * pad))
        out["E_centres"] = edt_solid[crop]
        out["solid_centres"] = solid[crop]
    return out


def euclidean_params(map_size, storage: str, safe: bool) -> dict:
    return {"map_size": list(map_size), "storage": storage, "safe": bool(safe)}


def bake_euclidean(heightfield, map_size=(256, 256, 16), storage: str = "float32", safe: bool = True) -> DistanceMap:
    """Bake ``E`` (see the module docstring) for ``heightfield``; ``map_size`` is ``(W, H, D)``.

    The uint8 range is ``depth`` (Donnelly's ``min(dist / depth, 1)``).
    """
    if storage not in STORAGES:
        raise ValueError(f"storage must be one of {STORAGES}, got {storage!r}")
    start = time.perf_counter()
    grid = map_grid(heightfield, map_size)
    if heightfield.depth <= 0:
        raise ValueError("a distance map needs depth > 0 (depth = 0 is plain texture mapping)")
    b = volume_bounds(heightfield, grid, 0, safe)
    dist = b["E_safe"] if safe else b["E_centres"]
    values, scale = quantise(dist, storage, float(heightfield.depth))
    return DistanceMap(
        values=values,
        kind="euclidean",
        params=euclidean_params((grid.W, grid.H, grid.D), storage, safe),
        scale=scale,
        bake_seconds=time.perf_counter() - start,
        heightfield_digest=heightfield.digest(),
    )
