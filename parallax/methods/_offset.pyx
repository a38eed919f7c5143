# cython: language_level=3
"""Kernel of the ``offset`` method (offset-limited parallax): one height fetch per ray.

See ``parallax/methods/offset.py`` for the formulas; this file only evaluates them.
"""

from cython.parallel cimport prange

from parallax._sampling cimport HeightMap
from parallax.methods._ray_common cimport (real, Reals, RayView, KernelRays, kernel_rays, Vec3, unit_view,
                                           plain_unit_view, record_point)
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
        d = plain_unit_view(view[3 * i], view[3 * i + 1], view[3 * i + 2])  # (this loop vectorises)
        dx[r] = d.x
        dy[r] = d.y
        dz[r] = d.z
    sample_tile(count, u0, v0, h0, m.texels, m.width, m.height, m.repeat)
    for r in range(count):
        i = start + r
        if dz[r] != dz[r]:  # marked by plain_unit_view: a tiny, huge or non-finite view
            d = unit_view(view[3 * i], view[3 * i + 1], view[3 * i + 2])
            dx[r] = d.x
            dy[r] = d.y
            dz[r] = d.z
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


cdef void offset_rays(const RayView* v, const Reals* x, bint limit, double reference) noexcept:
    """Every ray of ``v``, in blocks of ``BLOCK``, on ``v.num_threads`` threads."""
    cdef Py_ssize_t b, n = v.n, blocks = (v.n + BLOCK - 1) // BLOCK
    for b in prange(blocks, nogil=True, num_threads=v.num_threads, schedule="static"):
        offset_block(x.uv0, x.view, x.uv, x.w, x.t, v.hit, v.iterations, v.height_fetches, &v.hm, v.depth, limit,
                     reference, v.path, v.capacity, v.path_len, b * BLOCK,
                     <int>(BLOCK if n - b * BLOCK > BLOCK else n - b * BLOCK))


def offset_kernel(rays, heightfield, *, bint limit, bint scale_bias, int num_threads):
    """Offset parallax for every ray of ``rays`` (a ``RayBuffers``; the entry contract:
    ``_ray_common.pxd``), in blocks of 256 (the entry heights of a block are one call of the
    vectorised block sampler).  ``limit``, ``scale_bias``: ``offset.py``'s parameters."""
    cdef KernelRays k = kernel_rays("offset_kernel", rays, heightfield, num_threads)
    cdef double reference = 0.5 if scale_bias else 1.0
    if k.view.f64:
        offset_rays(&k.view, &k.view.r64, limit, reference)
    else:
        offset_rays(&k.view, &k.view.r32, limit, reference)
