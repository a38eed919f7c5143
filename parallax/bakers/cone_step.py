"""Cone maps for cone step mapping (Dummer 2006) and relaxed cone stepping (Policarpo & Oliveira,
GPU Gems 3, ch. 18, 2007), built for the bilinear surface (after Bán, Valasek, Bálint and Vad,
"Robust Cone Step Mapping", EGSR 2024, DOI 10.2312/sr.20241146, who show that cone maps made from
texel-centre heights are not safe under bilinear interpolation).

Units and the stored value
--------------------------
Horizontal distances are measured in *texels* of ``T = max(W, H)`` per texture unit (the error
measure of ``docs/conventions.md``: ``u`` and ``v`` both scaled by ``T``), heights in ``w`` (the
relief's normalised height, 0 to 1).  A cone of ratio ``c`` with apex ``(p, a)`` is the set
``{(q, z) : |q - p| <= c (z - a)}``: ``c`` texels of radius per unit of ``w`` (``tan`` of the
half-angle is ``c / (T depth)`` physically).  Measured this way the map does not depend on the
relief's depth (the tracer applies it: a ray descends ``-V.z / depth`` in ``w`` per unit of
length), so one bake serves every depth, and the cache is keyed by the heights and addressing alone
(the height field taken at depth 1).  Ratios are stored as float32, rounded toward zero (a smaller
cone is still a free one), at most :data:`CAP`.

Cells and reads
---------------
A *cell* is one bilinear patch, the square between four texel centres (texel-centre coordinates
``x = u W - 0.5``, cell ``i`` spans ``[i, i + 1]``).  ``repeat``: ``W x H`` cells, wrapped.
``clamp``: ``(W + 1) x (H + 1)`` cells, the first and last of each row and column extending to
infinity (the clamped surface is constant along the outward axis there).  A *region* is a block of
``map_scale x map_scale`` cells: one stored ratio.  The tracer reads the region that holds its
point, *nearest* (no interpolation), and puts the cone's apex at the surface under the point,
``(p, h(p))`` with ``h`` the bilinear height.  Each ratio below therefore has to hold for every apex
``p`` of its region at once.

Per cell ``P``: ``m_P`` and ``n_P`` the largest and smallest of its four corners (a bilinear patch
lies between them), its gradient box (``dh/dx`` between its two horizontal edge differences,
``dh/dy`` between its two vertical ones), its Lipschitz bound ``L_P`` (texel metric) and its twist
``k_P = h00 - h10 - h01 + h11``.  Per region ``R``: ``b_R = min n_P`` over its cells (no apex of
``R`` lies lower) and its *near* cells ``N_R``: the cells of ``R`` and the ring of cells around it
(the window one cell wider each side, in the plane unrolled over the tile's copies).

The conservative cone (``construction = "conservative"``, the method ``cone``)
------------------------------------------------------------------------------
``c_R = min(CAP, 1 / L_N, min over far cells P with m_P > b_R of gap(R, P) / (m_P - b_R))``, with
``L_N`` the largest ``L_P`` over ``N_R`` and ``gap`` the distance (texels) between the footprints
of ``R`` and ``P``.  *Claim: for every apex p in R, the open cone of ratio c_R at (p, h(p)) holds no
point of the solid* (``w <= h``, the bilinear surface).  Proof: take a point ``(q, z)`` of the
cone, so ``z > h(p) + |q - p| / c_R``.  If ``q`` lies in a near cell: ``N_R`` is a rectangle
(convex) holding ``p`` and ``q``, so the segment between them stays in it, where the piecewise
bilinear ``h`` has slope at most ``L_N``: ``h(q) <= h(p) + L_N |q - p| <= h(p) + |q - p| / c_R < z``.
If ``q`` lies in a far cell ``P``: ``h(q) <= m_P`` and ``|q - p| >= gap(R, P)``; when
``m_P <= b_R <= h(p)``, ``h(q) <= h(p) < z``; otherwise ``c_R <= gap / (m_P - b_R)`` gives
``z > h(p) + gap / c_R >= b_R + (m_P - b_R) = m_P >= h(q)``.  Either way ``(q, z)`` is free.  With
``repeat`` the far cells are every copy of every cell; the search covers the copies in the 3 x 3
tiles around the tile, and every copy beyond is more than ``T`` texels away (a region lies in the
tile), so the ratio is also capped at ``T / (max h - b_R)``.  A ray point ``(p, w)`` above the
surface is on the cone's axis, and the segment of the ray inside the cone is free: the tracer's
step to the cone's edge never passes the surface.

The relaxed cone (``construction = "relaxed"``, the method ``relaxed_cone``)
----------------------------------------------------------------------------
Policarpo's relaxed cone lets the ray enter the solid, but at most once while inside the cone, so a
binary search over the step that lands in the solid finds the first hit.  His condition, for rays
from the top of the relief through the cone's axis, is kept, and bounded on the bilinear surface
for every apex of the region: *no ray from a point (p, 1) above an apex leaves the solid inside the
cone*.  Where such a ray (horizontal direction ``e``, from ``p`` to ``q``) leaves the solid at
``q``, its height above the surface grows from 0, so the patch it enters has ``grad h . e <= -s``
with ``s = (1 - h(q)) / |q - p|`` its descent per texel: ``grad h(q) . (q - p) <= -(1 - h(q)) <=
-(1 - m_P)``.  A cell *may let a ray out* unless ``grad h . (q - p) >= -(1 - m_P)`` for every ``q``
in it and ``p`` in ``R``, tested by interval arithmetic over its gradient box and the two footprints
(a lower bound of the product, so "may" is conservative).  Then ``c_R = min(CAP, near, min over far
cells P that may let a ray out with m_P > b_R of gap / (m_P - b_R))``, with ``near = 1 / L_N`` when
some near cell may let a ray out (an exit at ``q`` inside the cone needs ``h(q) > h(p) + |q - p| /
c``, and the slope bound gives ``h(q) - h(p) <= L_N |q - p|``), else no bound.  Far cells are
bounded as in the conservative proof.  Rays from lower points of the axis are shallower and may
leave and re-enter small bumps inside the cone (Policarpo's cones share this); the binary search
then lands on a later crossing of the last step.  That error is measured, not bounded
(``tests/parallax/test_cone_methods.py``, against ``exact``).

Dummer's textbook cones (``construction = "dummer"``, ``cone`` with ``safe = false``)
-------------------------------------------------------------------------------------
Per texel ``i``: ``min over texels j with h_j > h_i of |x_j - x_i| / (h_j - h_i)`` between texel
*centres* (the same search with point footprints, no near cells), read bilinearly like the heights.
Between centres the bilinear surface rises above what the centres show, and an interpolated ratio
can exceed every true one: the tracer steps through thin features
(``tests/parallax/test_cone_safety.py`` measures it).

The bounded search (why the bake is fast, and exact)
----------------------------------------------------
Every construction takes, per region, ``min over admissible far cells P of r(P) = gap(R, P) / (m_P -
b_R)``.  The naive bake (:func:`naive_search`) evaluates every cell of every copy.  The fast one
(``_cone_step_bake.pyx``) walks a max-mip pyramid (level ``l`` holds, per block of ``2^l x 2^l``
cells, the largest ``m`` and the hull of the gradient boxes) depth first and skips a block ``B``
when (a) ``M_B <= b_R``, or (b) ``gap(R, B) / (M_B - b_R) >= best`` (the best ratio so far, started
at the near and cap bounds), or (c) relaxed only: the block, with its hull, footprint and ``M_B``,
cannot let a ray out.  *Claim: no skipped block holds an admissible cell whose ratio is below best, so the
result equals the naive minimum.*  For a cell ``P`` of ``B``: ``m_P <= M_B`` (so (a) makes ``P``
inadmissible), ``gap(R, P) >= gap(R, B)`` (``P``'s footprint lies in ``B``'s) and ``0 < m_P - b_R <=
M_B - b_R``, so ``r(P) >= gap(R, B) / (M_B - b_R) >= best`` under (b); under (c) ``P``'s gradient box
lies in the hull and its offsets ``q - p`` in ``B``'s, so the interval bound over the larger box,
which is no larger, is already ``>= -(1 - M_B) >= -(1 - m_P)`` and ``P`` cannot let a ray out.  ``best`` only decreases, so a
block skipped early is still no better at the end; level 0 is a cell, whose bound *is* its ratio,
computed by the same expression as the naive bake's (so the two agree bit for bit;
``tests/parallax/test_cone_bake.py`` checks every construction up to 64 x 64).

The starting bound: ``best`` starts at the near and cap bounds, lowered to the ratio of the previous
region's best cell (the region to the left, same row) when that cell is admissible here.  That ratio
is one of the candidates of the minimum, so the minimum is unchanged, and neighbouring regions
mostly share their best cell: the walk prunes from its first block on.  (Started at the cap bound
alone, the relaxed and textbook searches explored every block within ``cap (M - b)`` texels before
their first cell lowered it.)  The walk is nearest bound first: the tile's own copy is searched
before its neighbours, and a block's children are pushed in decreasing order of their bounds.

Cost: a pruned walk of a few hundred blocks per region; a 1024 x 1024 bake takes seconds on two
cores (``benchmarks/test_cone_bench.py`` prints it; Bricks076C, 2 threads, load average 5.3:
conservative 3.8 s, relaxed 7.8 s, textbook 3.7 s, against 3.8, 49 and 35 s before the warm start
and the ordered walk, the maps bit-identical).
"""

from __future__ import annotations

import math
import time

import numpy as np

from raster.threads import resolve_threads

from ._cone_step_bake import cone_search
from .cache import cached_bake
from .distance_map import DistanceMap

__all__ = ["CONSTRUCTIONS", "CAP", "KIND", "cone_step_params", "bake_cone_step", "cone_step_map", "cell_geometry",
           "naive_search"]

#: What a cone map can be: the conservative cones of ``cone``, the relaxed cones of
#: ``relaxed_cone``, Dummer's textbook cones (``cone`` with ``safe = false``).
CONSTRUCTIONS = ("conservative", "relaxed", "dummer")
#: The largest stored ratio (texels per unit of w): a region with nothing higher anywhere.
CAP = 1e6
#: The extent of the clamped border cells (texel-centre coordinates): "infinite", but finite so that
#: a zero gradient times it is 0, not NaN.
BIG = 1e30
#: The cache's map kind (``parallax.bakers.distance_map.KINDS``; a direction bin's maps are ``"cone"``).
KIND = "cone_step"
#: Bumped when a construction changes: old cache entries go stale.
CONE_FORMAT = 1


def cone_step_params(construction: str, map_scale: int) -> dict:
    """The bake parameters (the cache key's, with the height field at depth 1)."""
    if construction not in CONSTRUCTIONS:
        raise ValueError(f"construction must be one of {CONSTRUCTIONS}, got {construction!r}")
    return {"construction": construction, "map_scale": int(map_scale), "cone_format": CONE_FORMAT}


def _axis(n: int, repeat: bool):
    """Per cell of one axis: the texel indices of its two corners and its footprint [x0, x1]."""
    if repeat:
        c = np.arange(n)
        lo, hi = c, (c + 1) % n
        x0 = c.astype(np.float64)
        x1 = x0 + 1.0
    else:
        c = np.arange(n + 1)
        lo, hi = np.clip(c - 1, 0, n - 1), np.clip(c, 0, n - 1)
        x0 = (c - 1).astype(np.float64)
        x1 = c.astype(np.float64)
        x0[0] = -BIG
        x1[-1] = BIG
    return lo, hi, x0, x1


def cell_geometry(heights: np.ndarray, addressing: str) -> dict:
    """Per cell (bilinear patch; module docstring): corners' max ``m`` and min ``n``, gradient box,
    Lipschitz bound ``L`` (texel metric), twist ``k``, and footprints ``x0, x1, y0, y1``."""
    h = np.asarray(heights, dtype=np.float64)
    H, W = h.shape
    repeat = addressing == "repeat"
    xl, xh, x0, x1 = _axis(W, repeat)
    yl, yh, y0, y1 = _axis(H, repeat)
    h00, h10 = h[yl][:, xl], h[yl][:, xh]
    h01, h11 = h[yh][:, xl], h[yh][:, xh]
    T = float(max(W, H))
    sx, sy = T / W, T / H
    gx_a, gx_b = h10 - h00, h11 - h01
    gy_a, gy_b = h01 - h00, h11 - h10
    gxlo, gxhi = np.minimum(gx_a, gx_b), np.maximum(gx_a, gx_b)
    gylo, gyhi = np.minimum(gy_a, gy_b), np.maximum(gy_a, gy_b)
    gxm = np.maximum(np.abs(gx_a), np.abs(gx_b)) / sx
    gym = np.maximum(np.abs(gy_a), np.abs(gy_b)) / sy
    return {
        "m": np.maximum(np.maximum(h00, h10), np.maximum(h01, h11)),
        "n": np.minimum(np.minimum(h00, h10), np.minimum(h01, h11)),
        "gxlo": gxlo, "gxhi": gxhi, "gylo": gylo, "gyhi": gyhi,
        "L": np.sqrt(gxm * gxm + gym * gym),
        "k": h00 - h10 - h01 + h11,
        "x0": x0, "x1": x1, "y0": y0, "y1": y1,
        "sx": sx, "sy": sy, "T": T, "W": W, "H": H, "repeat": repeat,
    }


def _block_reduce(a: np.ndarray, s: int, fn, fill) -> np.ndarray:
    """``fn`` over blocks of ``s x s`` (the last blocks partial)."""
    Hc, Wc = a.shape
    Rh, Rw = -(-Hc // s), -(-Wc // s)
    pad = np.full((Rh * s, Rw * s), fill, dtype=a.dtype)
    pad[:Hc, :Wc] = a
    return fn(fn(pad.reshape(Rh, s, Rw, s), axis=3), axis=1)


def _min_product(glo, ghi, dlo, dhi):
    return np.minimum(np.minimum(glo * dlo, glo * dhi), np.minimum(ghi * dlo, ghi * dhi))


def _may_face_away(g, P, rx0, rx1, ry0, ry1, px0, px1, py0, py1):
    """The interval test of the module docstring (the kernel's ``may_face_away``, elementwise)."""
    return (_min_product(g["gxlo"][P], g["gxhi"][P], px0 - rx1, px1 - rx0)
            + _min_product(g["gylo"][P], g["gyhi"][P], py0 - ry1, py1 - ry0)) < g["m"][P] - 1.0


class _Problem:
    """What the search needs, for one construction: candidate cells (footprints, bounds ``M``,
    gradients), regions (footprints, bases, near windows) and the initial bounds."""

    def __init__(self, heights, addressing, construction, map_scale):
        h = np.asarray(heights, dtype=np.float64)
        H, W = h.shape
        self.repeat = addressing == "repeat"
        self.relaxed = construction == "relaxed"
        T = float(max(W, H))
        self.sx, self.sy, self.T = T / W, T / H, T
        hmax = float(h.max())
        if construction == "dummer":
            # texel centres as point cells, regions = texels, no near cells
            xs = np.arange(W, dtype=np.float64)
            ys = np.arange(H, dtype=np.float64)
            self.fx0 = self.fx1 = self.rx0 = self.rx1 = xs
            self.fy0 = self.fy1 = self.ry0 = self.ry1 = ys
            self.M = h
            self.grad = None
            self.base = h.copy()
            self.nxlo = np.zeros(W, dtype=np.int64)
            self.nxhi = np.full(W, -1, dtype=np.int64)
            self.nylo = np.zeros(H, dtype=np.int64)
            self.nyhi = np.full(H, -1, dtype=np.int64)
            near = np.full(h.shape, np.inf)
            self.period = (float(W), float(H))
        else:
            g = cell_geometry(h, addressing)
            self.grad = g
            s = int(map_scale)
            Hc, Wc = g["m"].shape
            self.fx0, self.fx1, self.fy0, self.fy1 = g["x0"], g["x1"], g["y0"], g["y1"]
            self.M = g["m"]
            self.base = _block_reduce(g["n"], s, np.min, np.inf)
            Rh, Rw = self.base.shape
            first_x, first_y = np.arange(Rw) * s, np.arange(Rh) * s
            last_x, last_y = np.minimum(first_x + s, Wc) - 1, np.minimum(first_y + s, Hc) - 1
            self.rx0, self.rx1 = g["x0"][first_x], g["x1"][last_x]
            self.ry0, self.ry1 = g["y0"][first_y], g["y1"][last_y]
            self.nxlo, self.nxhi = (first_x - 1).astype(np.int64), (last_x + 1).astype(np.int64)
            self.nylo, self.nyhi = (first_y - 1).astype(np.int64), (last_y + 1).astype(np.int64)
            near = self._near_bound(g, s, Wc, Hc, first_x, first_y, last_x, last_y, W, H)
            self.period = (float(W), float(H))
        if self.repeat:
            wrap = np.where(hmax > self.base, T / np.maximum(hmax - self.base, 1e-300), np.inf)
        else:
            wrap = np.full(self.base.shape, np.inf)
        self.init = np.minimum(np.minimum(near, wrap), CAP)

    def _unrolled(self, g, X, n_cells, n_tex, lo_name, hi_name):
        """Cell index and footprint of unrolled cells ``X`` (wrapped copies for repeat, clipped
        for clamp)."""
        if self.repeat:
            idx = np.mod(X, n_cells)
            shift = np.floor_divide(X, n_cells) * float(n_tex)
            return idx, g[lo_name][idx] + shift, g[hi_name][idx] + shift
        idx = np.clip(X, 0, n_cells - 1)
        return idx, g[lo_name][idx], g[hi_name][idx]

    def _near_bound(self, g, s, Wc, Hc, first_x, first_y, last_x, last_y, W, H):
        """Per region: the bound its near cells put on the ratio (module docstring)."""
        Rh, Rw = first_y.size, first_x.size
        LN = np.zeros((Rh, Rw))
        away = np.zeros((Rh, Rw), dtype=bool)
        rx0, rx1 = self.rx0[None, :], self.rx1[None, :]
        ry0, ry1 = self.ry0[:, None], self.ry1[:, None]
        for oy in range(-1, s + 1):
            Y = np.minimum(first_y + oy, last_y + 1)
            iy, py0, py1 = self._unrolled(g, Y, Hc, H, "y0", "y1")
            for ox in range(-1, s + 1):
                X = np.minimum(first_x + ox, last_x + 1)
                ix, px0, px1 = self._unrolled(g, X, Wc, W, "x0", "x1")
                P = (iy[:, None], ix[None, :])
                LN = np.maximum(LN, g["L"][P])
                if self.relaxed:
                    away |= _may_face_away(g, P, rx0, rx1, ry0, ry1, px0[None, :], px1[None, :], py0[:, None],
                                           py1[:, None])
        with np.errstate(divide="ignore"):
            lipschitz = np.where(LN > 0, 1.0 / np.where(LN > 0, LN, 1.0), np.inf)
        if not self.relaxed:
            return lipschitz
        return np.where(away, lipschitz, np.inf)

    def pyramid(self):
        """Flattened levels of block maxima and gradient hulls, their offsets and sizes."""
        M = [self.M]
        if self.grad is not None:
            G = [[self.grad[k] for k in ("gxlo", "gxhi", "gylo", "gyhi")]]
        else:
            z = np.zeros_like(self.M)
            G = [[z, z, z, z]]
        while M[-1].shape != (1, 1):
            a = M[-1]
            h2, w2 = -(-a.shape[0] // 2), -(-a.shape[1] // 2)
            M.append(_block_reduce(a, 2, np.max, -np.inf) if a.size else a)
            lo_hi = []
            for k, arr in enumerate(G[-1]):
                fn, fill = (np.min, np.inf) if k % 2 == 0 else (np.max, -np.inf)
                lo_hi.append(_block_reduce(arr, 2, fn, fill))
            G.append(lo_hi)
            assert M[-1].shape == (h2, w2)
        off = np.cumsum([0] + [a.size for a in M[:-1]]).astype(np.int64)
        flat = np.concatenate([a.ravel() for a in M])
        hull = [np.ascontiguousarray(np.concatenate([lv[k].ravel() for lv in G])) for k in range(4)]
        return (np.ascontiguousarray(flat), hull, off, np.array([a.shape[1] for a in M], dtype=np.int32),
                np.array([a.shape[0] for a in M], dtype=np.int32))


def _search(problem: _Problem, num_threads: int) -> np.ndarray:
    flat, hull, off, lw, lh = problem.pyramid()
    p = problem
    c = np.ascontiguousarray
    return cone_search(c(p.base), c(p.init), c(p.rx0), c(p.rx1), c(p.ry0), c(p.ry1), c(p.nxlo), c(p.nxhi),
                       c(p.nylo), c(p.nyhi), c(p.fx0), c(p.fx1), c(p.fy0), c(p.fy1), p.period[0], p.period[1],
                       p.repeat, flat, hull[0], hull[1], hull[2], hull[3], p.relaxed, off, lw, lh, p.sx, p.sy,
                       num_threads)


def naive_search(heights, addressing: str, construction: str, map_scale: int = 1) -> np.ndarray:
    """The ratios by exhaustive comparison of every region with every cell of every copy (float64):
    the definition the fast search must equal (for tests; quadratic in the texels)."""
    p = _Problem(heights, addressing, construction, map_scale)
    Hc, Wc = p.M.shape
    copies = (-1, 0, 1) if p.repeat else (0,)
    out = p.init.copy()
    Y, X = np.meshgrid(np.arange(Hc), np.arange(Wc), indexing="ij")
    for rj in range(p.base.shape[0]):
        for ri in range(p.base.shape[1]):
            b = p.base[rj, ri]
            best = out[rj, ri]
            for cy in copies:
                for cx in copies:
                    px0, px1 = p.fx0[X] + cx * p.period[0], p.fx1[X] + cx * p.period[0]
                    py0, py1 = p.fy0[Y] + cy * p.period[1], p.fy1[Y] + cy * p.period[1]
                    gx = np.maximum(np.maximum(px0 - p.rx1[ri], p.rx0[ri] - px1), 0.0) * p.sx
                    gy = np.maximum(np.maximum(py0 - p.ry1[rj], p.ry0[rj] - py1), 0.0) * p.sy
                    with np.errstate(divide="ignore", invalid="ignore"):
                        r = np.sqrt(gx * gx + gy * gy) / (p.M - b)
                    ok = p.M > b
                    UX, UY = X + cx * Wc, Y + cy * Hc
                    ok &= ~((p.nxlo[ri] <= UX) & (UX <= p.nxhi[ri]) & (p.nylo[rj] <= UY) & (UY <= p.nyhi[rj]))
                    if p.relaxed:
                        ok &= _may_face_away(p.grad, (Y, X), p.rx0[ri], p.rx1[ri], p.ry0[rj], p.ry1[rj], px0, px1,
                                             py0, py1)
                    if ok.any():
                        best = min(best, float(r[ok].min()))
            out[rj, ri] = best
    return out


def _store(ratios: np.ndarray) -> np.ndarray:
    """float32, rounded toward zero (a smaller ratio is still a valid cone)."""
    v = ratios.astype(np.float32)
    over = v.astype(np.float64) > ratios
    v[over] = np.nextafter(v[over], np.float32(0))
    return np.ascontiguousarray(v)


def bake_cone_step(heightfield, construction: str, map_scale: int = 1, num_threads=None) -> DistanceMap:
    """Bake a cone map (module docstring) of ``heightfield`` (its depth is not used)."""
    params = cone_step_params(construction, map_scale)
    start = time.perf_counter()
    problem = _Problem(heightfield.heights, heightfield.addressing, construction, map_scale)
    ratios = _search(problem, resolve_threads(num_threads))
    values = _store(ratios)[None, :, :]
    return DistanceMap(values=values, kind=KIND, params=params, scale=1.0, bake_seconds=time.perf_counter() - start,
                       heightfield_digest=heightfield.with_depth(1.0).digest(),
                       extra={"read": "trilinear" if construction == "dummer" else "nearest",
                              "mean_ratio": float(np.mean(np.minimum(ratios, problem.T)))})


def cone_step_map(heightfield, construction: str, map_scale: int = 1, num_threads=None) -> DistanceMap:
    """:func:`bake_cone_step` through the on-disk cache (keyed by the heights and addressing: the
    height field at depth 1, since the map does not depend on the depth)."""
    key_field = heightfield.with_depth(1.0)
    return cached_bake(key_field, KIND, cone_step_params(construction, map_scale),
                       lambda: bake_cone_step(heightfield, construction, map_scale, num_threads))
