# cython: language_level=3
"""The one sphere-tracing kernel of ``donnelly`` and ``refined``: only the map differs.

Per ray (unit view ``V``, ``V.z < 0``; ``dir = (V.x, V.y, V.z / depth)`` per unit physical length):

``fixed`` (GPU style): exactly ``iterations`` steps ``t += dist(P(t))``, no early exit, no height
fetch; the answer is ``P(t)`` after the last step.  Rays go in tiles of ``TILE`` advanced
step-major (struct-of-arrays state); for ``repeat`` without recording the step body is branch-free
and vectorises (``steps_repeat``), otherwise the same arithmetic runs in scalar form
(``steps_general``).

``adaptive``: each iteration reads the map at ``P(t)`` (one trilinear fetch) and the four texels of
the height-map cell under ``P(t)`` (one bilinear fetch, with ``_sampling``'s addressing).  It stops
when the ray's height above the surface, ``(w - h(u, v)) * depth * texel_scale`` texels, is at most
``tolerance`` — a rule that does not depend on the map.  Otherwise, if the ray crosses the bilinear
patch of that cell, it goes exactly to the crossing and stops (the ray is free up to here, so that
crossing is its first hit); if not, it advances by the larger of two safe steps: the map's distance
or the exact step to where the ray leaves the cell.  The second step is what makes a safe map
converge: near the surface a safe map's values shrink to zero (its margin), and a pure sphere tracer
would stall short of the tolerance; the exact in-cell step cannot pass the surface, so both maps
stay safe and converge, through the same code.

Maps: ``maps`` is ``(M, D, H, W)``, ``M = 1`` (donnelly: the Euclidean map) or ``2`` (refined: the
refined map, then the Euclidean fallback), with one ``scale`` each (texture units per stored unit),
so a ray picks its map by an offset.  The primary map serves rays whose slope ``|V.xy| / -V.z`` is at
most ``max_slope`` (the refined map's ``Omega``), the fallback the others; with ``clamp`` addressing
a point outside the tile ``[0, 1]^2`` reads the fallback too.  Reads are trilinear, repeat-wrapped in
``u``, ``v`` for ``repeat`` (clamped for ``clamp``) and clamped in ``w``.
"""

from libc.math cimport floor, ceil, sqrt, fabs, INFINITY
from cython.parallel cimport prange

from parallax._sampling cimport HeightMap, bilinear_height, wrap_index, clamp_index, height_map
from parallax.methods._ray_common cimport real, Vec3, unit_view, record_point

ctypedef fused mapval:
    unsigned char
    float


cdef struct VolumeMap:
    int W, H, D
    bint repeat
    bint small  # every voxel index (both maps, plus the 4-byte pad) fits a 32-bit int


cdef inline double trilinear(const mapval* m, long long off, const VolumeMap* g, double u, double v, double w) noexcept nogil:
    """Trilinear read at (u, v, w) of the map starting at ``m + off``, in stored units."""
    cdef double x, y, z, fx, fy, fz, x0, y0, z0
    cdef long long i0, j0, k0, i1, j1, k1
    cdef int W = g.W, H = g.H, D = g.D
    if g.repeat:
        u = u - floor(u)
        v = v - floor(v)
    x = u * W - 0.5
    y = v * H - 0.5
    z = w * D - 0.5
    if not g.repeat:
        if x < 0.0:
            x = 0.0
        elif x > W - 1:
            x = W - 1
        if y < 0.0:
            y = 0.0
        elif y > H - 1:
            y = H - 1
    if z < 0.0:
        z = 0.0
    elif z > D - 1:
        z = D - 1
    x0 = floor(x)
    y0 = floor(y)
    z0 = floor(z)
    fx = x - x0
    fy = y - y0
    fz = z - z0
    i0 = <long long>x0
    j0 = <long long>y0
    k0 = <long long>z0
    if g.repeat:
        if i0 < 0:
            i0 += W
        if j0 < 0:
            j0 += H
        i1 = i0 + 1
        if i1 >= W:
            i1 -= W
        j1 = j0 + 1
        if j1 >= H:
            j1 -= H
    else:
        i1 = i0 + 1 if i0 + 1 < W else W - 1
        j1 = j0 + 1 if j0 + 1 < H else H - 1
    k1 = k0 + 1 if k0 + 1 < D else D - 1
    cdef long long plane = <long long>W * H
    cdef long long a = off + k0 * plane, b = off + k1 * plane
    cdef long long r0 = j0 * W, r1 = j1 * W
    cdef double c00 = m[a + r0 + i0] * (1.0 - fx) + m[a + r0 + i1] * fx
    cdef double c10 = m[a + r1 + i0] * (1.0 - fx) + m[a + r1 + i1] * fx
    cdef double c01 = m[b + r0 + i0] * (1.0 - fx) + m[b + r0 + i1] * fx
    cdef double c11 = m[b + r1 + i0] * (1.0 - fx) + m[b + r1 + i1] * fx
    cdef double c0 = c00 * (1.0 - fy) + c10 * fy
    cdef double c1 = c01 * (1.0 - fy) + c11 * fy
    return c0 * (1.0 - fz) + c1 * fz


cdef inline double fetch(const mapval* m, long long idx) noexcept nogil:
    """One stored value.  uint8 maps are read as the low byte of a 32-bit load (so a vectorised
    loop can gather them; ``kernel_maps`` pads the array by 4 bytes so the load stays inside)."""
    if mapval is float:
        return m[idx]
    else:
        return (<const unsigned int*>(<const unsigned char*>m + idx))[0] & 0xFF


cdef inline double fetch32(const mapval* m, int idx) noexcept nogil:
    """:func:`fetch` with a 32-bit index (for ``steps_repeat``: 32-bit gathers)."""
    if mapval is float:
        return m[idx]
    else:
        return (<const unsigned int*>(<const unsigned char*>m + idx))[0] & 0xFF


cdef struct CellStep:
    double above    # w - h at the current point (relief units, w scale)
    double step     # exact safe advance (t units): to the first crossing, or out of the cell
    bint crosses    # True: ``step`` ends on the surface


cdef inline CellStep cell_step(
    const HeightMap* hm, double u, double v, double w, double du_dt, double dv_dt, double dw_dt
) noexcept nogil:
    """Height above the bilinear surface at (u, v, w) and the exact in-cell step along the ray.

    The cell is the texel-centre patch the ray is in, chosen by the direction's sign on a boundary
    so that the step is never zero.  One bilinear fetch (four texels, ``_sampling``'s addressing).
    """
    cdef CellStep r
    cdef double x = u * hm.width - 0.5
    cdef double y = v * hm.height - 0.5
    cdef double a = du_dt * hm.width
    cdef double b = dv_dt * hm.height
    cdef double x0 = floor(x) if a >= 0.0 else ceil(x) - 1.0
    cdef double y0 = floor(y) if b >= 0.0 else ceil(y) - 1.0
    cdef double fx = x - x0, fy = y - y0
    cdef long long i0 = <long long>x0, j0 = <long long>y0
    # The four texels of the cell, with _sampling's addressing (wrap_index / clamp_index), each
    # index resolved once rather than once per texel as four texel() calls would (eight integer
    # divisions per fetch for repeat): the same values, read from the same HeightMap.
    cdef int ia, ib, ja, jb
    if hm.repeat:
        ia = wrap_index(i0, hm.width)
        ja = wrap_index(j0, hm.height)
        ib = ia + 1 if ia + 1 < hm.width else 0
        jb = ja + 1 if ja + 1 < hm.height else 0
    else:
        ia = clamp_index(i0, hm.width)
        ib = clamp_index(i0 + 1, hm.width)
        ja = clamp_index(j0, hm.height)
        jb = clamp_index(j0 + 1, hm.height)
    cdef const float* row_a = hm.texels + <Py_ssize_t>ja * hm.width
    cdef const float* row_b = hm.texels + <Py_ssize_t>jb * hm.width
    cdef double h00 = row_a[ia]
    cdef double h10 = row_a[ib]
    cdef double h01 = row_b[ia]
    cdef double h11 = row_b[ib]
    cdef double hx = h10 - h00, hy = h01 - h00, hxy = h00 - h10 - h01 + h11
    cdef double h0 = h00 + hx * fx + hy * fy + hxy * fx * fy
    cdef double tau = INFINITY, s, qa, qb, qc, disc, sq, qq, r1, r2, best
    r.above = w - h0
    r.crosses = False
    if a > 0.0:
        tau = (1.0 - fx) / a
    elif a < 0.0:
        tau = fx / (-a)
    if b > 0.0:
        s = (1.0 - fy) / b
        if s < tau:
            tau = s
    elif b < 0.0:
        s = fy / (-b)
        if s < tau:
            tau = s
    if dw_dt < 0.0:
        s = (w + 1.0) / (-dw_dt)  # far below the floor: the ray has hit by then
        if s < tau:
            tau = s
    # f(s) = w + dw_dt s - h(fx + a s, fy + b s) = qc + qb s + qa s^2, f(0) = above.
    qc = r.above
    qb = dw_dt - (hx * a + hy * b + hxy * (fx * b + fy * a))
    qa = -hxy * a * b
    best = INFINITY
    if qc <= 0.0:
        best = 0.0
    elif fabs(qa) < 1e-300 or fabs(qa) * tau < 1e-12 * fabs(qb):
        if qb < 0.0:
            best = -qc / qb
    else:
        disc = qb * qb - 4.0 * qa * qc
        if disc >= 0.0:
            sq = sqrt(disc)
            qq = -0.5 * (qb + sq) if qb >= 0.0 else -0.5 * (qb - sq)
            r1 = qq / qa
            r2 = qc / qq if qq != 0.0 else INFINITY
            if r1 > 0.0 and r1 < best:
                best = r1
            if r2 > 0.0 and r2 < best:
                best = r2
    if best <= tau:
        r.step = best
        r.crosses = True
    else:
        r.step = tau
        # rounding: a crossing the roots missed still shows as a sign change at the cell's end
        if qc + (qb + qa * tau) * tau <= 0.0:
            r.crosses = True
    return r

DEF TILE = 256


cdef inline void steps_repeat(
    const mapval* m, const VolumeMap* g, const double* ou, const double* ov, const double* du,
    const double* dv, const double* dw, double* tt, const long long* off, const double* sc,
    int count, int iterations,
) noexcept nogil:
    """The fixed-mode steps of one tile for ``repeat`` addressing without recording: the same
    arithmetic as :func:`trilinear`, written branch-free (wraps and clamps as min/max and integer
    selects) so that the loop over the tile vectorises, with gathers for the eight voxel reads."""
    cdef int it, r
    cdef int W = g.W, H = g.H, D = g.D
    cdef double Wd = W, Hd = H, Dd = D, Dm1 = D - 1
    # 32-bit voxel indices (the caller checks ``g.small``): gathers with 32-bit indices are
    # faster than with 64-bit ones (measured on the layered kernel's sampler: 9 %).
    cdef int plane = W * H
    cdef double t, u, v, w, x, y, z, x0, y0, z0, fx, fy, fz, c00, c10, c01, c11, c0, c1
    cdef int i0, i1, j0, j1, k0, k1, a, b, r0, r1
    for it in range(iterations):
        for r in range(count):
            t = tt[r]
            u = ou[r] + t * du[r]
            v = ov[r] + t * dv[r]
            w = 1.0 + t * dw[r]
            u = u - floor(u)
            v = v - floor(v)
            x = u * Wd - 0.5
            y = v * Hd - 0.5
            z = w * Dd - 0.5  # clamp with compares, not fmin/fmax (their NaN rules block vectorising)
            if z < 0.0:
                z = 0.0
            if z > Dm1:
                z = Dm1
            x0 = floor(x)
            y0 = floor(y)
            z0 = floor(z)
            fx = x - x0
            fy = y - y0
            fz = z - z0
            i0 = <int>x0
            j0 = <int>y0
            k0 = <int>z0
            i0 = i0 + W * (i0 < 0)
            j0 = j0 + H * (j0 < 0)
            i1 = i0 + 1
            i1 = i1 - W * (i1 >= W)
            j1 = j0 + 1
            j1 = j1 - H * (j1 >= H)
            k1 = k0 + 1
            k1 = k1 - (k1 >= D)
            a = <int>off[r] + k0 * plane
            b = <int>off[r] + k1 * plane
            r0 = j0 * W
            r1 = j1 * W
            c00 = fetch32(m, a + r0 + i0) * (1.0 - fx) + fetch32(m, a + r0 + i1) * fx
            c10 = fetch32(m, a + r1 + i0) * (1.0 - fx) + fetch32(m, a + r1 + i1) * fx
            c01 = fetch32(m, b + r0 + i0) * (1.0 - fx) + fetch32(m, b + r0 + i1) * fx
            c11 = fetch32(m, b + r1 + i0) * (1.0 - fx) + fetch32(m, b + r1 + i1) * fx
            c0 = c00 * (1.0 - fy) + c10 * fy
            c1 = c01 * (1.0 - fy) + c11 * fy
            tt[r] = t + (c0 * (1.0 - fz) + c1 * fz) * sc[r]


cdef inline void steps_general(
    const mapval* base, const VolumeMap* g, const double* ou, const double* ov, const double* du,
    const double* dv, const double* dw, double* tt, const long long* off, const double* sc,
    int count, int iterations, long long fb_off, double fb_scale, double* path_base, int capacity,
    Py_ssize_t start,
) noexcept nogil:
    """The fixed-mode steps of one tile, any addressing, with recording (the scalar form)."""
    cdef int it, r
    cdef double t, u, v, w, ss
    cdef long long o
    cdef bint repeat = g.repeat
    cdef double* rp
    for it in range(iterations):
        for r in range(count):
            t = tt[r]
            u = ou[r] + t * du[r]
            v = ov[r] + t * dv[r]
            w = 1.0 + t * dw[r]
            o = off[r]
            ss = sc[r]
            if not repeat and (u < 0.0 or u > 1.0 or v < 0.0 or v > 1.0):
                o = fb_off
                ss = fb_scale
            if path_base != NULL and it < capacity:
                rp = path_base + ((start + r) * capacity + it) * 3
                rp[0] = u
                rp[1] = v
                rp[2] = w
            tt[r] = t + trilinear(base, o, g, u, v, w) * ss


cdef void fixed_tile(
    const real* uv0, const real* view, real* uv_out, real* w_out, real* t_out, unsigned char* hit_out,
    int* iterations_out, int* height_fetches_out, int* map_fetches_out,
    const HeightMap* hm, const mapval* base, const VolumeMap* g, long long fb_off, double p_scale,
    double fb_scale, double max_slope, double depth, int iterations,
    double* path_base, int capacity, int* path_len, Py_ssize_t start, int count,
) noexcept nogil:
    """``stop = "fixed"`` for rays ``start .. start + count - 1`` (count <= TILE), step-major.

    The tile's state lives in small arrays (struct of arrays) and the inner loop advances every ray
    of the tile by one step: a branch-free body over contiguous data that the compiler vectorises
    (gathers for the eight voxel reads), as ``performance.md`` measures.  Per ray the arithmetic is
    the per-ray loop's: ``t += dist(P(t))``, ``iterations`` times.
    """
    cdef double ou[TILE]
    cdef double ov[TILE]
    cdef double du[TILE]
    cdef double dv[TILE]
    cdef double dw[TILE]
    cdef double tt[TILE]
    cdef double sc[TILE]
    cdef long long off[TILE]
    cdef unsigned char desc[TILE]
    cdef int r, k
    cdef Py_ssize_t i
    cdef Vec3 d
    cdef double u, v, w, t, sl, h
    cdef bint use_p
    cdef double* rp
    for r in range(count):
        i = start + r
        d = unit_view(view[3 * i], view[3 * i + 1], view[3 * i + 2])
        ou[r] = uv0[2 * i]
        ov[r] = uv0[2 * i + 1]
        tt[r] = 0.0
        if d.z < 0.0:
            du[r] = d.x
            dv[r] = d.y
            dw[r] = d.z / depth
            sl = sqrt(d.x * d.x + d.y * d.y) / (-d.z)
            use_p = sl <= max_slope
            off[r] = 0 if use_p else fb_off
            sc[r] = p_scale if use_p else fb_scale
            desc[r] = 1
        else:  # handled after the loop; the lane idles at its entry point
            du[r] = 0.0
            dv[r] = 0.0
            dw[r] = 0.0
            off[r] = fb_off
            sc[r] = 0.0
            desc[r] = 0
    if g.repeat and g.small and path_base == NULL:
        steps_repeat(base, g, ou, ov, du, dv, dw, tt, off, sc, count, iterations)
    else:
        steps_general(base, g, ou, ov, du, dv, dw, tt, off, sc, count, iterations, fb_off, fb_scale, path_base, capacity, start)
    for r in range(count):
        i = start + r
        if desc[r]:
            t = tt[r]
            u = ou[r] + t * du[r]
            v = ov[r] + t * dv[r]
            w = 1.0 + t * dw[r]
            uv_out[2 * i] = <real>u
            uv_out[2 * i + 1] = <real>v
            w_out[i] = <real>w
            t_out[i] = <real>t
            hit_out[i] = 1
            iterations_out[i] = iterations
            height_fetches_out[i] = 0
            map_fetches_out[i] = iterations
            k = iterations
        else:
            h = bilinear_height(hm, ou[r], ov[r])
            u = ou[r]
            v = ov[r]
            w = 1.0
            uv_out[2 * i] = <real>u
            uv_out[2 * i + 1] = <real>v
            w_out[i] = 1.0
            t_out[i] = 0.0
            hit_out[i] = 1 if h >= 1.0 else 0
            iterations_out[i] = 1
            height_fetches_out[i] = 1
            map_fetches_out[i] = 0
            k = 0
        if path_base != NULL:
            if k < capacity:
                rp = path_base + (i * capacity + k) * 3
                rp[0] = u
                rp[1] = v
                rp[2] = w
            path_len[i] = k + 1 if k + 1 < capacity else capacity


def distance_trace(
    const real[:, ::1] uv0,
    const real[:, ::1] view,
    real[:, ::1] uv_out,
    real[::1] w_out,
    real[::1] t_out,
    unsigned char[::1] hit_out,
    int[::1] iterations_out,
    int[::1] height_fetches_out,
    int[::1] map_fetches_out,
    const float[:, ::1] heights,
    bint repeat,
    double depth,
    double texel_scale,
    const mapval[:, :, :, ::1] maps,
    const double[::1] scales,
    double max_slope,
    int iterations,
    bint adaptive,
    double tolerance,
    double[:, :, ::1] path,
    int[::1] path_len,
    int num_threads,
):
    """Trace every ray (see the module docstring); fills the output arrays in place."""
    cdef Py_ssize_t n = uv0.shape[0], i
    cdef HeightMap hm = height_map(heights, repeat)
    if maps.shape[0] < 1 or maps.shape[0] > 2 or scales.shape[0] != maps.shape[0]:
        raise ValueError("distance_trace: maps must be (1 or 2, D, H, W) with one scale each")
    cdef VolumeMap g
    g.D = maps.shape[1]
    g.H = maps.shape[2]
    g.W = maps.shape[3]
    g.repeat = repeat
    cdef long long volume = <long long>g.D * g.H * g.W
    g.small = maps.shape[0] * volume + 4 < 2147483647
    cdef const mapval* base = &maps[0, 0, 0, 0]
    # primary = maps[0], fallback = maps[M - 1] (the same map for donnelly)
    cdef long long fb_off = (maps.shape[0] - 1) * volume
    cdef double p_scale = scales[0], fb_scale = scales[maps.shape[0] - 1]
    cdef bint recording = path is not None
    cdef int capacity = path.shape[1] if recording else 0
    cdef double* path_base = &path[0, 0, 0] if recording else NULL
    cdef double* ray_path
    cdef Vec3 d
    cdef double u0, v0, u, v, w, t, dist, slope, du_dt, dv_dt, dw_dt, h
    cdef int it, mf, hf, recorded
    cdef bint use_primary, here_primary, done
    cdef CellStep cs
    cdef double tol_w = tolerance / (depth * texel_scale)  # tolerance in w units
    cdef double min_advance = 1e-7 / texel_scale
    cdef Py_ssize_t ntiles = (n + TILE - 1) // TILE, tile
    cdef int* path_len_ptr = &path_len[0] if recording and n > 0 else NULL
    if n == 0:
        return
    if not adaptive:
        for tile in prange(ntiles, nogil=True, num_threads=num_threads, schedule="static"):
            fixed_tile(
                &uv0[0, 0], &view[0, 0], &uv_out[0, 0], &w_out[0], &t_out[0], &hit_out[0],
                &iterations_out[0], &height_fetches_out[0], &map_fetches_out[0],
                &hm, base, &g, fb_off, p_scale, fb_scale, max_slope, depth, iterations,
                path_base, capacity, path_len_ptr, tile * TILE,
                TILE if (tile + 1) * TILE <= n else <int>(n - tile * TILE),
            )
        return
    for i in prange(n, nogil=True, num_threads=num_threads, schedule="guided"):
        ray_path = path_base + i * capacity * 3 if recording else NULL
        recorded = 0
        d = unit_view(view[i, 0], view[i, 1], view[i, 2])
        u0 = uv0[i, 0]
        v0 = uv0[i, 1]
        mf = 0
        hf = 0
        if not (d.z < 0.0):
            h = bilinear_height(&hm, u0, v0)
            record_point(ray_path, capacity, &recorded, u0, v0, 1.0)
            uv_out[i, 0] = <real>u0
            uv_out[i, 1] = <real>v0
            w_out[i] = 1.0
            t_out[i] = 0.0
            hit_out[i] = 1 if h >= 1.0 else 0
            iterations_out[i] = 1
            height_fetches_out[i] = 1
            map_fetches_out[i] = 0
            if recording:
                path_len[i] = recorded if recorded < capacity else capacity
            continue
        du_dt = d.x
        dv_dt = d.y
        dw_dt = d.z / depth
        slope = sqrt(d.x * d.x + d.y * d.y) / (-d.z)
        use_primary = slope <= max_slope
        t = 0.0
        it = 0
        done = False
        while it < iterations and not done:
            u = u0 + t * du_dt
            v = v0 + t * dv_dt
            w = 1.0 + t * dw_dt
            record_point(ray_path, capacity, &recorded, u, v, w)
            here_primary = use_primary
            if not repeat and (u < 0.0 or u > 1.0 or v < 0.0 or v > 1.0):
                here_primary = False
            if here_primary:
                dist = trilinear(base, 0, &g, u, v, w) * p_scale
            else:
                dist = trilinear(base, fb_off, &g, u, v, w) * fb_scale
            mf = mf + 1
            it = it + 1
            cs = cell_step(&hm, u, v, w, du_dt, dv_dt, dw_dt)
            hf = hf + 1
            if cs.above <= tol_w:
                done = True
            elif cs.crosses:
                t = t + cs.step
                done = True
                record_point(ray_path, capacity, &recorded, u0 + t * du_dt, v0 + t * dv_dt, 1.0 + t * dw_dt)
            else:
                # Both steps are safe: take the longer.  A ray sitting on a cell edge (to
                # rounding) next to the surface could get two steps below t's resolution and
                # stall: advance at least min_advance (1e-7 texel).
                if cs.step > dist:
                    dist = cs.step
                if dist < min_advance:
                    dist = min_advance
                t = t + dist
        u = u0 + t * du_dt
        v = v0 + t * dv_dt
        w = 1.0 + t * dw_dt
        uv_out[i, 0] = <real>u
        uv_out[i, 1] = <real>v
        w_out[i] = <real>w
        t_out[i] = <real>t
        hit_out[i] = 1
        iterations_out[i] = it
        height_fetches_out[i] = hf
        map_fetches_out[i] = mf
        if recording:
            path_len[i] = recorded if recorded < capacity else capacity
