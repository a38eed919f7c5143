# cython: language_level=3
"""The bounded search of the cone-map bakes (``parallax/bakers/cone_step.py`` states what is searched
and proves the bound).

Per region ``R`` (a footprint rectangle and a base height ``b``): the least ratio
``gap(R, P) / (m_P - b)`` over the candidate cells ``P`` (footprint rectangles with a height bound
``m_P``), over the copies of the tile in the 3 x 3 window when the map repeats, leaving out the
region's near cells and, for relaxed cones, the cells that cannot let a ray out.  A
max-mip pyramid of ``m`` (and, for relaxed cones, of the cells' gradient intervals) lets a block be
skipped when its lower bound is no less than the best ratio found: the result equals the
exhaustive minimum (``naive_search`` in ``cone_step.py``), bit for bit.  Each search starts from the
ratio of the previous region's best cell and walks nearest bound first (``cone_step.py``, "The
bounded search").
"""

import numpy as np

from libc.math cimport sqrt
from cython.parallel cimport prange

DEF STACK = 512


cdef inline double interval_gap(double a0, double a1, double b0, double b1) noexcept nogil:
    """Gap between the intervals [a0, a1] and [b0, b1] (0 when they overlap)."""
    cdef double g = b0 - a1
    cdef double h = a0 - b1
    if h > g:
        g = h
    return g if g > 0.0 else 0.0


cdef inline double min_product(double glo, double ghi, double dlo, double dhi) noexcept nogil:
    """The least of g * d over g in [glo, ghi], d in [dlo, dhi] (a corner of the box)."""
    cdef double p = glo * dlo
    cdef double q = glo * dhi
    if q < p:
        p = q
    q = ghi * dlo
    if q < p:
        p = q
    q = ghi * dhi
    if q < p:
        p = q
    return p


cdef inline bint may_face_away(double gxlo, double gxhi, double gylo, double gyhi, double rx0, double rx1,
                               double ry0, double ry1, double px0, double px1, double py0, double py1,
                               double m) noexcept nogil:
    """True unless grad h(q) . (q - p) >= -(1 - m) for every q in the cell [px0, px1] x [py0, py1]
    (gradient in the box [gxlo, gxhi] x [gylo, gyhi], heights at most m) and every apex p in the
    region (interval bound): unless no ray from the top of the cone's axis can leave the solid there."""
    return (min_product(gxlo, gxhi, px0 - rx1, px1 - rx0) + min_product(gylo, gyhi, py0 - ry1, py1 - ry0)) < m - 1.0


cdef struct Block:
    int l, bx, by, cx, cy
    double lb


cdef inline bint block_bound(int l, int bx, int by, int cx, int cy, int ri, double b, double a0, double a1,
                             double ry0, double ry1, const double* fx0, const double* fx1, const double* fy0,
                             const double* fy1, int Wc, int Hc, double period_x, double period_y, const double* M,
                             const double* gxlo, const double* gxhi, const double* gylo, const double* gyhi,
                             bint relaxed, const long long* level_off, const int* level_w, double sx, double sy,
                             double* lb_out) noexcept nogil:
    """The lower bound ``gap(R, B) / (M_B - b)`` of block ``B`` (level ``l``, copy ``cx, cy``) into
    ``lb_out``; False when the block holds no admissible cell by tests (a) and (c) of the module
    docstring of ``cone_step.py``.  At level 0 the bound is the cell's ratio itself, the same
    expression whichever way the cell is reached (so every search gives the same bits)."""
    cdef long long idx = level_off[l] + <long long>by * level_w[l] + bx
    cdef double m = M[idx]
    if not (m > b):
        return False
    cdef int size = 1 << l
    cdef int first_x = bx * size
    cdef int last_x = first_x + size - 1
    cdef int first_y = by * size
    cdef int last_y = first_y + size - 1
    if last_x > Wc - 1:
        last_x = Wc - 1
    if last_y > Hc - 1:
        last_y = Hc - 1
    cdef double ox = cx * period_x
    cdef double oy = cy * period_y
    cdef double px0 = fx0[first_x] + ox
    cdef double px1 = fx1[last_x] + ox
    cdef double py0 = fy0[first_y] + oy
    cdef double py1 = fy1[last_y] + oy
    cdef double gx = interval_gap(a0, a1, px0, px1) * sx
    cdef double gy = interval_gap(ry0, ry1, py0, py1) * sy
    lb_out[0] = sqrt(gx * gx + gy * gy) / (m - b)
    if relaxed and not may_face_away(gxlo[idx], gxhi[idx], gylo[idx], gyhi[idx], a0, a1, ry0, ry1, px0, px1,
                                     py0, py1, m):
        return False
    return True


cdef void search_row(int rj, int Rw, const double* base, const double* init, double* out,
                     const double* rx0, const double* rx1, double ry0, double ry1,
                     const long long* nxlo, const long long* nxhi, long long nylo, long long nyhi,
                     const double* fx0, const double* fx1, const double* fy0, const double* fy1,
                     int Wc, int Hc, double period_x, double period_y, bint periodic,
                     const double* M, const double* gxlo, const double* gxhi, const double* gylo,
                     const double* gyhi, bint relaxed, const long long* level_off, const int* level_w,
                     const int* level_h, int levels, double sx, double sy) noexcept nogil:
    """Every region of region row ``rj``, left to right.  Each search starts from the best cell of
    the region before it (a cell near the optimum, so the bound prunes from the first block on) and
    walks the pyramid nearest bound first: children are pushed in decreasing order of their bounds."""
    cdef Block stack[STACK]
    cdef Block kids[4]
    cdef Block tmp
    cdef int top, l, ri, k, j, nk, cx, cy, cx_child, cy_child, lo_c, hi_c
    cdef int arg_x = -1, arg_y = 0, arg_cx = 0, arg_cy = 0, have_arg
    cdef long long X, Y
    cdef double b, best, a0, a1, lb
    lo_c = -1 if periodic else 0
    hi_c = 1 if periodic else 0
    for ri in range(Rw):
        b = base[rj * Rw + ri]
        best = init[rj * Rw + ri]
        a0 = rx0[ri]
        a1 = rx1[ri]
        have_arg = arg_x >= 0
        # Warm start: the previous region's best cell, when it is admissible here.  Its ratio is one
        # of the candidates of the minimum, so starting from it changes no result.
        if have_arg:
            X = arg_x + <long long>arg_cx * Wc
            Y = arg_y + <long long>arg_cy * Hc
            if not (nxlo[ri] <= X and X <= nxhi[ri] and nylo <= Y and Y <= nyhi):
                if block_bound(0, arg_x, arg_y, arg_cx, arg_cy, ri, b, a0, a1, ry0, ry1, fx0, fx1, fy0, fy1, Wc,
                               Hc, period_x, period_y, M, gxlo, gxhi, gylo, gyhi, relaxed, level_off, level_w, sx,
                               sy, &lb):
                    if lb < best:
                        best = lb
        top = 0
        # the tile's own copy last, so that it is searched first
        for cy in range(lo_c, hi_c + 1):
            for cx in range(lo_c, hi_c + 1):
                if cx == 0 and cy == 0:
                    continue
                if block_bound(levels - 1, 0, 0, cx, cy, ri, b, a0, a1, ry0, ry1, fx0, fx1, fy0, fy1, Wc, Hc,
                               period_x, period_y, M, gxlo, gxhi, gylo, gyhi, relaxed, level_off, level_w, sx, sy,
                               &lb) and lb < best:
                    stack[top].l = levels - 1
                    stack[top].bx = 0
                    stack[top].by = 0
                    stack[top].cx = cx
                    stack[top].cy = cy
                    stack[top].lb = lb
                    top += 1
        if block_bound(levels - 1, 0, 0, 0, 0, ri, b, a0, a1, ry0, ry1, fx0, fx1, fy0, fy1, Wc, Hc, period_x,
                       period_y, M, gxlo, gxhi, gylo, gyhi, relaxed, level_off, level_w, sx, sy, &lb) and lb < best:
            stack[top].l = levels - 1
            stack[top].bx = 0
            stack[top].by = 0
            stack[top].cx = 0
            stack[top].cy = 0
            stack[top].lb = lb
            top += 1
        while top > 0:
            top -= 1
            tmp = stack[top]
            if not (tmp.lb < best):
                continue  # best fell since the block was pushed
            l = tmp.l
            if l == 0:
                X = tmp.bx + <long long>tmp.cx * Wc
                Y = tmp.by + <long long>tmp.cy * Hc
                if nxlo[ri] <= X and X <= nxhi[ri] and nylo <= Y and Y <= nyhi:
                    continue  # a near cell: bounded by the region's own near bound (init)
                best = tmp.lb
                arg_x = tmp.bx
                arg_y = tmp.by
                arg_cx = tmp.cx
                arg_cy = tmp.cy
                continue
            nk = 0
            for k in range(4):
                cx_child = 2 * tmp.bx + (k & 1)
                cy_child = 2 * tmp.by + (k >> 1)
                if cx_child < level_w[l - 1] and cy_child < level_h[l - 1]:
                    if block_bound(l - 1, cx_child, cy_child, tmp.cx, tmp.cy, ri, b, a0, a1, ry0, ry1, fx0, fx1,
                                   fy0, fy1, Wc, Hc, period_x, period_y, M, gxlo, gxhi, gylo, gyhi, relaxed,
                                   level_off, level_w, sx, sy, &lb) and lb < best:
                        # insert in decreasing order of bounds
                        j = nk
                        while j > 0 and kids[j - 1].lb < lb:
                            kids[j] = kids[j - 1]
                            j -= 1
                        kids[j].l = l - 1
                        kids[j].bx = cx_child
                        kids[j].by = cy_child
                        kids[j].cx = tmp.cx
                        kids[j].cy = tmp.cy
                        kids[j].lb = lb
                        nk += 1
            for k in range(nk):
                stack[top] = kids[k]
                top += 1
        out[rj * Rw + ri] = best


def cone_search(const double[:, ::1] base, const double[:, ::1] init, const double[::1] rx0, const double[::1] rx1,
                const double[::1] ry0, const double[::1] ry1, const long long[::1] nxlo, const long long[::1] nxhi,
                const long long[::1] nylo, const long long[::1] nyhi, const double[::1] fx0, const double[::1] fx1,
                const double[::1] fy0, const double[::1] fy1, double period_x, double period_y, bint periodic,
                const double[::1] M, const double[::1] gxlo, const double[::1] gxhi, const double[::1] gylo,
                const double[::1] gyhi, bint relaxed, const long long[::1] level_off, const int[::1] level_w,
                const int[::1] level_h, double sx, double sy, int num_threads):
    """The bounded search for every region (arguments: ``cone_step._search``); returns the
    ``(Rh, Rw)`` ratios (float64)."""
    cdef int Rh = base.shape[0], Rw = base.shape[1]
    cdef int Wc = fx0.shape[0], Hc = fy0.shape[0], levels = level_off.shape[0]
    if init.shape[0] != Rh or init.shape[1] != Rw or rx0.shape[0] != Rw or ry0.shape[0] != Rh:
        raise ValueError("cone_search: region arrays disagree in shape")
    if levels < 1 or level_w[0] != Wc or level_h[0] != Hc or level_w[levels - 1] != 1 or level_h[levels - 1] != 1:
        raise ValueError("cone_search: the pyramid must start at the cells and end in one block")
    if levels > 128:
        raise ValueError("cone_search: too many pyramid levels for the search stack")
    if num_threads < 1:
        raise ValueError("cone_search: num_threads must be >= 1")
    out_arr = np.empty((Rh, Rw), dtype=np.float64)
    cdef double[:, ::1] out = out_arr
    cdef int rj
    if Rh == 0 or Rw == 0:
        return out_arr
    for rj in prange(Rh, nogil=True, num_threads=num_threads, schedule="dynamic"):
        search_row(rj, Rw, &base[0, 0], &init[0, 0], &out[0, 0], &rx0[0], &rx1[0], ry0[rj], ry1[rj], &nxlo[0],
                   &nxhi[0], nylo[rj], nyhi[rj], &fx0[0], &fx1[0], &fy0[0], &fy1[0], Wc, Hc, period_x, period_y,
                   periodic, &M[0], &gxlo[0], &gxhi[0], &gylo[0], &gyhi[0], relaxed, &level_off[0], &level_w[0],
                   &level_h[0], levels, sx, sy)
    return out_arr
