# cython: language_level=3
"""The bounded search of the cone-map bakes (``parallax/bakers/cone_step.py`` states what is searched
and proves the bound).

Per region ``R`` (a footprint rectangle and a base height ``b``): the least ratio
``gap(R, P) / (m_P - b)`` over the candidate cells ``P`` (footprint rectangles with a height bound
``m_P``), over the copies of the tile in the 3 x 3 window when the map repeats, leaving out the
region's near cells and, for relaxed cones, the cells that cannot let a ray out.  A
max-mip pyramid of ``m`` (and, for relaxed cones, of the cells' gradient intervals) lets a block be
skipped when its lower bound is no less than the best ratio found: the result equals the
exhaustive minimum (``naive_search`` in ``cone_step.py``), bit for bit.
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


cdef void search_row(int rj, int Rw, const double* base, const double* init, double* out,
                     const double* rx0, const double* rx1, double ry0, double ry1,
                     const long long* nxlo, const long long* nxhi, long long nylo, long long nyhi,
                     const double* fx0, const double* fx1, const double* fy0, const double* fy1,
                     int Wc, int Hc, double period_x, double period_y, bint periodic,
                     const double* M, const double* gxlo, const double* gxhi, const double* gylo,
                     const double* gyhi, bint relaxed, const long long* level_off, const int* level_w,
                     const int* level_h, int levels, double sx, double sy) noexcept nogil:
    """Every region of region row ``rj``."""
    cdef int stack_l[STACK]
    cdef int stack_x[STACK]
    cdef int stack_y[STACK]
    cdef int stack_cx[STACK]
    cdef int stack_cy[STACK]
    cdef int top, l, bx, by, cx, cy, ri, size, first_x, last_x, first_y, last_y, k, cx_child, cy_child
    cdef long long idx, X, Y
    cdef double b, best, m, gx, gy, g, lb, ox, oy, a0, a1, c0, c1, px0, px1, py0, py1
    for ri in range(Rw):
        b = base[rj * Rw + ri]
        best = init[rj * Rw + ri]
        a0 = rx0[ri]
        a1 = rx1[ri]
        top = 0
        for cy in range(-1 if periodic else 0, 2 if periodic else 1):
            for cx in range(-1 if periodic else 0, 2 if periodic else 1):
                stack_l[top] = levels - 1
                stack_x[top] = 0
                stack_y[top] = 0
                stack_cx[top] = cx
                stack_cy[top] = cy
                top += 1
        while top > 0:
            top -= 1
            l = stack_l[top]
            bx = stack_x[top]
            by = stack_y[top]
            cx = stack_cx[top]
            cy = stack_cy[top]
            idx = level_off[l] + <long long>by * level_w[l] + bx
            m = M[idx]
            if not (m > b):
                continue
            size = 1 << l
            first_x = bx * size
            last_x = first_x + size - 1
            if last_x > Wc - 1:
                last_x = Wc - 1
            first_y = by * size
            last_y = first_y + size - 1
            if last_y > Hc - 1:
                last_y = Hc - 1
            ox = cx * period_x
            oy = cy * period_y
            px0 = fx0[first_x] + ox
            px1 = fx1[last_x] + ox
            py0 = fy0[first_y] + oy
            py1 = fy1[last_y] + oy
            gx = interval_gap(a0, a1, px0, px1) * sx
            gy = interval_gap(ry0, ry1, py0, py1) * sy
            g = sqrt(gx * gx + gy * gy)
            lb = g / (m - b)
            if not (lb < best):
                continue
            if relaxed and not may_face_away(gxlo[idx], gxhi[idx], gylo[idx], gyhi[idx], a0, a1, ry0, ry1,
                                             px0, px1, py0, py1, m):
                continue
            if l == 0:
                X = bx + <long long>cx * Wc
                Y = by + <long long>cy * Hc
                if nxlo[ri] <= X and X <= nxhi[ri] and nylo <= Y and Y <= nyhi:
                    continue  # a near cell: bounded by the region's own near bound (init)
                best = lb
                continue
            # children, the far ones first so that the nearest is searched first
            for k in range(4):
                cx_child = 2 * bx + (k & 1)
                cy_child = 2 * by + (k >> 1)
                if cx_child < level_w[l - 1] and cy_child < level_h[l - 1] and top < STACK:
                    stack_l[top] = l - 1
                    stack_x[top] = cx_child
                    stack_y[top] = cy_child
                    stack_cx[top] = cx
                    stack_cy[top] = cy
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
