# cython: language_level=3
"""Kernel of the ``offset`` method (offset-limited parallax): one height fetch per ray.

See ``parallax/methods/offset.py`` for the formulas; this file only evaluates them.
"""

from cython.parallel cimport prange

from parallax._sampling cimport HeightMap, bilinear_height, height_map
from parallax.methods._ray_common cimport real, Vec3, unit_view, record_point

#: Smallest -V.z the classic (``limit = False``) formula divides by: 1e-3, i.e. a view 89.94 deg
#: from the normal.  The shift then stays below 1000 x depth texture units (finite) at any angle.
cdef double MIN_COS = 1e-3


def offset_kernel(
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
    bint limit,
    bint scale_bias,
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
    cdef double reference = 0.5 if scale_bias else 1.0
    cdef double u0, v0, h0, k, t
    cdef Vec3 d
    cdef bint descends
    cdef int recorded
    cdef double* ray_path
    for i in prange(n, nogil=True, num_threads=num_threads, schedule="static"):
        u0 = uv0[i, 0]
        v0 = uv0[i, 1]
        d = unit_view(view[i, 0], view[i, 1], view[i, 2])
        descends = d.z < 0.0
        h0 = bilinear_height(&m, u0, v0)
        recorded = 0
        ray_path = NULL
        if path_base != NULL:
            ray_path = path_base + i * capacity * 3
        record_point(ray_path, capacity, &recorded, u0, v0, 1.0)
        iterations[i] = 1
        height_fetches[i] = 1
        if not descends:
            # Convention: a ray that never descends hits at t = 0 iff the entry point is solid.
            uv_out[i, 0] = <real>u0
            uv_out[i, 1] = <real>v0
            w_out[i] = 1.0
            t_out[i] = 0.0
            hit[i] = 1 if h0 >= 1.0 else 0
        else:
            # t: the ray parameter whose uv is the offset point, uv1 = uv0 + t * V.xy.
            t = (reference - h0) * depth
            if not limit:
                k = -d.z
                if k < MIN_COS:
                    k = MIN_COS
                t = t / k
            uv_out[i, 0] = <real>(u0 + t * d.x)
            uv_out[i, 1] = <real>(v0 + t * d.y)
            w_out[i] = <real>h0
            t_out[i] = <real>t
            hit[i] = 1
            record_point(ray_path, capacity, &recorded, u0 + t * d.x, v0 + t * d.y, h0)
        if path_base != NULL:
            path_len[i] = recorded if recorded < capacity else capacity
