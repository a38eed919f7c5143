# cython: language_level=3
"""Kernel of the ``exact`` method: the first hit on the bilinear surface, found exactly.

See ``parallax/methods/exact.py`` for the algorithm, the cost model and the limits; this file
evaluates it.  Coordinates: texel-centre space ``x = u * W - 0.5``, ``y = v * H - 0.5``; cell
``(i, j)`` is ``[i, i + 1] x [j, j + 1]`` there, a bilinear patch of the four texels at its
corners.  Along the ray, ``x = xs + ax * tau``, ``y = ys + ay * tau``, ``w = ws + kw * tau``, where
``tau = t - t_start`` is the ray parameter counted from the start of the walk.
"""

from libc.math cimport floor, fabs, sqrt, copysign, INFINITY
from cython.parallel cimport prange

from parallax._sampling cimport HeightMap, bilinear_height, texel
from parallax.methods._ray_common cimport (real, Reals, RayView, KernelRays, kernel_rays, Vec3, unit_view,
                                           record_point)

cdef enum:
    MAX_LEVELS = 32

#: Largest |texel-centre coordinate| a walk may start at: 2^52, below which a double holds every
#: integer (so ``floor`` and the conversions to ``long long`` below are exact and in range).
cdef double MAX_WALK_COORD = 4503599627370496.0


cdef struct Pyramid:
    # Maximum-height pyramid (repeat addressing only): level 0 holds, per cell, the largest of its
    # four corner heights; level k the largest over blocks of 2^k x 2^k cells.
    const float* data
    int levels                      # number of levels (>= 1 for repeat)
    long long offset[MAX_LEVELS]    # start of level k in data
    long long nx[MAX_LEVELS]        # blocks per row at level k
    long long ny[MAX_LEVELS]        # blocks per column at level k
    long long mx[MAX_LEVELS]        # nx[k] - 1 when nx[k] is a power of two (wrap by a mask), else -1
    long long my[MAX_LEVELS]        # the same for ny[k]


cdef struct RayResult:
    double u, v, w, t
    int hit, iterations, fetches, recorded


cdef inline long long wrap(long long a, long long n, long long mask) noexcept nogil:
    """``a`` modulo ``n`` in ``[0, n)``; ``mask`` is ``n - 1`` when ``n`` is a power of two (then
    one AND, the same value for negative ``a`` in two's complement), else -1 (a division)."""
    cdef long long r
    if mask >= 0:
        return a & mask
    r = a % n
    if r < 0:
        r += n
    return r


cdef inline double quad(double c0, double c1, double c2, double s) noexcept nogil:
    return c0 + s * (c1 + s * c2)


cdef inline double first_root(double c0, double c1, double c2, double L) noexcept nogil:
    """Smallest ``s`` in ``[0, L]`` with ``c0 + c1 s + c2 s^2 <= 0``; ``-1`` when there is none.

    The quadratic is the ray's height above the patch.  Its minimum over ``[0, L]`` is at an end or
    at the vertex, which gives a bracket ``[0, hi]`` holding exactly one sign change; the root in it
    comes from the cancellation-free quadratic formula (bisection if rounding pushes both roots
    outside).  A vertex within 1e-13 of zero (relative) counts as a tangent hit.
    """
    cdef double scale, hi, fL, sv, fv, disc, q, r, r1, r2, tol, lo, mid
    cdef int it
    if c0 <= 0.0:
        return 0.0          # already in the solid (a ray starting in the solid, or a boundary)
    if not (L > 0.0):
        return -1.0
    scale = c0 + fabs(c1) * L + fabs(c2) * L * L
    hi = L
    fL = quad(c0, c1, c2, L)
    if c2 > 0.0:
        sv = -c1 / (2.0 * c2)
        if sv > 0.0 and sv < L:
            fv = quad(c0, c1, c2, sv)
            if fv > 1e-13 * scale:
                return -1.0
            hi = sv
        elif fL > 0.0:
            return -1.0
    elif fL > 0.0:
        return -1.0
    # Now f(0) > 0 >= f(hi) (up to the tangent tolerance) and f is monotone on [0, hi].
    if fabs(c2) * hi * hi <= 1e-12 * (fabs(c1) * hi + c0):
        r = -c0 / c1 if c1 < 0.0 else hi
    else:
        disc = c1 * c1 - 4.0 * c2 * c0
        if disc < 0.0:
            disc = 0.0      # a tangent root within rounding
        q = -0.5 * (c1 + copysign(sqrt(disc), c1))
        r1 = q / c2
        r2 = c0 / q if q != 0.0 else r1
        if r2 < r1:
            r1, r2 = r2, r1
        tol = 1e-9 * hi
        if r1 >= -tol and r1 <= hi + tol:
            r = r1
        elif r2 >= -tol and r2 <= hi + tol:
            r = r2
        else:
            lo = 0.0
            r = hi
            for it in range(80):
                mid = 0.5 * (lo + r)
                if quad(c0, c1, c2, mid) > 0.0:
                    lo = mid
                else:
                    r = mid
    if r < 0.0:
        r = 0.0
    if r > hi:
        r = hi
    return r


cdef inline double cell_root(const HeightMap* m, long long i, long long j, double fxa, double fya,
                             double wa, double ax, double ay, double kw, double L) noexcept nogil:
    """First solid point of the ray in cell (i, j): ``s`` in ``[0, L]`` from the cell entry, or -1.

    ``(fxa, fya)``: the entry point relative to the cell's corner (i, j); ``wa`` its height.
    """
    cdef double h00 = texel(m, i, j)
    cdef double h10 = texel(m, i + 1, j)
    cdef double h01 = texel(m, i, j + 1)
    cdef double h11 = texel(m, i + 1, j + 1)
    cdef double B = h10 - h00
    cdef double C = h01 - h00
    cdef double D = h11 - h10 - h01 + h00
    cdef double c0 = wa - (h00 + B * fxa + C * fya + D * fxa * fya)
    cdef double c1 = kw - (B * ax + C * ay + D * (fxa * ay + fya * ax))
    cdef double c2 = -D * ax * ay
    return first_root(c0, c1, c2, L)


cdef inline bint solve_cell(
    const HeightMap* m, long long ci, long long cj, double u0, double v0, double dx, double dy, double t_start,
    double xs, double ys, double ws, double ax, double ay, double kw, double tau_a, double tau_b,
    double* ray_path, int capacity, int* recorded, int* fetches, double* tau_hit,
) noexcept nogil:
    """One step of either walk: record the entry of cell (ci, cj) at ``tau_a``, solve the cell on
    ``[tau_a, tau_b]`` (one fetch of its four texels); True, with ``tau_hit``, at a solid point."""
    record_point(ray_path, capacity, recorded, u0 + dx * (t_start + tau_a), v0 + dy * (t_start + tau_a),
                 ws + kw * tau_a)
    cdef double s = cell_root(m, ci, cj, xs + ax * tau_a - ci, ys + ay * tau_a - cj, ws + kw * tau_a, ax, ay,
                              kw, tau_b - tau_a)
    fetches[0] += 1
    if s >= 0.0:
        tau_hit[0] = tau_a + s
        return True
    return False


cdef inline RayResult trace_one(
    const HeightMap* m, const Pyramid* pyr, double hmin, double hmax,
    double u0, double v0, double vx, double vy, double vz, double depth, long long max_cells,
    double* ray_path, int capacity,
) noexcept nogil:
    cdef RayResult r
    cdef Vec3 d = unit_view(vx, vy, vz)
    cdef double h0, kw, t_start, tau_end, xs, ys, ws, ax, ay, tau_a, tau_b, tau_x, tau_y, tau_hit
    cdef double t, wb, block_max, W = m.width, H = m.height
    cdef long long ci, cj, bi, bj, lo_x, lo_y, size, steps = 0
    cdef int fetches = 0, recorded = 0, k, top
    cdef bint found = False
    r.u = u0
    r.v = v0
    r.w = 1.0
    r.t = 0.0
    r.hit = 0
    record_point(ray_path, capacity, &recorded, u0, v0, 1.0)
    if not (d.z < 0.0):
        # The ray never descends: solid at t = 0 or a miss.  Without a texel at height 1, no fetch.
        if hmax >= 1.0:
            h0 = bilinear_height(m, u0, v0)
            steps = 1
            fetches = 1
            r.hit = 1 if h0 >= 1.0 else 0
        r.iterations = <int>steps
        r.fetches = fetches
        r.recorded = recorded
        return r

    kw = d.z / depth                                 # dw / dt
    t_start = (1.0 - hmax) * depth / (-d.z)          # where w = max height: nothing above
    tau_end = (1.0 - hmin) * depth / (-d.z) - t_start  # where w = min height: a hit before
    ws = 1.0 + kw * t_start
    ax = d.x * W
    ay = d.y * H
    xs = (u0 + d.x * t_start) * W - 0.5
    ys = (v0 + d.y * t_start) * H - 0.5
    tau_a = 0.0
    tau_hit = -1.0
    if not (fabs(xs) < MAX_WALK_COORD and fabs(ys) < MAX_WALK_COORD and tau_end < INFINITY and ws > -INFINITY):
        # The walk cannot start: a ray so near horizontal that its start overflows (-V.z below
        # about depth / 1e300), or a start so far out that a double has no texel precision left
        # (no integer conversion below may see such a value).  It gives up at once: a miss.
        r.iterations = 0
        r.fetches = 0
        r.recorded = recorded
        return r

    if m.repeat:
        # Wrap the start into the first tile: the walk is local, far-away uv stays precise.
        xs = xs - floor(xs / W) * W
        ys = ys - floor(ys / H) * H
        ci = <long long>floor(xs)
        cj = <long long>floor(ys)
        top = pyr.levels - 1
        k = top
        while True:
            steps += 1
            if steps > max_cells:
                break
            size = (<long long>1) << k
            # The block: floor(ci / 2^k) as an arithmetic shift (a 64-bit division per axis and
            # step was a fifth of the walk's time).
            bi = ci >> k
            bj = cj >> k
            lo_x = bi * size
            lo_y = bj * size
            if ax > 0.0:
                tau_x = (lo_x + size - xs) / ax
            elif ax < 0.0:
                tau_x = (lo_x - xs) / ax
            else:
                tau_x = INFINITY
            if ay > 0.0:
                tau_y = (lo_y + size - ys) / ay
            elif ay < 0.0:
                tau_y = (lo_y - ys) / ay
            else:
                tau_y = INFINITY
            tau_b = tau_x if tau_x < tau_y else tau_y
            if tau_b > tau_end:
                tau_b = tau_end
            if tau_b < tau_a:
                tau_b = tau_a
            wb = ws + kw * tau_b          # lowest point of the ray in this block
            block_max = pyr.data[pyr.offset[k] + wrap(bj, pyr.ny[k], pyr.my[k]) * pyr.nx[k]
                                 + wrap(bi, pyr.nx[k], pyr.mx[k])]
            if not (wb > block_max):
                if k > 0:
                    k -= 1                # the ray may dip under this block's top: look closer
                    continue
                if solve_cell(m, ci, cj, u0, v0, d.x, d.y, t_start, xs, ys, ws, ax, ay, kw, tau_a, tau_b,
                              ray_path, capacity, &recorded, &fetches, &tau_hit):
                    found = True
                    break
            if tau_b >= tau_end:
                tau_hit = tau_end         # w = min height: solid, whatever rounding said
                found = True
                break
            # Leave the block: step across the face(s) the ray exits through.
            if tau_x <= tau_y:
                ci = lo_x + size if ax > 0.0 else lo_x - 1
            else:
                ci = <long long>floor(xs + ax * tau_b)
                if ci < lo_x:
                    ci = lo_x
                elif ci > lo_x + size - 1:
                    ci = lo_x + size - 1
            if tau_y <= tau_x:
                cj = lo_y + size if ay > 0.0 else lo_y - 1
            else:
                cj = <long long>floor(ys + ay * tau_b)
                if cj < lo_y:
                    cj = lo_y
                elif cj > lo_y + size - 1:
                    cj = lo_y + size - 1
            tau_a = tau_b
            if k < top:
                k += 1
    else:
        # Clamp: cells -1 and W-1 (and -1, H-1) reach to infinity; their patches are constant
        # across the unbounded direction.  Plain cell walk.
        if xs < -1.0:
            ci = -1
        elif xs >= m.width - 1:
            ci = m.width - 1
        else:
            ci = <long long>floor(xs)
        if ys < -1.0:
            cj = -1
        elif ys >= m.height - 1:
            cj = m.height - 1
        else:
            cj = <long long>floor(ys)
        while True:
            steps += 1
            if steps > max_cells:
                break
            if ax > 0.0 and ci < m.width - 1:
                tau_x = (ci + 1 - xs) / ax
            elif ax < 0.0 and ci > -1:
                tau_x = (ci - xs) / ax
            else:
                tau_x = INFINITY
            if ay > 0.0 and cj < m.height - 1:
                tau_y = (cj + 1 - ys) / ay
            elif ay < 0.0 and cj > -1:
                tau_y = (cj - ys) / ay
            else:
                tau_y = INFINITY
            tau_b = tau_x if tau_x < tau_y else tau_y
            if tau_b > tau_end:
                tau_b = tau_end
            if tau_b < tau_a:
                tau_b = tau_a
            if solve_cell(m, ci, cj, u0, v0, d.x, d.y, t_start, xs, ys, ws, ax, ay, kw, tau_a, tau_b,
                          ray_path, capacity, &recorded, &fetches, &tau_hit):
                found = True
                break
            if tau_b >= tau_end:
                tau_hit = tau_end
                found = True
                break
            if tau_x <= tau_y:
                ci += 1 if ax > 0.0 else -1
            if tau_y <= tau_x:
                cj += 1 if ay > 0.0 else -1
            tau_a = tau_b

    if steps > max_cells:
        steps = max_cells
    r.iterations = <int>steps
    r.fetches = fetches
    if found:
        t = t_start + tau_hit
        r.u = u0 + d.x * t
        r.v = v0 + d.y * t
        r.w = ws + kw * tau_hit
        if r.w < 0.0:
            r.w = 0.0
        r.t = t
        r.hit = 1
        record_point(ray_path, capacity, &recorded, r.u, r.v, r.w)
    r.recorded = recorded
    return r


cdef inline void store_result(real* uv_out, real* w_out, real* t_out, const RayView* v, Py_ssize_t i,
                              const RayResult* r) noexcept nogil:
    """Ray ``i``'s answer into the output arrays."""
    uv_out[2 * i] = <real>r.u
    uv_out[2 * i + 1] = <real>r.v
    w_out[i] = <real>r.w
    t_out[i] = <real>r.t
    v.hit[i] = <unsigned char>r.hit
    v.iterations[i] = r.iterations
    v.height_fetches[i] = r.fetches
    if v.path != NULL:
        v.path_len[i] = r.recorded if r.recorded < v.capacity else v.capacity


cdef void exact_rays(const RayView* v, const Reals* x, const Pyramid* pyr, double hmin, double hmax,
                     long long max_cells) noexcept:
    """Every ray of ``v``, one ray per step, on ``v.num_threads`` threads."""
    cdef Py_ssize_t i
    cdef RayResult r
    cdef double* ray_path
    for i in prange(v.n, nogil=True, num_threads=v.num_threads, schedule="dynamic", chunksize=256):
        ray_path = NULL
        if v.path != NULL:
            ray_path = v.path + i * v.capacity * 3
        r = trace_one(&v.hm, pyr, hmin, hmax, x.uv0[2 * i], x.uv0[2 * i + 1], x.view[3 * i], x.view[3 * i + 1],
                      x.view[3 * i + 2], v.depth, max_cells, ray_path, v.capacity)
        store_result(x.uv, x.w, x.t, v, i, &r)


def exact_kernel(rays, heightfield, *, double hmin, double hmax, const float[::1] pyramid,
                 const long long[::1] level_offset, const long long[::1] level_nx, const long long[::1] level_ny,
                 long long max_cells, int num_threads):
    """The exact first hit of every ray of ``rays`` (a ``RayBuffers``; the entry contract:
    ``_ray_common.pxd``).  ``hmin``, ``hmax``: the height range; ``pyramid`` with ``level_*``:
    the maximum pyramid (``exact.max_pyramid``, read with ``repeat`` addressing only);
    ``max_cells``: ``exact.py``'s parameter."""
    cdef KernelRays k = kernel_rays("exact_kernel", rays, heightfield, num_threads)
    cdef int level
    if not (0.0 <= hmin <= hmax <= 1.0) or max_cells < 0:
        raise ValueError(f"exact_kernel: need 0 <= hmin <= hmax <= 1 and max_cells >= 0, got {hmin}, {hmax}, {max_cells}")
    cdef Pyramid pyr
    pyr.levels = 0
    pyr.data = NULL
    if k.view.hm.repeat:
        if level_offset.shape[0] < 1 or level_offset.shape[0] > MAX_LEVELS:
            raise ValueError(f"exact_kernel: the pyramid needs 1..{MAX_LEVELS} levels")
        pyr.data = &pyramid[0]
        pyr.levels = <int>level_offset.shape[0]
        for level in range(pyr.levels):
            if (level_nx.shape[0] <= level or level_ny.shape[0] <= level or level_offset[level] < 0
                    or level_nx[level] < 1 or level_ny[level] < 1
                    or level_offset[level] + level_nx[level] * level_ny[level] > pyramid.shape[0]):
                raise ValueError("exact_kernel: a pyramid level lies outside the pyramid array")
            pyr.offset[level] = level_offset[level]
            pyr.nx[level] = level_nx[level]
            pyr.ny[level] = level_ny[level]
            pyr.mx[level] = level_nx[level] - 1 if (level_nx[level] & (level_nx[level] - 1)) == 0 else -1
            pyr.my[level] = level_ny[level] - 1 if (level_ny[level] & (level_ny[level] - 1)) == 0 else -1
    if k.view.f64:
        exact_rays(&k.view, &k.view.r64, &pyr, hmin, hmax, max_cells)
    else:
        exact_rays(&k.view, &k.view.r32, &pyr, hmin, hmax, max_cells)
