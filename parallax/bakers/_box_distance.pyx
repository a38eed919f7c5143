# cython: language_level=3
"""Kernels of the distance-map bakes: box distances by lower envelopes, and the cone march.

``box_distance_volume``
-----------------------
For every voxel box ``C`` of the map and every height-map *half-patch* ``P`` (a quarter of the
square between four texel centres, where the surface is one bilinear piece; ``euclidean.py``) the
distance from ``C`` to the prism
``P x (-inf, hmax_P]`` is ``sqrt(gx^2 + gy^2 + max(0, z0 - hmax_P)^2)``: ``gx``, ``gy`` the gaps
between the box's and the patch's intervals along ``u`` and ``v``, ``z0`` the box's bottom.  The
stored value is the minimum over all patches (``euclidean.py`` proves why that is a safe, tight
bound).  The minimum separates: along ``u`` first (each row of patches, for every column of boxes),
then along ``v``.  One axis is a 1-D problem

    ``out[q] = min_i gap([X0_q, X1_q], [l_i, l_i + p])^2 + f[i]``

with patches of width ``p`` starting at ``l_i = l_0 + i p`` and query intervals
``[X0_q, X1_q] = [x_0 + q w, x_0 + (q + 1) w]``.  ``gap^2`` is the squared distance to the nearer
edge, or 0 when the intervals overlap, so the minimum is the least of three exact parts: patches to
the right, ``min_i (l_i - X1)^2 + f_i``; patches to the left, ``min_i (X0 - p - l_i)^2 + f_i``; and
the overlapping ones, ``min f_i``.  Each one-sided part, taken over *all* patches, only adds terms
that are no smaller than the true ones, so both are the lower envelope of the parabolas
``(x - l_i)^2 + f_i`` (Felzenszwalb & Huttenlocher's linear-time algorithm) read at ``X1`` and at
``X0 - p``.  Exact, O(patches + queries) per row.

``cone_march_volume``, ``cone_interval_volume``
----------------------------------------------
The two passes that bound a bin's free distance (``cone.py``): the sphere march along the bin's
axis, and the interval tests against the patches' maximum heights.

All run without the GIL over rows (or layers) with ``prange``; rows are independent, so results
are identical for any thread count.
"""

from libc.math cimport floor, sqrt, fabs, INFINITY, nextafterf
from libc.stdlib cimport malloc, free
from cython.parallel cimport prange, parallel, threadid


cdef void envelope_row(
    const double* f, int n, double l0, double p, int nq, double x0, double w, double* out,
    int* v, double* z,
) noexcept nogil:
    """One row of the 1-D transform (see the module docstring); ``v``, ``z`` scratch of n + 1."""
    cdef int k = 0, i, q, lo, hi
    cdef double s, xi, xv, best, val, X0, X1, xq
    # lower envelope of (x - l_i)^2 + f_i over i (Felzenszwalb & Huttenlocher 2012, fig. 2)
    v[0] = 0
    z[0] = -INFINITY
    z[1] = INFINITY
    for i in range(1, n):
        xi = l0 + i * p
        while True:  # z[0] = -inf ends the loop at k = 0 at the latest
            xv = l0 + v[k] * p
            s = ((f[i] + xi * xi) - (f[v[k]] + xv * xv)) / (2.0 * (xi - xv))
            if s <= z[k]:
                k = k - 1
            else:
                break
        k = k + 1
        v[k] = i
        z[k] = s
        z[k + 1] = INFINITY
    # right-hand parts at X1 (increasing in q), then the left-hand ones at X0 - p (also increasing)
    k = 0
    for q in range(nq):
        xq = x0 + (q + 1) * w
        while z[k + 1] < xq:
            k = k + 1
        xv = l0 + v[k] * p
        out[q] = (xq - xv) * (xq - xv) + f[v[k]]
    k = 0
    for q in range(nq):
        xq = x0 + q * w - p
        while z[k + 1] < xq:
            k = k + 1
        xv = l0 + v[k] * p
        val = (xq - xv) * (xq - xv) + f[v[k]]
        if val < out[q]:
            out[q] = val
        # overlapping patches: l_i <= X1 and l_i + p >= X0
        X0 = x0 + q * w
        X1 = X0 + w
        lo = <int>floor((X0 - p - l0) / p)
        hi = <int>floor((X1 - l0) / p) + 1
        if lo < 0:
            lo = 0
        if hi > n - 1:
            hi = n - 1
        for i in range(lo, hi + 1):
            xi = l0 + i * p
            if xi <= X1 and xi + p >= X0 and f[i] < out[q]:
                out[q] = f[i]


def box_distance_volume(
    const double[:, ::1] hmax,
    double pu0,
    double pv0,
    double pu,
    double pv,
    double depth,
    double[:, :, ::1] out,
    int num_threads,
):
    """Squared-distance transform of every layer, then the square root: ``out`` (D, Hm, Wm) is the
    distance (texture units) from voxel box ``(i, j, k)`` to the prisms of the patches.

    ``hmax`` (Hp, Wp): each patch's maximum height (``[0, 1]``; the half-patches' of
    ``euclidean.half_patch_maxima``); patch ``(a, b)`` spans ``u in [pu0 + a pu, pu0 + (a + 1) pu]``, ``v`` likewise with ``pv0``,
    ``pv``.  Box ``(i, j, k)`` spans ``[i / Wm, (i + 1) / Wm] x [j / Hm, (j + 1) / Hm]`` and
    ``w in [k / D, (k + 1) / D]`` (physical ``z = w * depth``).
    """
    cdef int D = out.shape[0], Hm = out.shape[1], Wm = out.shape[2]
    cdef int Hp = hmax.shape[0], Wp = hmax.shape[1]
    cdef int k, a, i, j, t = 0, nmax = Hp if Hp > Wp else Wp
    cdef double z0, g
    cdef double* rows = <double*>malloc(<size_t>Hp * Wm * sizeof(double))   # pass 1: (Hp, Wm)
    cdef double* cols = <double*>malloc(<size_t>Wm * Hp * sizeof(double))   # transposed (Wm, Hp)
    cdef double* fl = <double*>malloc(<size_t>Hp * Wp * sizeof(double))     # one layer's f
    cdef double* res = <double*>malloc(<size_t>Wm * Hm * sizeof(double))    # pass 2: (Wm, Hm)
    cdef int* vs = <int*>malloc(<size_t>num_threads * (nmax + 1) * sizeof(int))
    cdef double* zs = <double*>malloc(<size_t>num_threads * (nmax + 2) * sizeof(double))
    if rows == NULL or cols == NULL or fl == NULL or res == NULL or vs == NULL or zs == NULL:
        free(rows); free(cols); free(fl); free(res); free(vs); free(zs)
        raise MemoryError("box_distance_volume: scratch buffers")
    try:
        with nogil:
            for k in range(D):
                z0 = (<double>k / D) * depth
                for a in prange(Hp, num_threads=num_threads, schedule="static"):
                    for i in range(Wp):
                        g = z0 - hmax[a, i] * depth
                        fl[<size_t>a * Wp + i] = g * g if g > 0.0 else 0.0
                with parallel(num_threads=num_threads):
                    t = threadid()
                    for a in prange(Hp, schedule="static"):
                        envelope_row(&fl[<size_t>a * Wp], Wp, pu0, pu, Wm, 0.0, 1.0 / Wm,
                                     &rows[<size_t>a * Wm], &vs[t * (nmax + 1)], &zs[t * (nmax + 2)])
                for i in prange(Wm, num_threads=num_threads, schedule="static"):
                    for a in range(Hp):
                        cols[<size_t>i * Hp + a] = rows[<size_t>a * Wm + i]
                with parallel(num_threads=num_threads):
                    t = threadid()
                    for i in prange(Wm, schedule="static"):
                        envelope_row(&cols[<size_t>i * Hp], Hp, pv0, pv, Hm, 0.0, 1.0 / Hm,
                                     &res[<size_t>i * Hm], &vs[t * (nmax + 1)], &zs[t * (nmax + 2)])
                for j in prange(Hm, num_threads=num_threads, schedule="static"):
                    for i in range(Wm):
                        out[k, j, i] = sqrt(res[<size_t>i * Hm + j])
    finally:
        free(rows); free(cols); free(fl); free(res); free(vs); free(zs)


# The margin march of a bin's bake advances every free voxel of one row of the map together, one
# step at a time over a compacted list of the row's unfinished voxels: a voxel's steps form a chain
# of dependent loads and square roots, and a row of independent chains lets the processor overlap
# them (voxel after voxel, the march ran 1.5x slower).  Each voxel's result is the one its own
# sequential march gives, so the order changes nothing.  The interval search stays voxel after
# voxel: most voxels stop at its first test, and the same lockstep was measured slower there.


cdef void march_row(const float* box, int W, int H, int D, int k, int j, double du, double dv, double dz,
                    double ax, double ay, double az, double chord, bint repeat, double stop_margin,
                    int max_steps, double cap, float* out_row, double* s_row, int* live) noexcept nogil:
    """The margin march of every voxel of row ``(k, j)`` (see ``cone_march_volume``) into ``out_row``."""
    cdef const float* row = box + (<size_t>k * H + j) * W
    cdef double idu = 1.0 / du, idv = 1.0 / dv, idz = 1.0 / dz, grow = 1.0 / (1.0 + chord)
    cdef double cy = (j + 0.5) * dv, cz = (k + 0.5) * dz, s, px, py, pz, fx, fy, fz, ex, ey, ez, m
    cdef int i, q, n = 0, kept, step, ni, nj, nk
    cdef bint go
    cdef float fs
    for i in range(W):
        s_row[i] = row[i]  # the march starts at the box distance: every ray is free up to it
        if row[i] > 0.0:
            live[n] = i
            n = n + 1
    for step in range(max_steps):
        if n == 0:
            break
        kept = 0
        for q in range(n):
            i = live[q]
            s = s_row[i]
            px = (i + 0.5) * du + s * ax
            py = cy + s * ay
            pz = cz + s * az
            fx = floor(px * idu)
            fy = floor(py * idv)
            fz = floor(pz * idz)
            ex = px - (fx + 0.5) * du
            ey = py - (fy + 0.5) * dv
            ez = pz - (fz + 0.5) * dz
            nk = <int>fz
            if nk > D - 1:
                nk = D - 1  # above the map: farther from the solid than the top layer's box
            ni = <int>fx
            nj = <int>fy
            go = pz >= 0.0
            if repeat:  # wrap into the tile (rare: an integer division only then)
                if ni < 0 or ni >= W:
                    ni = ni % W
                    ni = ni + W if ni < 0 else ni
                if nj < 0 or nj >= H:
                    nj = nj % H
                    nj = nj + H if nj < 0 else nj
            elif ni < 0 or ni >= W or nj < 0 or nj >= H:
                go = False  # clamp: no bound outside the tile; stop here (safe)
            if go:
                m = box[(<size_t>nk * H + nj) * W + ni] - sqrt(ex * ex + ey * ey + ez * ez) - s * chord
                go = m > stop_margin
            if go:
                s_row[i] = s + m * grow
                live[kept] = i
                kept = kept + 1
        n = kept
    for i in range(W):
        s = s_row[i]
        if s > cap:
            s = cap  # a cap only lowers a bound
        fs = <float>s
        if fs > s:
            fs = nextafterf(fs, 0.0)
        out_row[i] = fs


def cone_march_volume(
    const float[:, :, ::1] box,
    double du,
    double dv,
    double dz,
    double ax,
    double ay,
    double az,
    double chord,
    bint repeat,
    double stop_margin,
    int max_steps,
    double cap,
    float[:, :, ::1] out,
    int num_threads,
):
    """For every voxel, the bin's free distance along its axis (see ``cone.py``), texture units, at
    least the voxel's own box distance and at most ``cap``, rounded toward zero to float32.

    ``box`` (D, Hm, Wm): the Euclidean box distances (texture units) ``B``; ``du, dv, dz`` the voxel
    size (texture units; ``dz = depth / D``); ``(ax, ay, az)`` the bin's unit axis in physical
    tangent space (``az < 0``); ``chord = 2 sin(half_angle / 2)``, the most a unit direction of the
    bin differs from the axis.  From ``s = B`` of the voxel (centre ``c``) the march advances ``s`` by
    ``m / (1 + chord)`` while the margin ``m = B[n] - |c + s a - c_n| - s chord`` (``n`` the voxel
    holding ``c + s a``, ``c_n`` its centre) exceeds ``stop_margin``, at most ``max_steps`` times;
    the result is the ``s`` reached.
    """
    cdef int D = out.shape[0], H = out.shape[1], W = out.shape[2]
    cdef int k, j, t = 0
    if box.shape[0] != D or box.shape[1] != H or box.shape[2] != W:
        raise ValueError("cone_march_volume: box and out must have the same shape")
    cdef double* s_rows = <double*>malloc(<size_t>num_threads * W * sizeof(double))
    cdef int* lives = <int*>malloc(<size_t>num_threads * W * sizeof(int))
    if s_rows == NULL or lives == NULL:
        free(s_rows); free(lives)
        raise MemoryError("cone_march_volume: row buffers")
    try:
        with nogil, parallel(num_threads=num_threads):
            t = threadid()
            for k in prange(D, schedule="dynamic"):
                for j in range(H):
                    march_row(&box[0, 0, 0], W, H, D, k, j, du, dv, dz, ax, ay, az, chord, repeat, stop_margin,
                              max_steps, cap, &out[k, j, 0], &s_rows[<size_t>t * W], &lives[<size_t>t * W])
    finally:
        free(s_rows); free(lives)


ctypedef fused real:
    float
    double


def quantise_sqrt_u8(const real[::1] dist, double value_range, unsigned char[::1] out, int num_threads):
    """``out[i] = floor(255 sqrt(min(dist[i] / value_range, 1)))``, lowered while ``out^2 * scale``
    exceeds ``dist[i]`` (``scale = value_range / 255^2``): the uint8 code of
    ``distance_map.quantise``, never above the distance.  ``dist``: float32 (a bin bake's values,
    without a float64 copy of the volume) or float64.  Returns ``scale``."""
    cdef Py_ssize_t n = dist.shape[0], i
    cdef double scale = value_range / (255.0 * 255.0), x, q
    if out.shape[0] != n:
        raise ValueError("quantise_sqrt_u8: dist and out must have the same length")
    for i in prange(n, nogil=True, num_threads=num_threads, schedule="static"):
        x = dist[i] / value_range
        if not (x > 0.0):
            x = 0.0
        if x > 1.0:
            x = 1.0
        q = floor(255.0 * sqrt(x))
        while q > 0.0 and q * q * scale > dist[i]:
            q = q - 1.0
        out[i] = <unsigned char>q
    return scale


cdef inline int floor_log2(int n) noexcept nogil:
    """``floor(log2(n))`` for ``n >= 1``."""
    cdef int k = 0
    while n > 1:
        n = n >> 1
        k = k + 1
    return k


cdef inline bint interval_free(const unsigned short* table, int K, int Ph, int Pw, double height_unit, int a_lo,
                               int b_lo, int Wh, int Hh, double x0, double y0, double z0, double du, double dv,
                               const double* bounds, bint repeat, double s, double s2) noexcept nogil:
    """True when every ray of the bin from voxel box ``[x0, x0 + du] x [y0, y0 + dv] x [z0, ...]`` is
    free for ``s`` in ``[s, s2]``: the box ``Q`` that bounds those rays' points (the voxel box plus
    ``[s, s2]`` times the bounds of the cone's directions, ``bounds`` = ``(lo_x, hi_x, lo_y, hi_y,
    lo_z)``, see ``cone_interval_volume``) is above the floor and above the largest half-patch
    maximum under its footprint (four reads of the sparse table)."""
    cdef double bottom = z0 + s2 * bounds[4], u0, u1, v0, v1
    cdef int a0, a1, b0, b1, na, nb, kx, ky, m
    cdef size_t plane
    cdef unsigned short q, q2
    if not (bottom > 0.0):
        return False
    # s >= 0, so the least of s * lo over [s, s2] is at s when lo >= 0, at s2 when lo < 0 (and the
    # greatest of s * hi likewise)
    u0 = (x0 + (s * bounds[0] if bounds[0] >= 0.0 else s2 * bounds[0])) * Wh
    u1 = (x0 + du + (s2 * bounds[1] if bounds[1] >= 0.0 else s * bounds[1])) * Wh
    v0 = (y0 + (s * bounds[2] if bounds[2] >= 0.0 else s2 * bounds[2])) * Hh
    v1 = (y0 + dv + (s2 * bounds[3] if bounds[3] >= 0.0 else s * bounds[3])) * Hh
    # half-patches whose squares [a + 1, a + 2] (in units of 1 / Wh) meet [u0, u1] (one more at most)
    a0 = <int>floor(u0 - 2.0)
    a1 = <int>floor(u1 - 1.0)
    b0 = <int>floor(v0 - 2.0)
    b1 = <int>floor(v1 - 1.0)
    na = a1 - a0 + 1
    nb = b1 - b0 + 1
    if na > (1 << K) - 1 or nb > (1 << K) - 1:
        return False
    if repeat:  # wrap the lower corner into the tile (the table holds 2^K patches past its end)
        if a0 < 0 or a0 >= Wh:  # rare: an integer division only then
            m = a0 % Wh
            m = m + Wh if m < 0 else m
            a1 = a1 - a0 + m
            a0 = m
        if b0 < 0 or b0 >= Hh:
            m = b0 % Hh
            m = m + Hh if m < 0 else m
            b1 = b1 - b0 + m
            b0 = m
    else:
        a0 = a0 - a_lo
        a1 = a1 - a_lo
        b0 = b0 - b_lo
        b1 = b1 - b_lo
    if a0 < 0 or b0 < 0 or a1 >= Pw or b1 >= Ph:
        return False
    kx = floor_log2(na)
    ky = floor_log2(nb)
    plane = (<size_t>kx * K + ky) * Ph
    a1 = a1 - (1 << kx) + 1
    b1 = b1 - (1 << ky) + 1
    q = table[(plane + b0) * Pw + a0]
    q2 = table[(plane + b0) * Pw + a1]
    q = q if q > q2 else q2
    q2 = table[(plane + b1) * Pw + a0]
    q = q if q > q2 else q2
    q2 = table[(plane + b1) * Pw + a1]
    q = q if q > q2 else q2
    return q * height_unit < bottom


cdef void interval_row(const float* box, const unsigned short* table, int K, int Ph, int Pw, double height_unit,
                       int a_lo, int b_lo, int Wh, int Hh, int Wm, int Hm, int k, int j, double du, double dv,
                       double dz, const double* bounds, bint repeat, double min_step,
                       int max_tests, double cap, float* out_row) noexcept nogil:
    """The interval tests of every voxel of row ``(k, j)`` (see ``cone_interval_volume``), in place,
    voxel after voxel (the comment above ``march_row`` says why)."""
    cdef const float* row = box + (<size_t>k * Hm + j) * Wm
    cdef double voxel = du if du < dv else dv, y0 = j * dv, z0 = k * dz, s, s2, delta
    cdef int i, tests
    cdef bint ok
    cdef float fs
    voxel = voxel if voxel < dz else dz
    for i in range(Wm):
        s = out_row[i]
        if not (row[i] > 0.0 and s < cap and max_tests > 0):
            continue
        # the probe: one test of the shortest interval; a voxel that fails it (most of them: the
        # march already reached the surface's reach) is done after one test, not a run of halvings
        if not interval_free(table, K, Ph, Pw, height_unit, a_lo, b_lo, Wh, Hh, i * du, y0, z0, du, dv, bounds,
                             repeat, s, s + min_step):
            continue
        s = s + min_step
        delta = 0.5 * s if 0.5 * s > voxel else voxel
        tests = 1
        while tests < max_tests and delta >= min_step and s < cap:
            tests = tests + 1
            s2 = s + delta
            ok = interval_free(table, K, Ph, Pw, height_unit, a_lo, b_lo, Wh, Hh, i * du, y0, z0, du, dv, bounds,
                               repeat, s, s2)
            s = s2 if ok else s
            delta = 2.0 * delta if ok else 0.5 * delta
        if s > cap:
            s = cap
        fs = <float>s
        if fs > s:
            fs = nextafterf(fs, 0.0)
        out_row[i] = fs


def cone_interval_volume(
    const float[:, :, ::1] box,
    const unsigned short[:, :, :, ::1] table,
    double height_unit,
    int a_lo,
    int b_lo,
    int Wh,
    int Hh,
    double du,
    double dv,
    double dz,
    const double[::1] bounds,
    bint repeat,
    double min_step,
    int max_tests,
    double cap,
    float[:, :, ::1] out,
    int num_threads,
):
    """Extend every voxel's bin bound ``out`` (D, Hm, Wm; safe on entry, texture units) by interval
    tests against the patches' maximum heights (see ``cone.py``), in place.

    ``bounds`` ``(lo_x, hi_x, lo_y, hi_y, lo_z)``: the least and greatest ``x`` and ``y`` and the
    least ``z`` over the cone's unit directions (physical tangent space; ``cone.direction_bounds``).

    ``table`` (K, K, Ph, Pw): a 2-D sparse table of the half-patch maxima (``cone.py``,
    :func:`patch_max_table`), ``table[kx, ky, b, a]`` the largest code over half-patches ``a .. a +
    2^kx - 1`` by ``b .. b + 2^ky - 1`` of the table (table entry ``(a, b)`` is the height map's
    half-patch ``(a + a_lo, b + b_lo)``; ``Wh``, ``Hh`` half-patches a row and a column, twice the
    texels, half-patch ``a`` spanning ``u`` in ``[(a + 1) / Wh, (a + 2) / Wh]``, from the first
    texel centre; wrapped for ``repeat``, where ``a_lo = b_lo = 0`` and the table holds ``Wh + 2^K``
    half-patches a row); a code times ``height_unit`` is at least the half-patch's maximum physical
    height.  ``box``: the Euclidean box distances (a voxel with ``box = 0`` is left as it is).

    Per voxel, from its value ``s``: a probe of ``[s, s + min_step]`` (a voxel that fails it keeps
    ``s``), then tests of ``[s, s + delta]`` from ``delta = max(s / 2, voxel)``, doubling ``delta``
    on success (``s`` moves to the interval's end) and halving it on failure, until ``delta <
    min_step``, ``max_tests`` tests (the probe included) or the cap.
    """
    cdef int D = out.shape[0], Hm = out.shape[1], Wm = out.shape[2]
    cdef int K = table.shape[0], Ph = table.shape[2], Pw = table.shape[3]
    cdef int k, j
    if box.shape[0] != D or box.shape[1] != Hm or box.shape[2] != Wm:
        raise ValueError("cone_interval_volume: box and out must have the same shape")
    if table.shape[1] != K or K < 1 or K > 16:
        raise ValueError("cone_interval_volume: table must be (K, K, Ph, Pw)")
    if bounds.shape[0] != 5:
        raise ValueError("cone_interval_volume: bounds must be (lo_x, hi_x, lo_y, hi_y, lo_z)")
    for k in prange(D, nogil=True, num_threads=num_threads, schedule="dynamic"):
        for j in range(Hm):
            interval_row(&box[0, 0, 0], &table[0, 0, 0, 0], K, Ph, Pw, height_unit, a_lo, b_lo, Wh, Hh, Wm, Hm, k,
                         j, du, dv, dz, &bounds[0], repeat, min_step, max_tests, cap, &out[k, j, 0])
