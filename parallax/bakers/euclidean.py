"""The Euclidean distance map ``E`` of Donnelly (GPU Gems 2, ch. 8) over the relief volume.

Grid and units
--------------
``values[k, j, i]`` is voxel ``(i, j, k)`` of a ``(D, H, W)`` grid over ``(w, v, u)``; its centre
is ``c = ((i + .5) / W, (j + .5) / H, (k + .5) / D)``.  Distances are physical, in texture units:
the voxel spacing is ``(du, dv, dz) = (1 / W, 1 / H, depth / D)``.  The solid is
``w <= h(u, v)`` with ``h`` the *bilinear* surface of the height field (its addressing decides what
lies beyond the tile), and also everything below ``w = 0`` (the relief has a floor).

The safe construction (``safe=True``): exact box distances, read nearest
-----------------------------------------------------------------------
The tracer reads a safe map at the voxel that holds its point (a *nearest* read: one stored value
per step, no interpolation), so a value is safe when it is at most ``E(X)`` for every point ``X`` of
its voxel *box* ``C = [i/W, (i+1)/W] x [j/H, (j+1)/H] x [k/D, (k+1)/D]``: the stored value is a lower
bound of the distance from the box to the solid, ``dist(C, S) = min over X in C of E(X)``.

It is computed exactly for a slightly larger solid.  The height map's *patches* (the squares
between four texel centres, where the surface is one bilinear piece) cover the plane; over a patch
``P`` the bilinear surface is at most ``hmax_P``, the largest of its four texels (a bilinear
function on a rectangle is extremal at the corners), so the solid lies inside the union of prisms
``P x (-inf, hmax_P]`` (the floor ``w <= 0`` included).  A superset is nearer than the solid, so
``min over P of dist(C, prism_P) <= dist(C, S)``: safe.  The distance from a box to a prism is
``sqrt(gu^2 + gv^2 + max(0, z0 - hmax_P depth)^2)`` (``gu``, ``gv`` the gaps between their
intervals along ``u`` and ``v``; ``z0 = k depth / D`` the box's bottom; 0 gap where they
overlap), and the minimum over all patches separates along ``u`` and ``v``: two passes of a
lower-envelope transform per layer (Felzenszwalb & Huttenlocher's algorithm, ``_box_distance.pyx``),
exact and linear in the patches.  Nothing is stacked on top: no half-diagonal, no dilation, no
Lipschitz margin.  The only slack is the patch maximum (zero over flat ground, at most one patch's
rise on a slope) and the box itself: a ray stalls (reads 0) only inside a voxel that touches a
prism, so the tracer's finish (``_distance_trace.pyx``) takes over within about a voxel of the
surface.

Patches are taken with the height field's addressing (wrapped for ``repeat``, the clamped surface
for ``clamp``) on a band around the tile wider than the relief depth: no distance exceeds the
distance to the floor, ``k depth / D <= depth``, so farther patches cannot matter.  (For a very deep
relief the band is capped at one tile each side and every value at the band's width, which keeps it
a lower bound.)

Resolution (``map_size = "auto"``)
----------------------------------
Voxels of one texel for height maps up to 256 texels a side, two texels beyond; layers so that a
voxel is about as tall as it is wide, ``D = ceil(depth / voxel width)``, between 4 and
:data:`MAX_LAYERS`.  Bricks076C (1024², depth 0.08) gives 512 x 512 x 41: 10.3 MiB in ``uint8``.
``"match"`` is one voxel per texel with the same rule for the layers.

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

from raster.threads import resolve_threads

from ._box_distance import box_distance_volume
from .distance_map import STORAGES, DistanceMap, quantise

__all__ = [
    "MapGrid", "map_grid", "resolve_map_size", "column_extrema", "volume_bounds", "box_distances",
    "bake_euclidean", "MAX_LAYERS", "MIN_LAYERS",
]

#: Layers of an ``"auto"`` / ``"match"`` map: a voxel about as tall as it is wide, within these.
MIN_LAYERS = 4
MAX_LAYERS = 64
#: Height maps up to this many texels a side get one-texel voxels from ``"auto"``; larger ones two.
AUTO_ONE_TEXEL_MAX = 256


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


def policy_layers(depth: float, W: int, H: int) -> int:
    """Layers so that a voxel is about as tall as it is wide: ``ceil(depth / voxel width)``,
    between :data:`MIN_LAYERS` and :data:`MAX_LAYERS` (the cap keeps a deep relief's map small;
    its voxels are then taller than wide)."""
    width = 1.0 / max(W, H)
    n = math.ceil(depth / width - 1e-9) if depth > 0 and math.isfinite(depth) else MIN_LAYERS
    return int(min(max(n, MIN_LAYERS), MAX_LAYERS))


def resolve_map_size(heightfield, map_size) -> tuple[int, int, int]:
    """``(W, H, D)`` from ``map_size``: ``"auto"`` (the resolution policy in the module docstring),
    ``"match"`` (one voxel per texel, the same layer rule) or a 3-sequence of positive ints."""
    if isinstance(map_size, str):
        H, W = heightfield.shape
        if map_size == "auto":
            s = 1 if max(W, H) <= AUTO_ONE_TEXEL_MAX else 2
            W, H = -(-W // s), -(-H // s)
        elif map_size != "match":
            raise ValueError(f"map_size must be 'auto', 'match' or (W, H, D), got {map_size!r}")
        return (W, H, policy_layers(float(heightfield.depth), W, H))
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

    ``safe=True``: ``"E_lb"`` (lower bound of the distance from the centre to the solid) and
    ``"F_lb"`` (lower bound of the distance to free space; 0 in free cells), from an EDT between
    centres of flagged cells (a cell is solid when it meets the solid) minus half a voxel diagonal;
    the paper's refined bake needs both.  ``safe=False``: ``"E_centres"`` (Donnelly's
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
        crop = (slice(1, D + 1), slice(e, e + grid.H + 2 * pad), slice(e, e + grid.W + 2 * pad))
        out["E_lb"] = np.maximum(edt_solid[crop] - hd, 0.0)
        out["F_lb"] = np.maximum(edt_free[crop] - hd, 0.0)
    else:
        hc = _centre_heights(heightfield, grid.W, grid.H, p)
        solid = ((k + 0.5) / D) <= hc[None]
        solid[0] = True  # below the floor
        edt_solid = ndimage.distance_transform_edt(~solid, sampling=sampling)
        crop = (slice(1, D + 1), slice(e, e + grid.H + 2 * pad), slice(e, e + grid.W + 2 * pad))
        out["E_centres"] = edt_solid[crop]
        out["solid_centres"] = solid[crop]
    return out


def box_distances(heightfield, grid: MapGrid, num_threads: int | None = None) -> np.ndarray:
    """``(D, H, W)`` float64: for every voxel box, the exact distance (texture units) to the prisms
    of the height map's patches, a lower bound of its distance to the solid (module docstring)."""
    Hh, Wh = heightfield.shape
    depth = float(heightfield.depth)
    # patches within the relief depth of the tile, at most one tile each side
    pu = min(math.ceil(depth * Wh) + 2, Wh + 2)
    pv = min(math.ceil(depth * Hh) + 2, Hh + 2)
    mode = "wrap" if heightfield.addressing == "repeat" else "edge"
    h = np.pad(heightfield.heights.astype(np.float64), ((pv, pv + 1), (pu, pu + 1)), mode=mode)
    hmax = np.maximum(np.maximum(h[:-1, :-1], h[:-1, 1:]), np.maximum(h[1:, :-1], h[1:, 1:]))
    out = np.empty((grid.D, grid.H, grid.W), dtype=np.float64)
    box_distance_volume(np.ascontiguousarray(hmax), (0.5 - pu) / Wh, (0.5 - pv) / Hh, 1.0 / Wh, 1.0 / Hh,
                        depth, out, resolve_threads(num_threads))
    # patches beyond the band are at least this far from every box of the tile
    np.minimum(out, min((pu - 0.5) / Wh, (pv - 0.5) / Hh), out=out)
    return out


def euclidean_params(map_size, storage: str, safe: bool) -> dict:
    return {"map_size": list(map_size), "storage": storage, "safe": bool(safe)}


def bake_euclidean(heightfield, map_size="auto", storage: str = "uint8", safe: bool = True,
                   num_threads: int | None = None, box: np.ndarray | None = None) -> DistanceMap:
    """Bake ``E`` (see the module docstring) for ``heightfield``; ``map_size`` is ``"auto"``,
    ``"match"`` or ``(W, H, D)``.

    The uint8 range is ``depth`` (Donnelly's ``min(dist / depth, 1)``; no distance to the solid
    exceeds the depth, because the floor is that close).  ``extra["read"]`` tells the tracer how to
    read the map: ``"nearest"`` (safe) or ``"trilinear"`` (Donnelly's textbook map).  ``box``: the
    box distances (:func:`box_distances`) when the caller has computed them (``safe`` only).
    """
    if storage not in STORAGES:
        raise ValueError(f"storage must be one of {STORAGES}, got {storage!r}")
    if heightfield.depth <= 0:
        raise ValueError("a distance map needs depth > 0 (depth = 0 is plain texture mapping)")
    start = time.perf_counter()
    grid = map_grid(heightfield, map_size)
    if safe:
        dist = box if box is not None else box_distances(heightfield, grid, num_threads)
    else:
        dist = volume_bounds(heightfield, grid, 0, safe=False)["E_centres"]
    values, scale = quantise(dist, storage, float(heightfield.depth))
    return DistanceMap(
        values=values,
        kind="euclidean",
        params=euclidean_params((grid.W, grid.H, grid.D), storage, safe),
        scale=scale,
        bake_seconds=time.perf_counter() - start,
        heightfield_digest=heightfield.digest(),
        extra={"read": "nearest" if safe else "trilinear"},
    )
