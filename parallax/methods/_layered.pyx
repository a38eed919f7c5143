# cython: language_level=3
"""Kernel of the ``layered`` method (steep parallax / POM / relief mapping).

See ``parallax/methods/layered.py`` for the algorithm and the cost model; this file evaluates it.
"""

from libc.math cimport floor, fabs
from cython.parallel cimport prange

from parallax._sampling cimport HeightMap, bilinear_height, height_map
from parallax.methods._ray_common cimport real, Vec3, unit_view, record_point

# Refinement modes (the order of ``layered.REFINE_MODES``).
cdef enum:
    REFINE_NONE = 0
    REFINE_LINEAR = 1
    REFINE_BINARY = 2


cdef struct RayResult:
    double u, v, w, t
    int hit, iterations, fetches, recorded


cdef inline int layer_count(double abs_vz, int min_layers, int max_layers) noexcept nogil:
    """round(lerp(max_layers, min_layers, |V.z|)), clamped to [min_layers, max_layers]."""
    cdef int n = <int>floor(max_layers + (min_layers - max_layers) * abs_vz + 0.5)
    if n < min_layers:
        n = min_layers
    if n > max_layers:
        n = max_layers
    return n


cdef inline RayResult trace_one(
    const HeightMap* m, double u0, double v0, double vx, double vy, double vz, double depth,
    int min_layers, int max_layers, int refine, int binary_steps, double* ray_path, int capacity,
) noexcept nogil:
    """One ray (``ray_path``: its path row, or NULL)."""
    cdef RayResult r
    cdef Vec3 d = unit_view(vx, vy, vz)
    cdef double h, w, t, s, prev_w, prev_h, da, db, a, b, mid, hm
    cdef int n, k, step, fetches = 0, iterations = 0, recorded = 0
    cdef bint descends = d.z < 0.0
    if not descends:
        h = bilinear_height(m, u0, v0)
        record_point(ray_path, capacity, &recorded, u0, v0, 1.0)
        r.u = u0
        r.v = v0
        r.w = 1.0
        r.t = 0.0
        r.hit = 1 if h >= 1.0 else 0
        r.iterations = 1
        r.fetches = 1
        r.recorded = recorded
        return r
    n = layer_count(fabs(d.z), min_layers, max_layers)
    # t per unit of descent (1 - w): the ray reaches height w at t = (1 - w) * s.
    s = depth / (-d.z)
    prev_w = 1.0
    prev_h = 0.0
    w = 1.0
    h = 0.0
    for k in range(n + 1):
        w = <double>(n - k) / n
        t = (1.0 - w) * s
        h = bilinear_height(m, u0 + d.x * t, v0 + d.y * t)
        fetches += 1
        iterations += 1
        record_point(ray_path, capacity, &recorded, u0 + d.x * t, v0 + d.y * t, w)
        if w <= h:
            break
        prev_w = w
        prev_h = h
    # k = n has w = 0 <= h: the march always stops inside the solid.
    if iterations > 1 and refine == REFINE_LINEAR:
        # POM: where the segment between the last two samples crosses the surface, with the
        # surface taken as linear between them (their differences w - h have opposite signs).
        da = prev_w - prev_h
        db = w - h
        w = prev_w + (w - prev_w) * (da / (da - db))
        iterations += 1
        t = (1.0 - w) * s
        record_point(ray_path, capacity, &recorded, u0 + d.x * t, v0 + d.y * t, w)
    elif iterations > 1 and refine == REFINE_BINARY:
        # Relief mapping: bisect [b, a] (a above the surface, b in the solid); return b.
        a = prev_w
        b = w
        for step in range(binary_steps):
            mid = 0.5 * (a + b)
            t = (1.0 - mid) * s
            hm = bilinear_height(m, u0 + d.x * t, v0 + d.y * t)
            fetches += 1
            iterations += 1
            record_point(ray_path, capacity, &recorded, u0 + d.x * t, v0 + d.y * t, mid)
            if mid <= hm:
                b = mid
            else:
                a = mid
        w = b
        t = (1.0 - w) * s
        record_point(ray_path, capacity, &recorded, u0 + d.x * t, v0 + d.y * t, w)
    t = (1.0 - w) * s
    r.u = u0 + d.x * t
    r.v = v0 + d.y * t
    r.w = w
    r.t = t
    r.hit = 1
    r.iterations = iterations
    r.fetches = fetches
    r.recorded = recorded
    return r


def layered_kernel(
    const real[:, ::1] uv0,
    const real[:, ::1] view,
    real[:, ::1] uv_out,
    real[::1] w_out,
    real[::1] t_out,
    unsigned char[::1] hit,
    int[::1] iterations,
    int[::1] height_fetches,
    const float[:, ::1] heights,
    bint repeat,
    double depth,
    int min_layers,
    int max_layers,
    int refine,
    int binary_steps,
    double[:, :, ::1] path,
    int[::1] path_len,
    int num_threads,
):
    cdef Py_ssize_t n = uv0.shape[0]
    cdef Py_ssize_t i
    cdef HeightMap m = height_map(heights, repeat)
    cdef int capacity = 0
    cdef double* path_base = NULL
    if path is not None and n > 0:
        capacity = <int>path.shape[1]
        path_base = &path[0, 0, 0]
    cdef RayResult r
    cdef double* ray_path
    for i in prange(n, nogil=True, num_threads=num_threads, schedule="guided"):
        ray_path = NULL
        if path_base != NULL:
            ray_path = path_base + i * capacity * 3
        r = trace_one(&m, uv0[i, 0], uv0[i, 1], view[i, 0], view[i, 1], view[i, 2], depth,
                      min_layers, max_layers, refine, binary_steps, ray_path, capacity)
        uv_out[i, 0] = <real>r.u
        uv_out[i, 1] = <real>r.v
        w_out[i] = <real>r.w
        t_out[i] = <real>r.t
        hit[i] = <unsigned char>r.hit
        iterations[i] = r.iterations
        height_fetches[i] = r.fetches
        if path_base != NULL:
            path_len[i] = r.recorded if r.recorded < capacity else capacity
