# cython: language_level=3
"""The one sphere-tracing kernel of ``donnelly`` and ``refined``: only the map differs.

Per ray (unit view ``V``, ``V.z < 0``; ``dir = (V.x, V.y, V.z / depth)`` per unit physical length):

``fixed`` (GPU style): exactly ``iterations`` steps ``t += dist(P(t))``, no early exit, no height
fetch; the answer is ``P(t)`` after the last step.

``adaptive``: each iteration reads the map at ``P(t)`` (one trilinear fetch) and the four texels of
the height-map cell under ``P(t)`` (one bilinear fetch, ``_sampling.texel``).  It stops when the
ray's height above the surface, ``(w - h(u, v)) * depth * texel_scale`` texels, is at most
``tolerance`` — a rule that does not depend on the map.  Otherwise, if the ray crosses the bilinear
patch of that cell, it goes exactly to the crossing and stops (the ray is free up to here, so that
crossing is its first hit); if not, it advances by the larger of two safe steps: the map's distance
or the exact step to where the ray leaves the cell.  The second step is what
makes a safe map converge: near the surface a safe map's values shrink to zero (its margin), and a
pure sphere tracer would stall short of the tolerance; the exact in-cell step cannot pass the
surface, so both maps stay safe and converge, through the same code.  An exact crossing ends the
ray on the surface.

Map choice: ``primary`` when the ray's slope ``|V.xy| / -V.z`` is at most ``max_slope`` (the
refined map's ``Omega``), else ``fallback`` (the Euclidean map); with ``clamp`` addressing a point
outside the tile ``[0, 1]^2`` reads ``fallback`` too.  ``donnelly`` passes its one map as both.
Maps are read trilinearly, repeat-wrapped in ``u``, ``v`` for ``repeat`` (clamped for ``clamp``)
and clamped in ``w``; a stored value times its ``scale`` is a distance in texture units.
"""

from libc.math cimport floor, ceil, sqrt, fabs, INFINITY
from cython.parallel cimport prange

from parallax._sampling cimport HeightMap, texel, bilinear_height
from parallax.methods._ray_common cimport real, Vec3, unit_view, record_point

ctypedef fused mapval:
    unsigned char
    float


cdef struct VolumeMap:
    int W, H, D
    bint repeat
    double scale


cdef inline double trilinear(const mapval* m, const VolumeMap* g, double u, double v, double w) noexcept nogil:
    """Trilinear read of the map at (u, v, w), times its scale (texture units)."""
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
    cdef long long a = k0 * plane, b = k1 * plane
    cdef long long r0 = j0 * W, r1 = j1 * W
    cdef double c00 = m[a + r0 + i0] * (1.0 - fx) + m[a + r0 + i1] * fx
    cdef double c10 = m[a + r1 + i0] * (1.0 - fx) + m[a + r1 + i1] * fx
    cdef double c01 = m[b + r0 + i0] * (1.0 - fx) + m[b + r0 + i1] * fx
    cdef double c11 = m[b + r1 + i0] * (1.0 - fx) + m[b + r1 + i1] * fx
    cdef double c0 = c00 * (1.0 - fy) + c10 * fy
    cdef double c1 = c01 * (1.0 - fy) + c11 * fy
    return (c0 * (1.0 - fz) + c1 * fz) * g.scale


cdef struct CellStep:
    double above    # w - h at the current point (relief units, w scale)
    double step     # exact safe advance (t units): to the first crossing, or out of the cell
    bint crosses    # True: ``step`` ends on the surface


cdef inline CellStep cell_step(
    const HeightMap* hm, double u, double v, double w, double du_dt, double dv_dt, double dw_dt
) noexcept nogil:
    """Height above the bilinear surface at (u, v, w) and the exact in-cell step along the ray.

    The cell is the texel-centre patch the ray is in, chosen by the direction's sign on a boundary
    so that the step is never zero.  One bilinear fetch (four texels through ``_sampling.texel``).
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
    cdef double h00 = texel(hm, i0, j0)
    cdef double h10 = texel(hm, i0 + 1, j0)
    cdef double h01 = texel(hm, i0, j0 + 1)
    cdef double h11 = texel(hm, i0 + 1, j0 + 1)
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
    const mapval[:, :, ::1] primary,
    double primary_scale,
    const mapval[:, :, ::1] fallback,
    double fallback_scale,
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
    cdef HeightMap hm
    hm.texels = &heights[0, 0]
    hm.width = heights.shape[1]
    hm.height = heights.shape[0]
    hm.repeat = repeat
    cdef VolumeMap gp, gf
    gp.D = primary.shape[0]
    gp.H = primary.shape[1]
    gp.W = primary.shape[2]
    gp.repeat = repeat
    gp.scale = primary_scale
    gf.D = fallback.shape[0]
    gf.H = fallback.shape[1]
    gf.W = fallback.shape[2]
    gf.repeat = repeat
    gf.scale = fallback_scale
    cdef const mapval* pm = &primary[0, 0, 0]
    cdef const mapval* fm = &fallback[0, 0, 0]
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
                dist = trilinear(pm, &gp, u, v, w)
            else:
                dist = trilinear(fm, &gf, u, v, w)
            mf = mf + 1
            it = it + 1
            if adaptive:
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
            else:
                t = t + dist
        u = u0 + t * du_dt
        v = v0 + t * dv_dt
        w = 1.0 + t * dw_dt
        if not adaptive:
            record_point(ray_path, capacity, &recorded, u, v, w)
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
