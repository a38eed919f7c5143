"""Direction-binned refined maps: ``R`` over a narrow cone of view directions (beyond the paper).

The paper refines Donnelly's map over every view direction up to ``max_angle`` from the normal; on
real relief that map hardly differs from ``E`` (``docs/tradeoff.md``), because among so many
directions some always head straight into the nearest wall.  A *bin* is a narrow cone of unit
directions ``K = {d : angle(d, a) <= theta}`` around an axis ``a``; its map stores, per voxel, a
lower bound of the distance a ray of ``K`` can travel from anywhere in the voxel before it meets the
solid.  A scene's rays occupy a small part of the hemisphere, so a few bins cover them, and each
ray reads the bin that holds its direction (``_distance_trace.pyx``).

What a bin map stores, and why it is safe
-----------------------------------------
Grid and voxel boxes are those of the Euclidean map (:mod:`.euclidean`), read the same way
(nearest: the value of the box that holds the point).  For a voxel box ``C`` (centre ``c``) the
value ``L(C)`` must satisfy: every ray ``X + s d`` with ``X`` in ``C`` and ``d`` in ``K`` is free
for ``0 <= s < L(C)``.  (That is a lower bound of the paper's ``R`` over ``K``, which takes the
minimum over fewer rays, only those that reach ``X`` unblocked; this construction does not use
reachability, so it is safe for *every* point of the box, reached or not.)  Two passes bound it;
each only raises a value that is already safe.

Write ``Y = X + s d = (X + s a) + s (d - a)`` with ``|d - a| <= chord = 2 sin(theta / 2)``: ``Y``
lies within ``s chord`` of the box ``C + s a`` (``C`` moved along the axis).

*1. The margin march* (``cone_march_volume``).  With ``B`` the Euclidean box distances (exact for
the prisms, :func:`.euclidean.box_distances`), every ray is free for ``s < B(C)`` (its points are
within ``s`` of ``C``).  Beyond, the distance from ``C + s a`` to the solid is at least
``b(s) = B(C_n) - |c + s a - c_n|``, ``C_n`` any voxel, here the one holding ``c + s a`` (a box
moved by ``e`` is at most ``|e|`` nearer the solid).  The *margin* ``m(s) = b(s) - s chord`` is
positive only where every such ``Y`` is free, and it falls by at most ``(1 + chord)`` per unit of
``s``.  The march starts at ``s = B(C)`` and advances by ``m(s) / (1 + chord)`` — each step
provably keeps ``m >= 0`` over the interval it crosses — until the margin drops below a quarter of
a voxel or 48 steps are taken.  (A second bound, the least ``B`` over the voxels that ``C + s a``
overlaps, was measured to buy 0.4 % of the iterations for 40 % of the bake time, and is not taken.)

*2. Interval tests against the heights* (``cone_interval_volume``).  Near a surface the margin is
only as good as the voxel-sized boxes of ``B``: a wall parallel to the axis, a texel from ``C``,
stops the march although the cone's rays would pass it for many texels.  The second pass looks at
the height map itself.  For an interval ``[s1, s2]`` of ``s`` every ``Y = X + s d`` lies in the box
``Q = C + [s1, s2] x B_K``, with ``B_K`` the exact bounds of the cone's directions along each axis
(:func:`direction_bounds`: ``d . e`` spans ``[cos(alpha + theta), cos(alpha - theta)]``, ``alpha``
the axis' angle to ``e``, clipped to ``[0, pi]``); its bottom is ``z0 + s2 lo_z`` (``lo_z < 0``:
the lowest point is at ``s2``, on the cone's steepest direction).  (Until the sixth session ``Q``
was ``C + s a`` swept over the interval and grown by ``s2 chord`` on every side, a cube holding the
ball of that radius: taller and wider than the cone's own bounds, and the bins took more steps:
``docs/performance.md``, "Distance maps, sixth session".)  The solid lies inside the prisms ``P x
(-inf, hmax_P]`` of the height map's half-patches (:mod:`.euclidean`), so when the bottom is above
the floor and above ``hmax_P`` of every half-patch ``P`` that meets ``Q``'s footprint, every ``Y``
of the interval is free.  (Half patches, not whole ones: near a rough surface the test is only as
good as the prisms' tops.)  The largest ``hmax_P`` over a rectangle of half-patches takes four
reads of a 2-D sparse table
(:func:`patch_max_table`; heights rounded *up* to 16 bits, so a maximum is never understated).
Starting from the march's value, the pass first probes ``[s, s + voxel / 8]``: a voxel that fails
(three in four of the free voxels on Bricks076C: the march already reached the relief) keeps its
value after one test.  Then it tests ``[s, s + delta]``: on success ``s`` moves to its end and
``delta`` doubles, on failure ``delta`` halves, until ``delta`` is under an eighth of a voxel, 40
tests are made, or the value reaches its cap; the value is the ``s`` reached.  Every
accepted interval adjoins the previous ones, so the rays are free on all of ``[0, s)``.

Values are capped at :data:`MAX_VALUE_DEPTHS` relief depths and rounded toward zero (float32, then
the storage's rounding down): ``L >= E`` voxel by voxel.

Cost: per voxel and bin, a march of a few map reads (at most 48) and a few interval tests of four
table reads (``_box_distance.pyx``: a row's marches advance together, ``prange`` over layers,
identical for any thread count).  Memory: one map of the Euclidean map's size per bin; while baking,
the float32 box distances and the table (``TABLE_LEVELS^2`` uint16 planes of the padded patches: 81
MiB for a 1024² height map), shared by every bin of one bake.

Choosing bins (``choose_bins``)
-------------------------------
Bin axes sit on a fixed lattice of directions, rings of constant angle from the normal spaced
``spacing = half_angle * sqrt(2)`` apart, each ring with as many axes as fit at that spacing: a
lattice fixed once, so the bins a scene picks are the same from frame to frame and their maps come
from the cache.  Each traced direction goes to the nearest lattice axis; the bins that receive any
direction are baked (at most ``max_bins``, the most populous first).  A direction farther than
``half_angle`` from every chosen axis reads ``E``, so the result stays correct for any ray.
"""

from __future__ import annotations

import math
import time

import numpy as np

from raster import limits
from raster.threads import resolve_threads

from ..vectors import unit_rows, unit_vector
from ._box_distance import cone_interval_volume, cone_march_volume
from .distance_map import STORAGES, DistanceMap, quantise
from .euclidean import CONSTRUCTION as EUCLIDEAN_CONSTRUCTION
from .euclidean import box_distances, check_relief, half_patch_maxima, map_grid

__all__ = ["Bin", "bake_cone", "cone_params", "choose_bins", "direction_bounds", "lattice_axis", "lower_float32",
           "MAX_VALUE_DEPTHS"]


#: A bin map's values are capped at this many relief depths (the uint8 range): far beyond any
#: useful step, and a cap only lowers a bound.
MAX_VALUE_DEPTHS = 16.0


class Bin(tuple):
    """``(ring, index, half_angle_deg)``: a lattice axis and the cone's half-angle (degrees)."""

    __slots__ = ()

    def __new__(cls, ring: int, index: int, half_angle: float):
        return super().__new__(cls, (int(ring), int(index), float(half_angle)))

    @property
    def half_angle(self) -> float:
        return self[2]

    @property
    def axis(self) -> np.ndarray:
        return lattice_axis(self[0], self[1], self[2])


def lower_float32(box: np.ndarray) -> np.ndarray:
    """``box`` (float64) as float32 rounded toward zero: what the cone march reads (rounding must not
    raise a bound).  Bins baked from one set of box distances share one conversion."""
    box32 = np.ascontiguousarray(box, dtype=np.float32)
    over = box32.astype(np.float64) > box
    box32[over] = np.nextafter(box32[over], np.float32(-1))
    return box32


#: Levels of the patch-maximum table per axis: interval boxes up to ``2^TABLE_LEVELS - 1`` patches
#: a side are tested with four reads.
TABLE_LEVELS = 6
#: The most interval tests per voxel, and the shortest interval tried (in voxels), of pass 2.
INTERVAL_TESTS = 40
INTERVAL_LEAST_STEP = 1.0 / 8.0
#: Changes whenever the construction does, so maps cached by an older one are baked again.
CONSTRUCTION = 5


def direction_bounds(axis, half_angle: float) -> np.ndarray:
    """``(lo_x, hi_x, lo_y, hi_y, lo_z)``: the least and greatest ``x`` and ``y``, and the least
    ``z``, of the unit directions within ``half_angle`` degrees of the unit ``axis``.  A direction
    ``d`` at angle ``beta <= theta`` from ``a`` makes with a coordinate axis ``e`` an angle within
    ``theta`` of ``alpha = angle(a, e)`` (the triangle inequality on the sphere), and both ends are
    reached on the great circle through ``a`` and ``e``, so ``d . e`` spans exactly
    ``[cos(min(pi, alpha + theta)), cos(max(0, alpha - theta))]``.  Each end is widened by 1e-12: the
    interval tests must not narrow by rounding."""
    a = np.asarray(axis, dtype=np.float64)
    theta = math.radians(half_angle)
    out = []
    for k in range(3):
        alpha = math.acos(max(-1.0, min(1.0, float(a[k]))))
        lo = math.cos(min(math.pi, alpha + theta)) - 1e-12
        hi = math.cos(max(0.0, alpha - theta)) + 1e-12
        out += [lo, hi] if k < 2 else [lo]
    return np.array(out)


def patch_max_table(heightfield, levels: int = TABLE_LEVELS):
    """``(table, height_unit, a_lo, b_lo)``: the 2-D sparse table of the half-patches' maximum
    heights that :func:`~._box_distance.cone_interval_volume` reads (its docstring): the quarters of
    the patches, each with the largest value of the bilinear surface over it
    (:func:`.euclidean.half_patch_maxima`), ``2 W`` a row.  Codes are the heights times 65535
    rounded *up* (uint16), so a code times ``height_unit`` (physical) is at least the half-patch's
    maximum; ``repeat`` wraps the patches, ``clamp`` takes the clamped surface on a band of
    ``2^levels`` half-patches around the tile (an interval box beyond it ends the march: safe).  A
    height map whose table would exceed :data:`raster.limits.MAX_BAKE_TABLE_BYTES` gets fewer levels."""
    h = heightfield.heights

    def table_bytes(n):  # n^2 uint16 planes of the half-patches padded by 2^n (the larger, clamp's, padding)
        return n * n * (2 * h.shape[0] + 2 * (1 << n) + 2) * (2 * h.shape[1] + 2 * (1 << n) + 2) * 2

    while levels > 1 and table_bytes(levels) > limits.MAX_BAKE_TABLE_BYTES:
        levels -= 1
    span = 1 << levels
    pad = -(-span // 2)  # texels of padding: span half-patches and more
    if heightfield.addressing == "repeat":
        hp = np.pad(h, ((0, pad + 1), (0, pad + 1)), mode="wrap")
        a_lo = b_lo = 0
    else:
        hp = np.pad(h, ((pad, pad + 1), (pad, pad + 1)), mode="edge")
        a_lo = b_lo = -2 * pad
    hmax = half_patch_maxima(hp)
    codes = np.minimum(np.ceil(hmax * 65535.0), 65535.0).astype(np.uint16)
    Ph, Pw = codes.shape
    table = np.empty((levels, levels, Ph, Pw), dtype=np.uint16)
    table[0, 0] = codes
    for kx in range(1, levels):
        w = 1 << (kx - 1)
        table[kx, 0] = table[kx - 1, 0]
        np.maximum(table[kx - 1, 0, :, :-w], table[kx - 1, 0, :, w:], out=table[kx, 0, :, :-w])
    for ky in range(1, levels):
        w = 1 << (ky - 1)
        table[:, ky] = table[:, ky - 1]
        np.maximum(table[:, ky - 1, :-w, :], table[:, ky - 1, w:, :], out=table[:, ky, :-w, :])
    return table, float(heightfield.depth) / 65535.0, a_lo, b_lo


def _ring_layout(half_angle: float):
    spacing = math.radians(half_angle) * math.sqrt(2.0)
    rings = int(math.ceil((math.pi / 2) / spacing)) + 1
    counts = [1] + [max(1, int(math.ceil(2 * math.pi * math.sin(r * spacing) / spacing))) for r in range(1, rings)]
    return spacing, counts


def lattice_axis(ring: int, index: int, half_angle: float) -> np.ndarray:
    """Unit axis (physical tangent space, eye to fragment: ``z < 0`` descends) of lattice point
    ``index`` on ``ring`` for bins of ``half_angle`` degrees."""
    spacing, counts = _ring_layout(half_angle)
    polar = min(ring * spacing, math.pi / 2)
    az = 2 * math.pi * index / counts[ring]
    return np.array([math.sin(polar) * math.cos(az), math.sin(polar) * math.sin(az), -math.cos(polar)])


def _nearest_lattice(d: np.ndarray, half_angle: float):
    """``(ring, index, cos_angle)`` of the nearest lattice axis to each unit direction ``d`` (N, 3)."""
    spacing, counts = _ring_layout(half_angle)
    counts = np.asarray(counts)
    polar = np.arccos(np.clip(-d[:, 2], -1.0, 1.0))
    az = np.arctan2(d[:, 1], d[:, 0]) % (2 * math.pi)
    best_ring = np.zeros(len(d), dtype=np.int64)
    best_idx = np.zeros(len(d), dtype=np.int64)
    best_cos = np.full(len(d), -2.0)
    base = np.floor(polar / spacing).astype(np.int64)
    for dr in (0, 1):
        ring = np.clip(base + dr, 0, len(counts) - 1)
        n = counts[ring]
        idx = np.rint(az * n / (2 * math.pi)).astype(np.int64) % n
        p = np.minimum(ring * spacing, math.pi / 2)
        a = 2 * math.pi * idx / n
        c = np.sin(polar) * np.sin(p) * np.cos(az - a) + np.cos(polar) * np.cos(p)
        better = c > best_cos
        best_ring[better], best_idx[better], best_cos[better] = ring[better], idx[better], c[better]
    return best_ring, best_idx, best_cos


#: The most rays :func:`choose_bins` looks at (evenly strided), so the choice costs the same for any
#: frame size.
BIN_SAMPLE = 4096


def bin_sample(view: np.ndarray, sample: int = BIN_SAMPLE) -> np.ndarray:
    """The rays of ``view`` (N, 3) that :func:`choose_bins` looks at: at most ``sample`` of them,
    evenly strided, as they are (the frame's rays may be float32: subsampled before converting)."""
    return view[:: int(math.ceil(len(view) / sample))] if len(view) > sample else view


def choose_bins(view: np.ndarray, half_angle: float, max_bins: int, sample: int = BIN_SAMPLE) -> list[Bin]:
    """The bins that cover the descending directions of ``view`` (N, 3), most populous first, at
    most ``max_bins`` (module docstring), from the rays of :func:`bin_sample`."""
    unit, ok = unit_rows(bin_sample(view, sample))
    d = unit[ok]
    d = d[d[:, 2] < 0]
    if len(d) == 0:
        return []
    ring, idx, _ = _nearest_lattice(d, half_angle)
    key = ring * 1_000_003 + idx
    uniq, counts = np.unique(key, return_counts=True)
    order = np.argsort(-counts, kind="stable")[:max_bins]
    return sorted(Bin(int(k // 1_000_003), int(k % 1_000_003), half_angle) for k in uniq[order])


def cone_params(map_size, storage: str, axis, half_angle: float) -> dict:
    # a bin's march reads the Euclidean box distances: a new construction of them is a new map
    return {"map_size": list(map_size), "storage": storage, "axis": [float(x) for x in axis],
            "half_angle": float(half_angle), "safe": True, "construction": CONSTRUCTION,
            "euclidean_construction": EUCLIDEAN_CONSTRUCTION}


def bake_cone(heightfield, axis, half_angle: float, map_size="auto", storage: str = "uint8",
              num_threads: int | None = None, box=None, table=None) -> DistanceMap:
    """Bake the bin map of the cone ``half_angle`` degrees around ``axis`` (a view direction in
    tangent space, eye to fragment; normalised here), see the module docstring.

    ``box``: the Euclidean box distances (:func:`.euclidean.box_distances`, ``(D, H, W)``, float64 or
    already :func:`lower_float32`) and ``table``: :func:`patch_max_table`'s answer, when the caller
    has them (several bins share one computation; ``bake_seconds`` then leaves their time out),
    else computed here.
    """
    if storage not in STORAGES:
        raise ValueError(f"storage must be one of {STORAGES}, got {storage!r}")
    check_relief(heightfield)
    if not (0.0 < half_angle < 90.0):
        raise ValueError(f"half_angle must be in (0, 90) degrees, got {half_angle!r}")
    a = unit_vector(axis)
    if a is None:
        raise ValueError(f"axis must be a non-zero finite 3-vector, got {axis!r}")
    start = time.perf_counter()
    grid = map_grid(heightfield, map_size)
    if box is None:
        box = box_distances(heightfield, grid, num_threads)
    box32 = box if box.dtype == np.float32 else lower_float32(box)
    chord = 2.0 * math.sin(math.radians(half_angle) / 2.0)
    voxel = min(grid.du, grid.dv, grid.dz)
    value_range = MAX_VALUE_DEPTHS * float(heightfield.depth)
    out = np.empty(box.shape, dtype=np.float32)
    cone_march_volume(box32, grid.du, grid.dv, grid.dz, a[0], a[1], a[2], chord,
                      heightfield.addressing == "repeat", voxel / 4.0, 48, value_range, out,
                      resolve_threads(num_threads))
    if table is None:
        table = patch_max_table(heightfield)
    tbl, unit, a_lo, b_lo = table
    Hh, Wh = heightfield.shape
    cone_interval_volume(box32, tbl, unit, a_lo, b_lo, 2 * Wh, 2 * Hh, grid.du, grid.dv, grid.dz,
                         direction_bounds(a, half_angle), heightfield.addressing == "repeat",
                         voxel * INTERVAL_LEAST_STEP, INTERVAL_TESTS, value_range, out, resolve_threads(num_threads))
    values, scale = quantise(out, storage, value_range)  # out: at least box, capped, rounded toward zero
    # mean over free voxels of the bin's values / the same of E: where E is 0 the bin's value is 0
    # too, so the ratio of plain sums is that ratio, without a masked copy of 10 million voxels
    e_sum = float(box32.sum(dtype=np.float64))
    return DistanceMap(
        values=values,
        kind="cone",
        params=cone_params((grid.W, grid.H, grid.D), storage, a, half_angle),
        scale=scale,
        bake_seconds=time.perf_counter() - start,
        heightfield_digest=heightfield.digest(),
        extra={
            "read": "nearest",
            "axis": [float(x) for x in a],
            "half_angle": float(half_angle),
            "mean_over_euclidean": float(out.sum(dtype=np.float64) / e_sum) if e_sum > 0 else 1.0,
        },
    )
