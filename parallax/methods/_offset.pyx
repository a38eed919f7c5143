# cython: language_level=3
"""Kernel of the ``offset`` method (offset-limited parallax): one height fetch per ray.

See ``parallax/methods/offset.py`` for the formulas; this file only evaluates them.
"""

from cython.parallel cimport prange

from parallax._sampling cimport HeightMap
from parallax.methods._ray_common cimport (real, Reals, RayView, KernelRays, kernel_rays, leave_unread, Vec3,
                                           unit_view, plain_unit_view, record_point)
from parallax.methods._tile_sampling cimport sample_tile

#: Smallest -V.z the classic (``limit = False``) formula divides by: 1e-3, i.e. a view 89.94 deg
#: from the normal.  The shift then stays below 1000 x depth texture units (finite) at any angle.
cdef double MIN_COS = 1e-3


DEF BLOCK = 256


cdef void offset_block(
    const real* uv0, const real* view, real* uv_out, real* w_out, real* t_out, unsigned char* hit,
    int* iterations, int* height_fetches, const HeightMap* m, double depth, bint limit, double reference,
    double* path_base, int capacity, int* path_len, bint store_w, bint store_t, bint store_hit, bint store_counts,
    Py_ssize_t start, int count,
) noexcept nogil:
    """Rays ``start .. start + count - 1`` (count <= BLOCK): their entry heights in one call of the
    block sampler, then the offsets; per ray the arithmetic of the one-ray formulas.

    The answers are computed without branches (a ray that does not descend selects its fixed
    answer), in loops of their own, so that gcc vectorises them; recording, which only notebooks
    ask for, has its own loop after them.  ``t`` and the counts are stored only when
    ``store_t`` / ``store_counts``, ``w`` and ``hit`` only when ``store_w`` / ``store_hit``
    (``RayBuffers.unread``: a frame reads neither ``t`` nor the counts, an unlit frame without
    silhouette, depth offset or self-shadow neither ``w`` nor ``hit``).
    """
    cdef double u0[BLOCK]
    cdef double v0[BLOCK]
    cdef double h0[BLOCK]
    cdef double dx[BLOCK]
    cdef double dy[BLOCK]
    cdef double dz[BLOCK]
    cdef double tt[BLOCK]
    cdef double solid[BLOCK]  # 1.0 where the ray hits (a double flag: see the hit loop)
    cdef int r, recorded
    cdef Py_ssize_t i
    cdef Vec3 d
    cdef double k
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
        if dz[r] != dz[r]:  # marked by plain_unit_view: a tiny, huge or non-finite view
            i = start + r
            d = unit_view(view[3 * i], view[3 * i + 1], view[3 * i + 2])
            dx[r] = d.x
            dy[r] = d.y
            dz[r] = d.z
    # t: the ray parameter whose uv is the offset point, uv1 = uv0 + t * V.xy.  A ray that never
    # descends (the convention) stays at its entry with w = 1, t = 0, and hits iff it is solid
    # there: selected, not added (uv0 + 0 * V.xy would turn a -0.0 into +0.0).
    if limit:
        for r in range(count):
            tt[r] = (reference - h0[r]) * depth if dz[r] < 0.0 else 0.0
    else:
        for r in range(count):
            k = -dz[r]
            k = k if k > MIN_COS else MIN_COS
            tt[r] = (reference - h0[r]) * depth / k if dz[r] < 0.0 else 0.0
    for r in range(count):
        i = start + r
        uv_out[2 * i] = <real>(u0[r] + tt[r] * dx[r] if dz[r] < 0.0 else u0[r])
        uv_out[2 * i + 1] = <real>(v0[r] + tt[r] * dy[r] if dz[r] < 0.0 else v0[r])
    if store_w:
        for r in range(count):
            w_out[start + r] = <real>(h0[r] if dz[r] < 0.0 else 1.0)
    if store_t:
        for r in range(count):
            t_out[start + r] = <real>tt[r]
    # The byte and int stores in loops of their own: gcc vectorises no loop that mixes a double
    # compare's mask with char stores.
    if store_hit:
        for r in range(count):
            solid[r] = 1.0 if (dz[r] < 0.0) | (h0[r] >= 1.0) else 0.0
        for r in range(count):
            hit[start + r] = <unsigned char>(solid[r] > 0.5)
    if store_counts:
        for r in range(count):
            iterations[start + r] = 1
            height_fetches[start + r] = 1
    if path_base != NULL:
        for r in range(count):
            i = start + r
            recorded = 0
            ray_path = path_base + i * capacity * 3
            record_point(ray_path, capacity, &recorded, u0[r], v0[r], 1.0)
            if dz[r] < 0.0:
                record_point(ray_path, capacity, &recorded, u0[r] + tt[r] * dx[r], v0[r] + tt[r] * dy[r], h0[r])
            path_len[i] = recorded if recorded < capacity else capacity


cdef void offset_rays(const RayView* v, const Reals* x, bint limit, double reference, bint store_w, bint store_t,
                      bint store_hit, bint store_counts) noexcept:
    """Every ray of ``v``, in blocks of ``BLOCK``, on ``v.num_threads`` threads."""
    cdef Py_ssize_t b, n = v.n, blocks = (v.n + BLOCK - 1) // BLOCK
    for b in prange(blocks, nogil=True, num_threads=v.num_threads, schedule="static"):
        offset_block(x.uv0, x.view, x.uv, x.w, x.t, v.hit, v.iterations, v.height_fetches, &v.hm, v.depth, limit,
                     reference, v.path, v.capacity, v.path_len, store_w, store_t, store_hit, store_counts, b * BLOCK,
                     <int>(BLOCK if n - b * BLOCK > BLOCK else n - b * BLOCK))


def offset_kernel(rays, heightfield, *, bint limit, bint scale_bias, int num_threads):
    """Offset parallax for every ray of ``rays`` (a ``RayBuffers``; the entry contract:
    ``_ray_common.pxd``), in blocks of 256 (the entry heights of a block are one call of the
    vectorised block sampler).  ``limit``, ``scale_bias``: ``offset.py``'s parameters.  Outputs
    named in ``rays.unread`` (``t``, the counts, ``w``, ``hit``: ``leave_unread``) are left unwritten."""
    cdef KernelRays k = kernel_rays("offset_kernel", rays, heightfield, num_threads)
    cdef double reference = 0.5 if scale_bias else 1.0
    leave_unread(k, rays, answers=True)  # the one reading of rays.unread; the flags say what it left
    cdef bint store_w = (k.view.r64.w != NULL) if k.view.f64 else (k.view.r32.w != NULL)
    cdef bint store_t = (k.view.r64.t != NULL) if k.view.f64 else (k.view.r32.t != NULL)
    cdef bint store_hit = k.view.hit != NULL
    cdef bint store_counts = k.view.iterations != NULL
    if k.view.f64:
        offset_rays(&k.view, &k.view.r64, limit, reference, store_w, store_t, store_hit, store_counts)
    else:
        offset_rays(&k.view, &k.view.r32, limit, reference, store_w, store_t, store_hit, store_counts)
