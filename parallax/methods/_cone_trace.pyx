# cython: language_level=3
"""Kernel of ``cone`` and ``relaxed_cone``: cone stepping through a cone map
(``parallax/bakers/cone_step.py``), in tiles of rays advanced step by step.

See ``parallax/methods/cone.py`` and ``relaxed_cone.py`` for the algorithms and the cost models.
One step, per ray at ``(p, w)``: read the surface height ``h(p)`` (bilinear, the tile sampler) and
the region's ratio ``c`` (nearest; Dummer's textbook map: bilinear), and go to the edge of the cone
of ratio ``c`` with apex ``(p, h(p))``: ``t += c' (w - h) / (|V.xy| + c' beta)``, with ``c' = c / T``
in texture units per unit of ``w`` and ``beta = -V.z / depth`` the ray's descent in ``w`` per unit
``t``.  A ray at or below the surface does not move.

Two shapes.  ``cone`` (modes 0 and 2): tiles of ``TILE`` rays, every cone step on the whole tile,
then the finish on a packed list of the rays still finishing (``_cone_finish.h``: the distance
tracer's exact in-cell step, ``_cell_step.h``).  ``relaxed_cone`` (mode 1): a task of ``CHUNK`` rays starts them all in
one packed pool (struct-of-arrays, ``_cone_relaxed.h`` for the start, the step and the bisection: C
loops that gcc vectorises, which it does not inside Cython); the rays that reach the solid leave it in
batches, so a pass runs on rays that still step and a ray costs its own steps, not the budget.  No
ray's arithmetic depends on another's: the outputs are the same for any thread count.  Measured
(2026-12-16, bench view, 709k float32 rays, 2 threads, kernel alone, load average 5-7.5, so only
ratios to ``layered``-32 in the same run mean anything): at 24 steps and 1 bisection the pool took
the time from 2.6-2.85x ``layered``'s to 1.6x, the padding of the pool's arrays (below) to
1.2-1.3x; at the defaults (24 steps, no bisection) the single-read repeat step brought it to
0.95-1.15x (``benchmarks/test_cone_bench.py``: 1.11x at load 7.5).
"""

from libc.math cimport floor, sqrt, fabs, INFINITY
from cython.parallel cimport prange

from parallax._sampling cimport HeightMap
from parallax.methods._ray_common cimport (real, Reals, RayView, KernelRays, kernel_rays, leave_unread, Vec3,
                                           unit_view, record_point, answer_hit, answer_level_ray)
from parallax.methods._tile_sampling cimport sample_tile

# Modes (the map's construction).
cdef enum:
    MODE_CONSERVATIVE = 0
    MODE_RELAXED = 1
    MODE_DUMMER = 2

DEF TILE = 256

#: Least -V.z a ray's descent is computed from (as the layered march's): no real view comes near it.
cdef double MIN_DESCENT = 1e-290

cdef extern from "parallax/methods/_cone_finish.h" nogil:
    ctypedef struct parallax_cone_finish_ctx:
        const float* texels
        int tw, th, repeat
        double tol_w, min_advance
    void finish_pass "parallax_cone_finish_pass"(
        const parallax_cone_finish_ctx* c, int n, const double* ou, const double* ov, const double* du,
        const double* dv, const double* dw, double* t, const double* dist_in, double* done)

cdef extern from *:
    ctypedef double* dbl_r "double * __restrict__"

cdef extern from "parallax/methods/_cone_relaxed.h" nogil:
    ctypedef struct parallax_relaxed_ctx:
        const float* texels
        int tw, th, repeat
        const float* ratios
        int rw, scale
        double inv_T, least_w
    void relaxed_pass "parallax_relaxed_pass"(
        const parallax_relaxed_ctx* c, int n, const double* ou, const double* ov, const double* dx,
        const double* dy, const double* dw, const double* ha, const double* iax, const double* iay,
        const double* idw, double* t, double* lo, double* a_lo, double* a_hi, double* solid, double* steps)
    void relaxed_bisect "parallax_relaxed_bisect"(
        const parallax_relaxed_ctx* c, int n, const double* ou, const double* ov, const double* dx,
        const double* dy, const double* dw, double* lo, double* hi, double* a_lo, double* a_hi)
    void relaxed_start "parallax_relaxed_start"(
        double x, double y, double z, int W, int H, double depth, double min_descent, double* dx, double* dy,
        double* dw, double* ha, double* iax, double* iay, double* idw, double* desc)
    void relaxed_setup_f32 "parallax_relaxed_setup_f32"(
        int count, const float* uv0, const float* view, int W, int H, double depth, double min_descent, double* ou,
        double* ov, double* dx, double* dy, double* dw, double* ha, double* iax, double* iay, double* idw,
        double* fast, double* desc)
    void relaxed_setup_f64 "parallax_relaxed_setup_f64"(
        int count, const double* uv0, const double* view, int W, int H, double depth, double min_descent,
        double* ou, double* ov, double* dx, double* dy, double* dw, double* ha, double* iax, double* iay,
        double* idw, double* fast, double* desc)

#: Rays of one relaxed task: its pool starts with them all and shrinks as rays reach the solid (256,
#: 512 and 1024 measured the same; 512 keeps the two pools at 130 KiB of stack).
DEF CHUNK = 512


cdef struct ConeMap:
    const float* ratios     # (rh, rw) nearest regions, or (H, W) texel-centre ratios (Dummer)
    int rw, rh
    int scale               # cells per region side
    double inv_T            # 1 / T: stored ratios (texels per unit w) to texture units per unit w
    int mode


cdef inline double region_ratio(const ConeMap* cm, int W, int H, bint repeat, double u, double v) noexcept nogil:
    """The ratio of the region holding (u, v), nearest: the region of the bilinear cell (texel-centre
    cell ``floor(u W - 0.5)``, wrapped, or clamped to -1 .. W - 1 and shifted by one for ``clamp``)."""
    cdef double x, y
    cdef int i, j
    if repeat:
        u = u - floor(u)
        v = v - floor(v)
        x = u * W - 0.5
        y = v * H - 0.5
        i = <int>floor(x)
        j = <int>floor(y)
        i = W - 1 if i < 0 else i   # -1 (and a NaN's INT_MIN) -> the wrapped last cell
        j = H - 1 if j < 0 else j
        i = W - 1 if i > W - 1 else i
        j = H - 1 if j > H - 1 else j
    else:
        u = u if u >= -1.0 else -1.0  # NaN fails the compare
        u = u if u <= 2.0 else 2.0
        v = v if v >= -1.0 else -1.0
        v = v if v <= 2.0 else 2.0
        x = u * W - 0.5
        y = v * H - 0.5
        i = <int>floor(x)
        j = <int>floor(y)
        i = -1 if i < -1 else (W - 1 if i > W - 1 else i)
        j = -1 if j < -1 else (H - 1 if j > H - 1 else j)
        i = i + 1
        j = j + 1
    if cm.scale > 1:
        i = i // cm.scale
        j = j // cm.scale
    return cm.ratios[<Py_ssize_t>j * cm.rw + i]


cdef inline void cone_steps(int count, dbl_r tt, dbl_r ou, dbl_r ov, dbl_r dx, dbl_r dy, dbl_r dw, dbl_r ha,
                            dbl_r su, dbl_r sv, dbl_r sw, dbl_r sh, dbl_r sc, dbl_r step, const ConeMap* cm,
                            const HeightMap* hm) noexcept nogil:
    """The cone step of every ray of a tile at its current ``tt``: the point into ``su, sv, sw``, the
    surface there into ``sh``, the ratio into ``sc`` and the step (0 at or below the surface) into
    ``step``."""
    cdef int r
    cdef double t, above, c
    for r in range(count):
        t = tt[r]
        su[r] = ou[r] + dx[r] * t
        sv[r] = ov[r] + dy[r] * t
        sw[r] = 1.0 + dw[r] * t
    sample_tile(count, su, sv, sh, hm.texels, hm.width, hm.height, hm.repeat)
    if cm.mode == MODE_DUMMER:
        sample_tile(count, su, sv, sc, cm.ratios, cm.rw, cm.rh, hm.repeat)
    else:
        for r in range(count):
            sc[r] = region_ratio(cm, hm.width, hm.height, hm.repeat, su[r], sv[r])
    for r in range(count):
        above = sw[r] - sh[r]
        c = sc[r] * cm.inv_T
        step[r] = c * above / (ha[r] - c * dw[r]) if above > 0.0 else 0.0


cdef void cone_tile(
    const real* uv0, const real* view, real* uv_out, real* w_out, real* t_out, unsigned char* hit_out,
    int* iterations_out, int* height_out, int* map_out, const HeightMap* hm, const ConeMap* cm, double depth,
    int iterations, int finish, double tol_w, double min_advance, double* path_base, int capacity, int* path_len,
    Py_ssize_t start, int count,
) noexcept nogil:
    """``cone``'s rays ``start .. start + count - 1`` (count <= TILE), step-major over struct-of-arrays
    state."""
    cdef double ou[TILE]
    cdef double ov[TILE]
    cdef double dx[TILE]
    cdef double dy[TILE]
    cdef double dw[TILE]    # w per unit t (negative for a descending ray)
    cdef double ha[TILE]    # |V.xy|, texture units per unit t
    cdef double tt[TILE]    # the ray's parameter
    cdef double su[TILE]
    cdef double sv[TILE]
    cdef double sw[TILE]
    cdef double sh[TILE]
    cdef double sc[TILE]
    cdef double step[TILE]
    cdef double active[TILE]  # 1.0: the ray descends and steps (flags as doubles, as in _layered.pyx)
    cdef double desc[TILE]    # the ray descends
    cdef int its[TILE]
    cdef int hf[TILE]
    cdef int mf[TILE]
    cdef int recorded[TILE]
    # finish pool (packed rays still finishing)
    cdef double pou[TILE]
    cdef double pov[TILE]
    cdef double pdx[TILE]
    cdef double pdy[TILE]
    cdef double pdw[TILE]
    cdef double pha[TILE]
    cdef double pt[TILE]
    cdef double pdist[TILE]
    cdef double pdone[TILE]
    cdef int pidx[TILE]
    cdef parallax_cone_finish_ctx ctx
    cdef int r, k, n, left, pass_
    cdef Py_ssize_t i
    cdef Vec3 d
    cdef double t, h, mid, descent
    cdef double* ray_path
    ctx.texels = hm.texels
    ctx.tw = hm.width
    ctx.th = hm.height
    ctx.repeat = hm.repeat
    ctx.tol_w = tol_w
    ctx.min_advance = min_advance
    for r in range(count):
        i = start + r
        d = unit_view(view[3 * i], view[3 * i + 1], view[3 * i + 2])
        ou[r] = uv0[2 * i]
        ov[r] = uv0[2 * i + 1]
        dx[r] = d.x
        dy[r] = d.y
        ha[r] = sqrt(d.x * d.x + d.y * d.y)
        tt[r] = 0.0
        its[r] = 0
        hf[r] = 0
        mf[r] = 0
        recorded[r] = 0
        if d.z < 0.0:
            descent = -d.z if -d.z > MIN_DESCENT else MIN_DESCENT
            dw[r] = -descent / depth
            desc[r] = 1.0
            active[r] = 1.0
        else:
            # Convention: a ray that never descends hits at t = 0 iff the entry point is solid.
            dw[r] = 0.0
            desc[r] = 0.0
            active[r] = 0.0
            sample_tile(1, &ou[r], &ov[r], &h, hm.texels, hm.width, hm.height, hm.repeat)
            ray_path = path_base + (i * capacity) * 3 if path_base != NULL else NULL
            record_point(ray_path, capacity, &recorded[r], ou[r], ov[r], 1.0)
            answer_level_ray(i, ou[r], ov[r], h, uv_out, w_out, t_out, hit_out, iterations_out, height_out, map_out)
    # The cone steps.
    for pass_ in range(iterations):
        cone_steps(count, tt, ou, ov, dx, dy, dw, ha, su, sv, sw, sh, sc, step, cm, hm)
        if path_base != NULL:
            for r in range(count):
                if active[r] > 0.5:
                    record_point(path_base + ((start + r) * capacity) * 3, capacity, &recorded[r], su[r], sv[r],
                                 sw[r])
        for r in range(count):
            tt[r] = tt[r] + step[r]
            its[r] += 1
    if finish > 0:
        # The finish: exact in-cell steps (``_cone_finish.h``) with the cone step as the map step.
        n = 0
        for r in range(count):
            if desc[r] > 0.5:
                pidx[n] = r
                n += 1
        for pass_ in range(finish):
            if n == 0:
                break
            for k in range(n):
                r = pidx[k]
                pou[k] = ou[r]
                pov[k] = ov[r]
                pdx[k] = dx[r]
                pdy[k] = dy[r]
                pdw[k] = dw[r]
                pha[k] = ha[r]
                pt[k] = tt[r]
                pdone[k] = 0.0
            cone_steps(n, pt, pou, pov, pdx, pdy, pdw, pha, su, sv, sw, sh, sc, pdist, cm, hm)
            finish_pass(&ctx, n, pou, pov, pdx, pdy, pdw, pt, pdist, pdone)
            left = 0
            for k in range(n):
                r = pidx[k]
                tt[r] = pt[k]
                hf[r] += 1
                mf[r] += 1
                if path_base != NULL:
                    record_point(path_base + ((start + r) * capacity) * 3, capacity, &recorded[r],
                                 ou[r] + dx[r] * pt[k], ov[r] + dy[r] * pt[k], 1.0 + dw[r] * pt[k])
                if pdone[k] == 0.0:
                    pidx[left] = r
                    left += 1
            n = left
    # Answers of the rays that descend (every one hits: the relief has a floor).
    for r in range(count):
        i = start + r
        if desc[r] > 0.5:
            t = tt[r]
            answer_hit(i, ou[r] + dx[r] * t, ov[r] + dy[r] * t, 1.0 + dw[r] * t, t, its[r] + hf[r], its[r] + hf[r],
                       its[r] + mf[r], uv_out, w_out, t_out, hit_out, iterations_out, height_out, map_out)
            if path_base != NULL:
                record_point(path_base + (i * capacity) * 3, capacity, &recorded[r], ou[r] + dx[r] * t,
                             ov[r] + dy[r] * t, 1.0 + dw[r] * t)
        if path_base != NULL:
            path_len[i] = recorded[r] if recorded[r] < capacity else capacity


cdef struct RelaxedPool:
    # packed rays, struct-of-arrays: origin, direction (dw: w per unit t), |V.xy|, the reciprocals
    # the pass steps with, the parameter and the bracket (lo free, tt solid, with the heights above
    # the surface there), the flags and counts of the pass, the ray's index in its task.  Each array
    # is 8 elements longer than a chunk: at a stride of exactly 8 KiB the 16 arrays' k-th elements
    # share one L1 set (12 ways) and evict each other; the pad (64 bytes) spreads them over 16 sets
    # (a pass with 1 step took 54 ms against 15 ms for cone's tile kernel before it, load 5).
    double ou[CHUNK + 8]
    double ov[CHUNK + 8]
    double dx[CHUNK + 8]
    double dy[CHUNK + 8]
    double dw[CHUNK + 8]
    double ha[CHUNK + 8]
    double iax[CHUNK + 8]   # 1 / |dx W|: the ray's parameter per cell along u (inf: dx = 0)
    double iay[CHUNK + 8]
    double idw[CHUNK + 8]   # 1 / -dw
    double tt[CHUNK + 8]
    double lo[CHUNK + 8]
    double alo[CHUNK + 8]
    double ahi[CHUNK + 8]
    double solid[CHUNK + 8]
    double steps[CHUNK + 8]
    int idx[CHUNK + 8]


cdef inline void pool_copy(RelaxedPool* dst, int j, const RelaxedPool* src, int k) noexcept nogil:
    """Pooled ray ``k`` of ``src`` into slot ``j`` of ``dst``."""
    dst.ou[j] = src.ou[k]
    dst.ov[j] = src.ov[k]
    dst.dx[j] = src.dx[k]
    dst.dy[j] = src.dy[k]
    dst.dw[j] = src.dw[k]
    dst.ha[j] = src.ha[k]
    dst.iax[j] = src.iax[k]
    dst.iay[j] = src.iay[k]
    dst.idw[j] = src.idw[k]
    dst.tt[j] = src.tt[k]
    dst.lo[j] = src.lo[k]
    dst.alo[j] = src.alo[k]
    dst.ahi[j] = src.ahi[k]
    dst.solid[j] = src.solid[k]
    dst.steps[j] = src.steps[k]
    dst.idx[j] = src.idx[k]


cdef inline void bracket_copy(RelaxedPool* dst, int j, const RelaxedPool* src, int k) noexcept nogil:
    """What the bisections and the answer need of pooled ray ``k`` of ``src``, into slot ``j`` of ``dst``."""
    dst.ou[j] = src.ou[k]
    dst.ov[j] = src.ov[k]
    dst.dx[j] = src.dx[k]
    dst.dy[j] = src.dy[k]
    dst.dw[j] = src.dw[k]
    dst.tt[j] = src.tt[k]
    dst.lo[j] = src.lo[k]
    dst.alo[j] = src.alo[k]
    dst.ahi[j] = src.ahi[k]
    dst.steps[j] = src.steps[k]
    dst.idx[j] = src.idx[k]


cdef inline int pool_release(RelaxedPool* p, int n, RelaxedPool* b, int* nb) noexcept nogil:
    """Move the rays of ``p`` that are in the solid to the end of ``b`` (swap-remove: walking down,
    the ray moved into slot k was kept).  Returns how many stay in ``p``."""
    cdef int k = n - 1
    while k >= 0:
        if p.solid[k] > 0.5:
            bracket_copy(b, nb[0], p, k)
            nb[0] += 1
            n -= 1
            if k != n:
                pool_copy(p, k, p, n)
        k -= 1
    return n


cdef inline void answer_ray(real* uv_out, real* w_out, real* t_out, unsigned char* hit_out, int* iterations_out,
                            int* height_out, int* map_out, double* path_base, int capacity, int* path_len,
                            int* recorded, Py_ssize_t start, const RelaxedPool* q, int k, int bisections) noexcept nogil:
    """The answer of pooled ray ``k`` of ``q``: its point at ``tt``, a hit, its counts."""
    cdef int r = q.idx[k]
    cdef Py_ssize_t i = start + r
    cdef double t = q.tt[k]
    cdef int steps = <int>q.steps[k]
    answer_hit(i, q.ou[k] + q.dx[k] * t, q.ov[k] + q.dy[k] * t, 1.0 + q.dw[k] * t, t, steps + bisections,
               steps + bisections, steps, uv_out, w_out, t_out, hit_out, iterations_out, height_out, map_out)
    if path_base != NULL:
        record_point(path_base + (i * capacity) * 3, capacity, &recorded[r], q.ou[k] + q.dx[k] * t,
                     q.ov[k] + q.dy[k] * t, 1.0 + q.dw[k] * t)
        path_len[i] = recorded[r] if recorded[r] < capacity else capacity


cdef void relaxed_chunk(
    const real* uv0, const real* view, real* uv_out, real* w_out, real* t_out, unsigned char* hit_out,
    int* iterations_out, int* height_out, int* map_out, const HeightMap* hm, const parallax_relaxed_ctx* ctx,
    double depth, int iterations, int binary_steps, double* path_base, int capacity, int* path_len,
    Py_ssize_t start, int count,
) noexcept nogil:
    """Relaxed cone stepping for rays ``start .. start + count - 1`` (count <= CHUNK).

    The descending rays start in one packed pool ``p`` (struct-of-arrays); a pass steps every pooled
    ray once (``parallax_relaxed_pass``, vectorised).  Rays that reach the solid stay put (their
    passes change nothing and count no step) until they are an eighth of the pool, then leave for
    the pool ``b`` in one batch (a removal after every pass cost more than the passes: its branch on
    every ray mispredicts), so a pass runs mostly on rays still stepping.  The rays of ``b`` then go
    through the bisections of their last step (``parallax_relaxed_bisect``), and answer the point
    where the ray's line between the bracket's ends, through their heights above the surface, meets
    it (the linear step of parallax occlusion mapping; no fetch).  A ray still above the surface
    after ``iterations`` steps answers its last point."""
    cdef int r, k, n = 0, nb = 0, pass_, j, dead, hits
    cdef Py_ssize_t i
    cdef Vec3 d
    cdef double h, t, m, frac, descent
    cdef double* ray_path
    cdef int recorded[CHUNK]
    cdef RelaxedPool pool_p
    cdef RelaxedPool pool_b
    cdef RelaxedPool* p = &pool_p
    cdef RelaxedPool* b = &pool_b
    # fast and desc borrow the bracket arrays of b (unused until the first release)
    if real is float:
        relaxed_setup_f32(count, &uv0[2 * start], &view[3 * start], hm.width, hm.height, depth, MIN_DESCENT, p.ou,
                          p.ov, p.dx, p.dy, p.dw, p.ha, p.iax, p.iay, p.idw, b.lo, b.alo)
    else:
        relaxed_setup_f64(count, &uv0[2 * start], &view[3 * start], hm.width, hm.height, depth, MIN_DESCENT, p.ou,
                          p.ov, p.dx, p.dy, p.dw, p.ha, p.iax, p.iay, p.idw, b.lo, b.alo)
    for r in range(count):
        i = start + r
        recorded[r] = 0
        if b.lo[r] < 0.5:  # a view that needs unit_view's scaled path (or is zero / not finite)
            d = unit_view(view[3 * i], view[3 * i + 1], view[3 * i + 2])
            relaxed_start(d.x, d.y, d.z, hm.width, hm.height, depth, MIN_DESCENT, &p.dx[r], &p.dy[r], &p.dw[r],
                          &p.ha[r], &p.iax[r], &p.iay[r], &p.idw[r], &b.alo[r])
        if b.alo[r] > 0.5:  # descends: into the pool (in place, n <= r)
            if n != r:
                pool_copy(p, n, p, r)
            p.tt[n] = 0.0
            p.lo[n] = 0.0
            p.alo[n] = 0.0
            p.ahi[n] = 0.0
            p.solid[n] = 0.0
            p.steps[n] = 0.0
            p.idx[n] = r
            n += 1
        else:
            # Convention: a ray that never descends hits at t = 0 iff the entry point is solid.
            t = uv0[2 * i]
            m = uv0[2 * i + 1]
            sample_tile(1, &t, &m, &h, hm.texels, hm.width, hm.height, hm.repeat)
            ray_path = path_base + (i * capacity) * 3 if path_base != NULL else NULL
            record_point(ray_path, capacity, &recorded[r], t, m, 1.0)
            answer_level_ray(i, uv0[2 * i], uv0[2 * i + 1], h, uv_out, w_out, t_out, hit_out, iterations_out,
                             height_out, map_out)
            if path_base != NULL:
                path_len[i] = recorded[r] if recorded[r] < capacity else capacity
    # The cone steps.
    dead = 0
    for pass_ in range(iterations):
        if n == dead:
            break
        if path_base != NULL:
            for k in range(n):
                if p.solid[k] < 0.5:
                    r = p.idx[k]
                    record_point(path_base + ((start + r) * capacity) * 3, capacity, &recorded[r],
                                 p.ou[k] + p.dx[k] * p.tt[k], p.ov[k] + p.dy[k] * p.tt[k], 1.0 + p.dw[k] * p.tt[k])
        relaxed_pass(ctx, n, p.ou, p.ov, p.dx, p.dy, p.dw, p.ha, p.iax, p.iay, p.idw, p.tt, p.lo, p.alo, p.ahi,
                     p.solid, p.steps)
        hits = 0
        for k in range(n):
            hits = hits + (p.solid[k] > 0.5)
        dead = hits
        if 8 * dead >= n:
            n = pool_release(p, n, b, &nb)
            dead = 0
    n = pool_release(p, n, b, &nb)
    # The bisections of the rays in the solid (their bracket: lo free, tt solid).
    for j in range(binary_steps):
        if path_base != NULL:
            for k in range(nb):
                r = b.idx[k]
                m = 0.5 * (b.lo[k] + b.tt[k])
                record_point(path_base + ((start + r) * capacity) * 3, capacity, &recorded[r],
                             b.ou[k] + b.dx[k] * m, b.ov[k] + b.dy[k] * m, 1.0 + b.dw[k] * m)
        relaxed_bisect(ctx, nb, b.ou, b.ov, b.dx, b.dy, b.dw, b.lo, b.tt, b.alo, b.ahi)
    for k in range(nb):
        # alo > 0 >= ahi, unless the ray started in the solid (its bracket is [0, 0])
        frac = b.alo[k] / (b.alo[k] - b.ahi[k]) if b.alo[k] > 0.0 else 0.0
        b.tt[k] = b.lo[k] + (b.tt[k] - b.lo[k]) * frac
    # Answers of the rays that descend (every one hits: the relief has a floor).
    for k in range(nb):
        answer_ray(uv_out, w_out, t_out, hit_out, iterations_out, height_out, map_out, path_base, capacity,
                   path_len, recorded, start, b, k, binary_steps)
    for k in range(n):  # still above the surface after every step
        answer_ray(uv_out, w_out, t_out, hit_out, iterations_out, height_out, map_out, path_base, capacity,
                   path_len, recorded, start, p, k, 0)


cdef void relaxed_rays(const RayView* v, const Reals* x, const parallax_relaxed_ctx* ctx, int iterations,
                       int binary_steps) noexcept:
    """Every ray of ``v``, ``CHUNK`` per task, on ``v.num_threads`` threads."""
    cdef Py_ssize_t c, n = v.n, chunks = (v.n + CHUNK - 1) // CHUNK
    for c in prange(chunks, nogil=True, num_threads=v.num_threads, schedule="dynamic"):
        relaxed_chunk(x.uv0, x.view, x.uv, x.w, x.t, v.hit, v.iterations, v.height_fetches, v.map_fetches, &v.hm,
                      ctx, v.depth, iterations, binary_steps, v.path, v.capacity, v.path_len, c * CHUNK,
                      <int>(CHUNK if n - c * CHUNK > CHUNK else n - c * CHUNK))


cdef void cone_rays(const RayView* v, const Reals* x, const ConeMap* cm, int iterations, int finish,
                    double tol_w, double min_advance) noexcept:
    """Every ray of ``v``, a tile of ``TILE`` per task, on ``v.num_threads`` threads."""
    cdef Py_ssize_t tile, n = v.n, tiles = (v.n + TILE - 1) // TILE
    for tile in prange(tiles, nogil=True, num_threads=v.num_threads, schedule="dynamic"):
        cone_tile(x.uv0, x.view, x.uv, x.w, x.t, v.hit, v.iterations, v.height_fetches, v.map_fetches, &v.hm, cm,
                  v.depth, iterations, finish, tol_w, min_advance, v.path, v.capacity, v.path_len,
                  tile * TILE, <int>(TILE if n - tile * TILE > TILE else n - tile * TILE))


def cone_trace(rays, heightfield, *, const float[:, ::1] ratios, int map_scale, int mode, int iterations, int finish,
               int binary_steps, double tolerance, double least_descent, int num_threads):
    """Cone stepping for every ray of ``rays`` (a ``RayBuffers``; the entry contract:
    ``_ray_common.pxd``).  ``ratios``: the cone map's values (``(Rh, Rw)`` regions of ``map_scale``
    cells, or the ``(H, W)`` texel-centre map of ``mode = 2``); ``mode``: 0 conservative, 1 relaxed,
    2 Dummer's; ``iterations`` cone steps, then ``finish`` exact in-cell steps (modes 0 and 2) or
    ``binary_steps`` bisections (mode 1); ``tolerance``: texels above the surface that end a finish.
    Outputs named in ``rays.unread`` (``t``, the three counts together) are left unwritten."""
    cdef KernelRays k = kernel_rays("cone_trace", rays, heightfield, num_threads)
    cdef int W = k.view.hm.width, H = k.view.hm.height
    if not (0 <= mode <= 2) or not (0 <= iterations <= 1 << 20) or not (0 <= finish <= 1 << 20) \
            or not (0 <= binary_steps <= 64) or not (map_scale >= 1) or not (tolerance > 0.0) \
            or not (0.0 <= least_descent <= 1.0):
        raise ValueError(f"cone_trace: need mode in 0..2, 0 <= iterations, finish <= 2^20, 0 <= binary_steps <= 64, "
                         f"map_scale >= 1, tolerance > 0 and 0 <= least_descent <= 1, got {mode}, {iterations}, "
                         f"{finish}, {binary_steps}, {map_scale}, {tolerance}, {least_descent}")
    cdef int cw = W if k.view.hm.repeat else W + 1
    cdef int ch = H if k.view.hm.repeat else H + 1
    cdef int want_w = W if mode == MODE_DUMMER else (cw + map_scale - 1) // map_scale
    cdef int want_h = H if mode == MODE_DUMMER else (ch + map_scale - 1) // map_scale
    if ratios.shape[0] != want_h or ratios.shape[1] != want_w:
        raise ValueError(f"cone_trace: the cone map must be {want_w}x{want_h} for this height field, addressing "
                         f"and map_scale, got {ratios.shape[1]}x{ratios.shape[0]}")
    cdef double T = W if W > H else H
    cdef ConeMap cm
    cm.ratios = &ratios[0, 0]
    cm.rw = want_w
    cm.rh = want_h
    cm.scale = 1 if mode == MODE_DUMMER else map_scale
    cm.inv_T = 1.0 / T
    cm.mode = mode
    leave_unread(k, rays, answers=True)  # NULL output pointers: the answers skip them
    cdef double tol_w = tolerance / (k.view.depth * T)
    cdef double min_advance = 1e-7 / T
    cdef parallax_relaxed_ctx rctx
    if mode == MODE_RELAXED:
        rctx.texels = k.view.hm.texels
        rctx.tw = W
        rctx.th = H
        rctx.repeat = k.view.hm.repeat
        rctx.ratios = cm.ratios
        rctx.rw = cm.rw
        rctx.scale = cm.scale
        rctx.inv_T = cm.inv_T
        rctx.least_w = least_descent
        if k.view.f64:
            relaxed_rays(&k.view, &k.view.r64, &rctx, iterations, binary_steps)
        else:
            relaxed_rays(&k.view, &k.view.r32, &rctx, iterations, binary_steps)
    elif k.view.f64:
        cone_rays(&k.view, &k.view.r64, &cm, iterations, finish, tol_w, min_advance)
    else:
        cone_rays(&k.view, &k.view.r32, &cm, iterations, finish, tol_w, min_advance)
