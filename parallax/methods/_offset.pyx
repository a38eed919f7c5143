# cython: language_level=3
"""Kernel of the ``offset`` method (offset-limited parallax): one height fetch per ray.

See ``parallax/methods/offset.py`` for the formulas; this file only evaluates them.
"""

from cython.parallel cimport prange

from parallax._sampling cimport HeightMap, height_map
from parallax.methods._ray_common cimport real, Vec3, unit_view, record_point, check_rays
from parallax.methods._tile_sampling cimport sample_tile

#: Smallest -V.z the classic (``limit = False``) formula divides by: 1e-3, i.e. a view 89.94 deg
#: from the normal.  The shift then stays below 1000 x depth texture units (finite) at any angle.
cdef double MIN_COS = 1e-3


DEF BLOCK = 256


cdef void offset_block(
    const real* uv0, const real* view, real* uv_out, real* w_out, real* t_out, unsigned char* hit,
    int* iterations, int* height_fetches, const HeightMap* m, double depth, bint limit, double reference,
    double* path_base, int capacity, int* path_len, Py_ssize_t start, int count,
) noexcept nogil:
    """Rays ``start .. start + count - 1`` (count <= BLOCK): their entry heights in one call of the
    block sampler, then the offsets; per ray the arithmetic of the one-ray formulas."""
    cdef double u0[BLOCK]
    cdef double v0[BLOCK]
    cdef double h0[BLOCK]
    cdef double dx[BLOCK]
    cdef double dy[BLOCK]
    cdef double dz[BLOCK]
    cdef int r, recorded
    cdef Py_ssize_t i
    cdef Vec3 d
    cdef double k, t
    cdef double* ray_path
    for r in range(count):
        i = start + r
        u0[r] = uv0[2 * i]
        v0[r] = uv0[2 * i + 1]
        d = unit_view(view[3 * i], view[3 * i + 1], view[3 * i + 2])
        dx[r] = d.x
        dy[r] = d.y
        dz[r] = d.z
    sample_tile(count, u0, v0, h0, m.texels, m.width, m.height, m.repeat)
    for r in range(count):
        i = start + r
        iterations[i] = 1
        height_fetches[i] = 1
        recorded = 0
        ray_path = path_base + i * capacity * 3 if path_base != NULL else NULL
        record_point(ray_path, capacity, &recorded, u0[r], v0[r], 1.0)
        if not dz[r] < 0.0:
            # Convention: a ray that never descends hits at t = 0 iff the entry point is solid.
            uv_out[2 * i] = <real>u0[r]
            uv_out[2 * i + 1] = <real>v0[r]
            w_out[i] = 1.0
            t_out[i] = 0.0
            hit[i] = 1 if h0[r] >= 1.0 else 0
        else:
            # t: the ray parameter whose uv is the offset point, uv1 = uv0 + t * V.xy.
            t = (reference - h0[r]) * depth
            if not limit:
                k = -dz[r]
                if k < MIN_COS:
                    k = MIN_COS
                t = t / k
            uv_out[2 * i] = <real>(u0[r] + t * dx[r])
            uv_out[2 * i + 1] = <real>(v0[r] + t * dy[r])
            w_out[i] = <real>h0[r]
            t_out[i] = <real>t
            hit[i] = 1
            record_point(ray_path, capacity, &recorded, u0[r] + t * dx[r], v0[r] + t * dy[r], h0[r])
        if path_base != NULL:
            path_len[i] = recorded if recorded < capacity else capacity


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
    """Offset parallax for every ray, in blocks of 256 (the entry heights of a block are one call
    of the vectorised block sampler)."""
    cdef Py_ssize_t n = uv0.shape[0]
    cdef Py_ssize_t b, blocks = (n + BLOCK - 1) // BLOCK
    check_rays("offset_kernel", n, uv0.shape[1], view.shape[0], view.shape[1], uv_out.shape[0], uv_out.shape[1],
               w_out.shape[0], t_out.shape[0], hit.shape[0], iterations.shape[0], height_fetches.shape[0],
               heights.shape[0], heights.shape[1], depth, path.shape[0] if path is not None else -1,
               path.shape[2] if path is not None else -1, path_len.shape[0] if path_len is not None else -1)
    cdef HeightMap m = height_map(heights, repeat)
    cdef int capacity = 0
    cdef double* path_base = NULL
    if path is not None and n > 0:
        capacity = <int>path.shape[1]
        path_base = &path[0, 0, 0]
    if n == 0:
        return
    cdef double reference = 0.5 if scale_bias else 1.0
    for b in prange(blocks, nogil=True, num_threads=num_threads, schedule="static"):
        offset_block(&uv0[0, 0], &view[0, 0], &uv_out[0, 0], &w_out[0], &t_out[0], &hit[0], &iterations[0],
                     &height_fetches[0], &m, depth, limit, reference, path_base, capacity,
                     &path_len[0] if path_base != NULL else NULL, b * BLOCK,
                     <int>(BLOCK if n - b * BLOCK > BLOCK else n - b * BLOCK))
