# cython: language_level=3
"""Inline helpers shared by the ray-marching kernels of ``parallax.methods`` (C only, nogil).

``real`` is the one fused float type of the ray arrays (``RayBuffers``: float32 from ``resolve``,
float64 from ``trace``); every kernel computes in double internally.
"""

from libc.math cimport sqrt, fabs

ctypedef fused real:
    float
    double


cdef struct Vec3:
    double x, y, z


cdef inline Vec3 unit_view(double vx, double vy, double vz) noexcept nogil:
    """(vx, vy, vz) / |(vx, vy, vz)|; the zero vector for a zero or non-finite input (NaN, inf).

    A finite view whose squared norm would under- or overflow (``[1e-200, 0, -1e-200]``,
    ``[1e200, 0, -1e200]``) is first divided by its largest component, so it gives the same
    direction as the unit view.  Every view whose squared norm lies in [1e-280, 1e280] (all of
    float32's, and every ordinary float64 one) takes the unscaled path, bit for bit the
    arithmetic this function always had.  Returned by value so that, assigned inside ``prange``,
    it is private to each thread.
    """
    cdef Vec3 d
    cdef double n2 = vx * vx + vy * vy + vz * vz
    cdef double inv, m
    if not (n2 >= 1e-280 and n2 <= 1e280):  # also NaN: a non-finite component
        m = fabs(vx)
        if fabs(vy) > m:
            m = fabs(vy)
        if fabs(vz) > m:
            m = fabs(vz)
        if m > 0.0 and m <= 1.7976931348623157e308:
            vx = vx / m
            vy = vy / m
            vz = vz / m
            n2 = vx * vx + vy * vy + vz * vz  # in [1, 3] unless a component is NaN
        if not (n2 >= 1.0 and n2 <= 3.0):  # zero, NaN or infinite
            d.x = 0.0
            d.y = 0.0
            d.z = 0.0
            return d
    inv = 1.0 / sqrt(n2)
    d.x = vx * inv
    d.y = vy * inv
    d.z = vz * inv
    return d


cdef inline void record_point(double* path, int capacity, int* k, double u, double v, double w) noexcept nogil:
    """Append (u, v, w) to one ray's path row (``path`` points at ``capacity`` x 3 doubles)."""
    if path != NULL and k[0] < capacity:
        path[3 * k[0]] = u
        path[3 * k[0] + 1] = v
        path[3 * k[0] + 2] = w
    k[0] += 1


cdef inline int check_rays(str kernel, Py_ssize_t n, Py_ssize_t uv0_cols, Py_ssize_t view_rows,
                           Py_ssize_t view_cols, Py_ssize_t uv_rows, Py_ssize_t uv_cols, Py_ssize_t w_rows,
                           Py_ssize_t t_rows, Py_ssize_t hit_rows, Py_ssize_t it_rows, Py_ssize_t hf_rows,
                           Py_ssize_t heights_rows, Py_ssize_t heights_cols, double depth,
                           Py_ssize_t path_rows, Py_ssize_t path_cols, Py_ssize_t path_len_rows) except -1:
    """The checks every kernel wrapper makes before its ``nogil`` loop (the loops index without
    bounds checks): one length for every ray array, (N, 2) uv, (N, 3) views, a non-empty height
    map, a depth the ray slopes ``V.z / depth`` survive, and (``path_rows >= 0``) a recording
    buffer of (N, K, 3) with N path lengths.  Raises ``ValueError`` naming the kernel."""
    if (uv0_cols != 2 or view_cols != 3 or uv_cols != 2 or view_rows != n or uv_rows != n or w_rows != n
            or t_rows != n or hit_rows != n or it_rows != n or hf_rows != n):
        raise ValueError(f"{kernel}: the ray arrays must all hold the same {n} rays, uv (N, 2) and view (N, 3)")
    if heights_rows < 1 or heights_cols < 1 or heights_rows * heights_cols > 2147483647:
        raise ValueError(f"{kernel}: the height map must have 1 to 2^31 - 1 texels, got {heights_cols}x{heights_rows}")
    if not (depth > 0.0 and depth <= 1e300):
        raise ValueError(f"{kernel}: depth must be positive and finite, got {depth!r} (a flat relief runs no kernel)")
    if path_rows >= 0 and (path_rows != n or path_cols != 3 or path_len_rows != n):
        raise ValueError(f"{kernel}: the recording buffers must be (N, K, 3) and (N,) for the {n} rays")
    return 0
