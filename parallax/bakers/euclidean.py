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
between four texel centres, where the surface is one bilinear piece) cover the plane; cut each into
four *half-patches* (quarters).  Over a half-patch ``Q`` the surface is bilinear again, so at most
``hmax_Q``, the largest of its four corner values (a bilinear function on a rectangle is extremal
at the corners; the corners are a texel, two edge midpoints, the means of two texels, and the
patch's centre, the mean of four: :func:`half_patch_maxima`), so the solid lies inside the union of
prisms ``Q x (-inf, hmax_Q]`` (the floor ``w <= 0`` included).  A superset is nearer than the
solid, so ``min over Q of dist(C, prism_Q) <= dist(C, S)``: safe.  The distance from a box to a
prism is ``sqrt(gu^2 + gv^2 + max(0, z0 - hmax_Q depth)^2)`` (``gu``, ``gv`` the gaps between
their intervals along ``u`` and ``v``; ``z0 = k depth / D`` the box's bottom; 0 gap where they
overlap), and the minimum over all half-patches separates along ``u`` and ``v``: two passes of a
lower-envelope transform per layer (Felzenszwalb & Huttenlocher's algorithm, ``_box_distance.pyx``),
exact and linear in the half-patches.  Nothing is stacked on top: no half-diagonal, no dilation, no
Lipschitz margin.  The only slack is the half-patch maximum (zero over flat ground, at most half a
patch's rise on a slope, where whole patches stand a whole rise above it: measured in
``docs/performance.md``, "Distance maps, sixth session") and the box itself: a ray stalls (reads 0)
only inside a voxel that touches a prism, so the tracer's finish (``_distance_trace.pyx``) takes
over within about a voxel of the surface.  A height map whose band holds more than a quarter of
:data:`raster.limits.MAX_BAKE_PATCHES` patches (a 4096² map, say) takes whole patches instead, each
under its highest texel: four times fewer prisms, within the memory budget, safe by the same
argument.

Patches are taken with the height field's addressing (wrapped for ``repeat``, the clamped surface
for ``clamp``) on a band around the tile wider than the relief depth: no distance exceeds the
distance to the floor, ``k depth / D <= depth``, so farther patches cannot matter.  (For a very deep
relief the band is capped at one tile each side, and narrower where the patches would exceed
:data:`raster.limits.MAX_BAKE_PATCHES`, and every value at the band's width, which keeps it a lower
bound: :func:`patch_band`.)

Resolution (``map_size = "auto"``)
----------------------------------
Voxels of one texel for height maps up to 256 texels a side, two texels beyond; layers so that a
voxel is about as tall as it is wide, ``D = ceil(depth / voxel width)``, between 4 and
:data:`MAX_LAYERS`.  Bricks076C (1024², depth 0.08) gives 512 x 512 x 41: 10.3 MiB in ``uint8``.
A map over :data:`raster.limits.MAX_BAKE_VOXELS` gets wider voxels (three texels, four, ...)
until it fits: a 4096² height map at depth 0.05 gives 820 x 820 x 41.  ``"match"`` is one voxel
per texel with the same rule for the layers; it, and an explicit ``(W, H, D)``, over the limit is
refused with a ``ValueError`` that names it.

Memory: every bake stays within the budget of :mod:`raster.limits` at any accepted depth.  The
exact EDT of the textbook map (and of the paper's refined map) runs over the map plus a band of
:func:`edt_pad` columns; it is computed by scipy's feature transform and converted to distances
one cropped layer at a time (:func:`_crop_edt`, about 14 bytes a voxel instead of 50), and when
the band would take the domain over :data:`raster.limits.MAX_BAKE_DOMAIN_VOXELS` it narrows, with
every value capped at the band's width (a lower bound, see :func:`volume_bounds`).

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

from raster import limits
from raster.threads import resolve_threads

from ..heightfield import FLAT_RELIEF_TEXELS, bilinear_sample, block_maxima
from ._box_distance import box_distance_volume
from .distance_map import STORAGES, DistanceMap, quantise

__all__ = [
    "MapGrid", "map_grid", "resolve_map_size", "column_extrema", "volume_bounds", "box_distances",
    "bake_euclidean", "check_relief", "check_voxels", "domain_voxels", "MAX_LAYERS", "MIN_LAYERS",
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


def check_voxels(size, what: str = "map_size") -> tuple[int, int, int]:
    """``size`` ``(W, H, D)``, refused (``ValueError`` naming the limit) when it has more voxels
    than :data:`raster.limits.MAX_BAKE_VOXELS`."""
    W, H, D = size
    if W * H * D > limits.MAX_BAKE_VOXELS:
        raise ValueError(limits.limit_error(f"{what} [{W}, {H}, {D}]'s voxel count", W * H * D, "MAX_BAKE_VOXELS",
                                            limits.MAX_BAKE_VOXELS))
    return (W, H, D)


def check_relief(heightfield) -> None:
    """A bake needs a relief: ``ValueError`` for a flat one (``HeightField.flat``, depth 0 included)."""
    if heightfield.flat:
        raise ValueError(f"a distance map needs a relief, and depth {heightfield.depth:g} is flat (under "
                         f"{FLAT_RELIEF_TEXELS:g} texel deep; the methods trace it as plain texture mapping)")


def resolve_map_size(heightfield, map_size) -> tuple[int, int, int]:
    """``(W, H, D)`` from ``map_size``: ``"auto"`` (the resolution policy in the module docstring),
    ``"match"`` (one voxel per texel, the same layer rule) or a 3-sequence of positive ints.

    ``"auto"`` never exceeds :data:`raster.limits.MAX_BAKE_VOXELS`: when the policy's map would,
    its voxels grow (three texels, four, ...) until it fits.  ``"match"`` and explicit sizes over
    the limit are refused with a ``ValueError`` naming it.
    """
    if isinstance(map_size, str):
        H, W = heightfield.shape
        depth = float(heightfield.depth)
        if map_size == "auto":
            s = 1 if max(W, H) <= AUTO_ONE_TEXEL_MAX else 2
            while True:
                w, h = -(-W // s), -(-H // s)
                d = policy_layers(depth, w, h)
                if w * h * d <= limits.MAX_BAKE_VOXELS:
                    return (w, h, d)
                s += 1
        if map_size != "match":
            raise ValueError(f"map_size must be 'auto', 'match' or (W, H, D), got {map_size!r}")
        return check_voxels((W, H, policy_layers(depth, W, H)), "map_size 'match'")
    W, H, D = (int(x) for x in map_size)
    if min(W, H, D) < 1:
        raise ValueError(f"map_size entries must be positive, got {map_size!r}")
    return check_voxels((W, H, D))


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


#: Surface points evaluated at once by :func:`column_extrema` and :func:`_centre_heights` (the
#: bilinear evaluation holds about ten float64 temporaries a point): 2^20, 80 MiB.
CHUNK_POINTS = 1 << 20


def _grid_heights(h64: np.ndarray, addressing: str, xs: np.ndarray, ys: np.ndarray) -> np.ndarray:
    """``h(xs[i], ys[j])`` on the grid ``ys x xs``: :meth:`HeightField.sample`'s arithmetic."""
    uv = np.empty((ys.size, xs.size, 2))
    uv[..., 0] = xs[None, :]
    uv[..., 1] = ys[:, None]
    return bilinear_sample(h64, addressing, uv)


def column_extrema(heightfield, W: int, H: int, pad: int):
    """``(hmax, hmin)``, shape ``(H + 2 pad, W + 2 pad)``: exact extrema of the bilinear surface
    over the footprint of every voxel column ``i in [-pad, W + pad)``, ``j in [-pad, H + pad)``,
    under the height field's addressing.  Evaluated a band of rows at a time (at most about
    :data:`CHUNK_POINTS` surface points at once; the extrema are exact, so the same values)."""
    Hh, Wh = heightfield.shape
    xs, xs0, xs1 = _axis_points(W, Wh, -pad, W + pad)
    ys, ys0, ys1 = _axis_points(H, Hh, -pad, H + pad)
    h64 = heightfield.heights.astype(np.float64)
    rows = ys0.size
    per_row = max(1, -(-ys.size // rows)) + 1  # points of one voxel row, its end point included
    step = max(1, CHUNK_POINTS // (per_row * xs.size))
    hmax = np.empty((rows, xs0.size))
    hmin = np.empty((rows, xs0.size))
    for r0 in range(0, rows, step):
        r1 = min(rows, r0 + step)
        p0, p1 = ys0[r0], ys1[r1 - 1] + 1
        g = _grid_heights(h64, heightfield.addressing, xs, ys[p0:p1])
        for ufunc, out in ((np.maximum, hmax), (np.minimum, hmin)):
            r = ufunc(ufunc.reduceat(g, xs0, axis=1), g[:, xs1])
            out[r0:r1] = ufunc(ufunc.reduceat(r, ys0[r0:r1] - p0, axis=0), r[ys1[r0:r1] - p0, :])
    return hmax, hmin


def _centre_heights(heightfield, W: int, H: int, pad: int) -> np.ndarray:
    u = (np.arange(-pad, W + pad) + 0.5) / W
    v = (np.arange(-pad, H + pad) + 0.5) / H
    h64 = heightfield.heights.astype(np.float64)
    out = np.empty((v.size, u.size))
    step = max(1, CHUNK_POINTS // u.size)
    for r0 in range(0, v.size, step):
        out[r0 : r0 + step] = _grid_heights(h64, heightfield.addressing, u, v[r0 : r0 + step])
    return out


def edt_pad(grid: MapGrid) -> int:
    """Columns beyond the domain that can hold a voxel's nearest solid (or free) cell."""
    return int(math.ceil((grid.D + 1) * grid.dz / min(grid.du, grid.dv))) + 1


def domain_voxels(grid: MapGrid, band: int) -> int:
    """Voxels of the EDT's working domain with ``band`` columns (and rows) around the tile: the
    ``D + 2`` layers (one below the floor, one above the top) of ``(W + 2 band) x (H + 2 band)``."""
    return (grid.D + 2) * (grid.H + 2 * band) * (grid.W + 2 * band)


def _crop_edt(background: np.ndarray, sampling, crop, layer):
    """Scipy's exact EDT (``ndimage.distance_transform_edt(~background, sampling)``: the distance
    from every voxel to the nearest ``background`` voxel), evaluated only on ``crop`` and handed to
    ``layer(k, distances)`` one cropped layer at a time.

    The same values, bit for bit: the feature transform is scipy's, the distances its formula
    (integer offsets times the spacing, squared, summed over the axes in order, square root).  It
    holds the feature transform (12 bytes a voxel) and one layer, where scipy's distances hold
    about 50 bytes a voxel at once.
    """
    ft = ndimage.distance_transform_edt(~background, sampling=sampling, return_distances=False,
                                        return_indices=True)
    ks, js, is_ = crop
    jj = np.arange(js.start, js.stop, dtype=np.int32)[:, None]
    ii = np.arange(is_.start, is_.stop, dtype=np.int32)[None, :]
    s0, s1, s2 = (float(x) for x in sampling)
    for k, kk in enumerate(range(ks.start, ks.stop)):
        d = (ft[0, kk, js, is_] - np.int32(kk)).astype(np.float64)
        d *= s0
        acc = d * d
        d = (ft[1, kk, js, is_] - jj).astype(np.float64)
        d *= s1
        acc += d * d
        d = (ft[2, kk, js, is_] - ii).astype(np.float64)
        d *= s2
        acc += d * d
        layer(k, np.sqrt(acc))


def _edt_band(heightfield, grid: MapGrid, pad: int) -> tuple[int, bool]:
    """``(band, capped)``: the EDT's band of columns around the cropped domain (see
    :func:`volume_bounds`) and whether it had to narrow below :func:`edt_pad` (values capped)."""
    e = edt_pad(grid)
    capped = domain_voxels(grid, pad + e) > limits.MAX_BAKE_DOMAIN_VOXELS
    if capped and heightfield.addressing == "repeat":
        # A repeating solid has a copy of every point within half a tile of any voxel: a band of
        # half a tile gives the exact distances (no cap), however deep the relief.
        e = min(e, max(-(-grid.W // 2), -(-grid.H // 2)) + 1)
        capped = domain_voxels(grid, pad + e) > limits.MAX_BAKE_DOMAIN_VOXELS
    if capped:
        if domain_voxels(grid, pad + 1) > limits.MAX_BAKE_DOMAIN_VOXELS:
            raise ValueError(limits.limit_error(
                f"the bake's working domain ({grid.W}x{grid.H}x{grid.D} voxels with a band of {pad + 1})",
                domain_voxels(grid, pad + 1), "MAX_BAKE_DOMAIN_VOXELS", limits.MAX_BAKE_DOMAIN_VOXELS))
        lo, hi = 1, e  # the widest band that fits: domain(pad + lo) fits, domain(pad + hi) does not
        while hi - lo > 1:
            mid = (lo + hi) // 2
            lo, hi = (mid, hi) if domain_voxels(grid, pad + mid) <= limits.MAX_BAKE_DOMAIN_VOXELS else (lo, mid)
        e = lo
    return e, capped


def _bound_layers(arr, offset: float, cap: float | None, lower_float32: bool):
    """The writer of one bound's layers into ``arr``: each layer's distances capped at ``cap`` (a
    narrowed band), minus ``offset`` (at least 0), and for ``lower_float32`` rounded toward zero."""

    def layer(i, dist):
        if cap is not None:
            np.minimum(dist, cap, out=dist)
        if offset:
            dist = np.maximum(dist - offset, 0.0)
        if lower_float32:
            low = dist.astype(np.float32)
            over = low.astype(np.float64) > dist  # float32 rounding must not raise a bound
            low[over] = np.nextafter(low[over], np.float32(-1))
            arr[i] = low
        else:
            arr[i] = dist

    return layer


def volume_bounds(heightfield, grid: MapGrid, pad: int = 0, safe: bool = True, lower_float32: bool = False) -> dict:
    """Distance bounds at the centres of the voxels ``i in [-pad, W + pad)`` (likewise ``j``),
    all ``k``; arrays ``(D, H + 2 pad, W + 2 pad)`` float64 (``lower_float32``: float32 rounded
    toward zero, the form the refined sweep reads).

    ``safe=True``: ``"E_lb"`` (lower bound of the distance from the centre to the solid) and
    ``"F_lb"`` (lower bound of the distance to free space; 0 in free cells), from an EDT between
    centres of flagged cells (a cell is solid when it meets the solid) minus half a voxel diagonal;
    the paper's refined bake needs both.  ``safe=False``: ``"E_centres"`` (Donnelly's
    EDT between centres) and ``"solid_centres"`` (bool: the centre is in the solid).

    The EDT runs over the cropped domain plus a band of :func:`edt_pad` columns, where every
    nearest cell lies; when that domain would exceed :data:`raster.limits.MAX_BAKE_DOMAIN_VOXELS`
    (a relief deep for its width), ``repeat`` first takes a band of half a tile (a repeating
    solid has a copy of every cell within it: the same distances), and if that does not fit
    either (``clamp``) the band narrows to what fits and every distance stops at the band's width
    (cells beyond it are at least that far), which keeps every value a lower bound of the full
    computation's (``out["band_capped"]`` says so).  A ``pad`` that leaves no room for a band of
    one column is refused (``ValueError``).
    """
    e, capped = _edt_band(heightfield, grid, pad)
    cap = e * min(grid.du, grid.dv) if capped else math.inf  # the nearest cell outside the band
    p = pad + e
    D = grid.D
    sampling = (grid.dz, grid.dv, grid.du)
    k = np.arange(-1, D + 1, dtype=np.float64)[:, None, None]  # one layer below, one above
    crop = (slice(1, D + 1), slice(e, e + grid.H + 2 * pad), slice(e, e + grid.W + 2 * pad))
    shape = (D, grid.H + 2 * pad, grid.W + 2 * pad)
    out = {"band_capped": capped}

    def keep(name, offset):
        out[name] = np.empty(shape, dtype=np.float32 if lower_float32 else np.float64)
        return _bound_layers(out[name], offset, cap if capped else None, lower_float32)

    if safe:
        hmax, hmin = column_extrema(heightfield, grid.W, grid.H, p)
        hd = grid.half_diag
        solid = (k / D) <= hmax[None]
        del hmax
        _crop_edt(solid, sampling, crop, keep("E_lb", hd))
        del solid
        free = ((k + 1) / D) > hmin[None]
        _crop_edt(free, sampling, crop, keep("F_lb", hd))
    else:
        hc = _centre_heights(heightfield, grid.W, grid.H, p)
        solid = ((k + 0.5) / D) <= hc[None]
        solid[0] = True  # below the floor
        _crop_edt(solid, sampling, crop, keep("E_centres", 0.0))
        out["solid_centres"] = solid[crop].copy()
    return out


def patch_band(heightfield) -> tuple[int, int]:
    """``(pu, pv)``: the patches (texel cells) each side of the tile that :func:`box_distances`
    takes, in ``u`` and ``v``: those within the relief depth, at most one tile each side, and
    fewer when the tile and its band would exceed :data:`raster.limits.MAX_BAKE_PATCHES` (a deep
    relief on a large map; every value then stops at the narrower band's width, still a lower
    bound).  A height map too large for any band is refused (``ValueError``)."""
    Hh, Wh = heightfield.shape
    depth = float(heightfield.depth)
    pu = min(math.ceil(depth * Wh) + 2, Wh + 2)
    pv = min(math.ceil(depth * Hh) + 2, Hh + 2)

    def patches(a, b):
        return (Wh + 2 * a + 1) * (Hh + 2 * b + 1)

    if patches(2, 2) > limits.MAX_BAKE_PATCHES:
        raise ValueError(limits.limit_error(f"the height map's patches with their band ({Wh}x{Hh} texels)",
                                            patches(2, 2), "MAX_BAKE_PATCHES", limits.MAX_BAKE_PATCHES))
    if patches(pu, pv) > limits.MAX_BAKE_PATCHES:
        # the same band in texture units on both axes, as wide as fits
        lo, hi = 0.0, max(pu / Wh, pv / Hh)
        for _ in range(60):
            mid = 0.5 * (lo + hi)
            a, b = min(pu, max(2, int(mid * Wh))), min(pv, max(2, int(mid * Hh)))
            lo, hi = (mid, hi) if patches(a, b) <= limits.MAX_BAKE_PATCHES else (lo, mid)
        pu, pv = min(pu, max(2, int(lo * Wh))), min(pv, max(2, int(lo * Hh)))
    return pu, pv


def half_patch_maxima(h: np.ndarray) -> np.ndarray:
    """``(2 R, 2 C)`` float64: the largest height of the bilinear surface over each quarter of the
    ``R x C`` patches between the texels ``h`` ``(R + 1, C + 1)``, row-major (quarter ``(2 b + y,
    2 a + x)`` is the ``(x, y)`` half of patch ``(a, b)``).  Over a sub-rectangle a bilinear patch is
    bilinear again, so its largest value is at one of the quarter's corners: a texel, the middle of
    an edge (the mean of two texels) or the patch's centre (the mean of four), each rounded up."""
    h = np.asarray(h, dtype=np.float64)
    R, C = h.shape[0] - 1, h.shape[1] - 1
    g = np.empty((2 * R + 1, 2 * C + 1))
    up = np.inf
    g[0::2, 0::2] = h
    g[0::2, 1::2] = np.nextafter(0.5 * (h[:, :-1] + h[:, 1:]), up)
    g[1::2, 0::2] = np.nextafter(0.5 * (h[:-1] + h[1:]), up)
    g[1::2, 1::2] = np.nextafter(0.25 * ((h[:-1, :-1] + h[:-1, 1:]) + (h[1:, :-1] + h[1:, 1:])), up)
    return np.ascontiguousarray(np.maximum(np.maximum(g[:-1, :-1], g[:-1, 1:]), np.maximum(g[1:, :-1], g[1:, 1:])))


def box_distances(heightfield, grid: MapGrid, num_threads: int | None = None) -> np.ndarray:
    """``(D, H, W)`` float64: for every voxel box, the exact distance (texture units) to the prisms
    of the height map's patches, a lower bound of its distance to the solid (module docstring)."""
    Hh, Wh = heightfield.shape
    depth = float(heightfield.depth)
    pu, pv = patch_band(heightfield)
    mode = "wrap" if heightfield.addressing == "repeat" else "edge"
    h = np.pad(heightfield.heights, ((pv, pv + 1), (pu, pu + 1)), mode=mode)
    # half-patches, four to a patch, when they fit the memory budget (a large map's band would not:
    # it takes whole patches, each under its highest texel, safe and a little looser)
    halves = 4 * (h.shape[0] - 1) * (h.shape[1] - 1) <= limits.MAX_BAKE_PATCHES
    if halves:
        hmax = half_patch_maxima(h)
    else:
        hmax = block_maxima(h, repeat=False, shift=0).astype(np.float64)  # each patch's highest texel
    del h
    width = 0.5 if halves else 1.0
    out = np.empty((grid.D, grid.H, grid.W), dtype=np.float64)
    box_distance_volume(hmax, (0.5 - pu) / Wh, (0.5 - pv) / Hh, width / Wh, width / Hh,
                        depth, out, resolve_threads(num_threads))
    # patches beyond the band are at least this far from every box of the tile
    np.minimum(out, min((pu - 0.5) / Wh, (pv - 0.5) / Hh), out=out)
    return out


#: Changes whenever the safe construction does, so maps cached by an older one are baked again
#: (2: the prisms of half-patches, :func:`half_patch_maxima`).
CONSTRUCTION = 2


def euclidean_params(map_size, storage: str, safe: bool) -> dict:
    key = {"map_size": list(map_size), "storage": storage, "safe": bool(safe)}
    if safe:
        key["construction"] = CONSTRUCTION
    return key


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
    check_relief(heightfield)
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
