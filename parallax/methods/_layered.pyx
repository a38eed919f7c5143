# cython: language_level=3
"""Kernel of the ``layered`` method (steep parallax / POM / relief mapping).

See ``parallax/methods/layered.py`` for the algorithm and the cost model; this file evaluates it.
"""

from libc.math cimport floor, fabs
from cython.parallel cimport prange

from parallax._sampling cimport HeightMap
from parallax.methods._ray_common cimport (real, Reals, RayView, KernelRays, kernel_rays, Vec3, unit_view,
                                           record_point, answer_level_ray)
from parallax.methods._tile_sampling cimport sample_tile

# Refinement modes (the order of ``layered.REFINE_MODES``).
cdef enum:
    REFINE_NONE = 0
    REFINE_LINEAR = 1
    REFINE_BINARY = 2


cdef inline int layer_count(double abs_vz, int min_layers, int max_layers) noexcept nogil:
    """round(lerp(max_layers, min_layers, |V.z|)), clamped to [min_layers, max_layers]."""
    cdef int n = <int>floor(max_layers + (min_layers - max_layers) * abs_vz + 0.5)
    if n < min_layers:
        n = min_layers
    if n > max_layers:
        n = max_layers
    return n


cdef inline double height_at(const float* texels, int W, int H, bint repeat, double u, double v) noexcept nogil:
    """One sample, through the tile sampler (so every height of the kernel comes from one code)."""
    cdef double h
    sample_tile(1, &u, &v, &h, texels, W, H, repeat)
    return h


DEF TILE = 256

#: Least -V.z the march divides by: ``depth / 1e-290`` is finite for every accepted depth (at most
#: ``raster.limits.MAX_DEPTH_UV_SCALE``), where ``depth / 5e-324`` would be infinite (and the
#: sample at ``w = 1``, ``0 * inf``, NaN).  No real view comes near it.
cdef double MIN_DESCENT = 1e-290

#: Most layers the kernel accepts (``layered.py`` caps them lower, at ``raster.limits.MAX_LAYERS``):
#: the march's step counter and ``step + 1`` must stay far from the int range.
cdef int MAX_KERNEL_LAYERS = 1 << 20

cdef extern from *:
    # The tile arrays as pointers that alias nothing else: without it gcc (Python builds with
    # -fno-strict-aliasing) gives up on the pass loops below (it reports "no vectype").
    ctypedef double* dbl_r "double * __restrict__"
    ctypedef int* int_r "int * __restrict__"


cdef inline void sample_heights_at(int count, dbl_r sw, dbl_r sc, dbl_r ou, dbl_r ov, dbl_r dx, dbl_r dy,
                                   dbl_r su, dbl_r sv, dbl_r sh, const float* texels, int W, int H,
                                   bint repeat) noexcept nogil:
    """The point of each ray of a tile at height ``sw[r]`` (``t = (1 - w) * sc``, uv = uv0 + t V.xy)
    into ``su``, ``sv``, and the surface height there into ``sh``."""
    cdef int r
    cdef double t
    for r in range(count):
        t = (1.0 - sw[r]) * sc[r]
        su[r] = ou[r] + dx[r] * t
        sv[r] = ov[r] + dy[r] * t
    sample_tile(count, su, sv, sh, texels, W, H, repeat)


cdef void march_pass(int count, int step, int_r layers, dbl_r sc, dbl_r ou, dbl_r ov, dbl_r dx, dbl_r dy,
                     dbl_r su, dbl_r sv, dbl_r sw, dbl_r sh, dbl_r was, dbl_r active, dbl_r fw, dbl_r fh,
                     dbl_r pw, dbl_r ph, int_r its, const float* texels, int W, int H, bint repeat) noexcept nogil:
    """Sample ``step`` of every ray of a tile that is still above the surface (see ``layered_tile``).

    Two loops, both vectorised: the samples (the tile sampler, with gathers), then the state
    updates; gcc 12 vectorises neither when they are one loop.
    """
    cdef int r
    cdef double w, h
    cdef bint stop, keep
    for r in range(count):
        sw[r] = <double>(layers[r] - step) / layers[r]
    sample_heights_at(count, sw, sc, ou, ov, dx, dy, su, sv, sh, texels, W, H, repeat)
    for r in range(count):
        w = sw[r]
        h = sh[r]
        was[r] = active[r]
        # Sample n (w = 0) is at or below the surface (h >= 0), so ``w <= h`` ends every march.
        # Masks from double comparisons only, combined bitwise: no branches in the loop.
        stop = (active[r] > 0.5) & (w <= h)
        keep = (active[r] > 0.5) & (w > h)
        fw[r] = w if stop else fw[r]
        fh[r] = h if stop else fh[r]
        its[r] = step + 1 if stop else its[r]
        pw[r] = w if keep else pw[r]
        ph[r] = h if keep else ph[r]
        active[r] = 1.0 if keep else 0.0


cdef void bisect_pass(int count, dbl_r sc, dbl_r ou, dbl_r ov, dbl_r dx, dbl_r dy, dbl_r su, dbl_r sv,
                      dbl_r sw, dbl_r sh, dbl_r refined, dbl_r lo, dbl_r hi, const float* texels, int W, int H,
                      bint repeat) noexcept nogil:
    """One bisection of every refined ray of a tile: [lo, hi] halves around the surface (samples,
    then updates, as in :func:`march_pass`)."""
    cdef int r
    cdef double mid, h
    for r in range(count):
        sw[r] = 0.5 * (hi[r] + lo[r])
    sample_heights_at(count, sw, sc, ou, ov, dx, dy, su, sv, sh, texels, W, H, repeat)
    for r in range(count):
        mid = sw[r]
        h = sh[r]
        lo[r] = mid if ((refined[r] > 0.5) & (mid <= h)) else lo[r]
        hi[r] = mid if ((refined[r] > 0.5) & (mid > h)) else hi[r]


cdef inline void swap_double(double* a, int i, int j) noexcept nogil:
    cdef double x = a[i]
    a[i] = a[j]
    a[j] = x


cdef inline void swap_int(int* a, int i, int j) noexcept nogil:
    cdef int x = a[i]
    a[i] = a[j]
    a[j] = x


cdef int compact_tile(int live, dbl_r active, dbl_r ou, dbl_r ov, dbl_r dx, dbl_r dy, dbl_r sc, dbl_r pw,
                      dbl_r ph, dbl_r fw, dbl_r fh, int_r layers, int_r its, int_r recorded,
                      int_r slot_ray) noexcept nogil:
    """Move the rays still marching among slots ``0 .. live - 1`` to the front (every state array
    of ``layered_tile`` that outlives a pass swaps along); returns how many there are.  Only the
    order of the slots changes, never a value."""
    cdef int r, k = 0
    for r in range(live):
        if active[r] > 0.5:
            if r != k:
                swap_double(active, k, r)
                swap_double(ou, k, r)
                swap_double(ov, k, r)
                swap_double(dx, k, r)
                swap_double(dy, k, r)
                swap_double(sc, k, r)
                swap_double(pw, k, r)
                swap_double(ph, k, r)
                swap_double(fw, k, r)
                swap_double(fh, k, r)
                swap_int(layers, k, r)
                swap_int(its, k, r)
                swap_int(recorded, k, r)
                swap_int(slot_ray, k, r)
            k += 1
    return k


cdef void layered_tile(
    const real* uv0, const real* view, real* uv_out, real* w_out, real* t_out, unsigned char* hit_out,
    int* iterations_out, int* fetches_out, const HeightMap* m, double depth, int min_layers, int max_layers,
    int refine, int binary_steps, double* path_base, int capacity, int* path_len, Py_ssize_t start, int count,
) noexcept nogil:
    """Rays ``start .. start + count - 1`` (count <= TILE), marched step-major.

    The tile's state lives in small arrays (struct of arrays) and each pass of the inner loops
    advances every ray of the tile by one sample: branch-free bodies over contiguous data (the
    shape ``docs/performance.md`` recommends).  A ray that has stopped is masked until a quarter of
    the rays still marching have stopped; then the rays still marching are moved to the front of
    the arrays (slot ``k`` holds ray ``slot_ray[k]``) and the passes run over them alone (on the
    bench view 41 % of a tile's march samples were those of rays that had stopped).  Per ray the
    arithmetic is the sequential march's, bit for bit: sample ``k`` of ``n`` layers at
    ``w = (n - k) / n``, stop at the first ``w <= h``, then refine.  Recording, when asked for,
    reads the same arrays afterwards.  Bench view, 709k rays, 2 threads: 32 layers with linear
    refinement 43 -> 32 ms, with 5 bisections 73 -> 38 ms, against the per-ray loop this replaced.
    """
    cdef double ou[TILE]
    cdef double ov[TILE]
    cdef double dx[TILE]
    cdef double dy[TILE]
    cdef double sc[TILE]    # t per unit of descent: the ray is at height w at t = (1 - w) * sc
    cdef double pw[TILE]    # the last sample above the surface (w, h)
    cdef double ph[TILE]
    cdef double fw[TILE]    # the first sample at or below it
    cdef double fh[TILE]
    cdef double su[TILE]    # this pass's sample point, for recording
    cdef double sv[TILE]
    cdef double sw[TILE]
    cdef double sh[TILE]
    cdef double lo[TILE]    # binary search bracket [lo, hi] in w: hi above the surface
    cdef double hi[TILE]
    cdef int layers[TILE]
    cdef int its[TILE]
    cdef int fetches[TILE]
    cdef int recorded[TILE]
    # Flags as doubles (1.0 / 0.0): gcc 12 vectorises none of these loops when a mask from a
    # double comparison meets one from an int or char comparison ("no vectype").
    cdef double active[TILE]
    cdef double was[TILE]
    cdef double refined[TILE]
    cdef int slot_ray[TILE]  # the ray (offset from ``start``) whose state slot k holds
    cdef int live = count    # every ray still marching is in a slot below ``live``
    cdef const float* texels = m.texels
    cdef int W = m.width, H = m.height
    cdef bint repeat = m.repeat
    cdef int r, k, step, longest = 0
    cdef Py_ssize_t i
    cdef Vec3 d
    cdef double t, h, da, db
    cdef int left
    cdef double* ray_path
    # Set-up, per ray.  A ray that does not descend is answered here (one fetch at its entry).
    for r in range(count):
        i = start + r
        slot_ray[r] = r
        d = unit_view(view[3 * i], view[3 * i + 1], view[3 * i + 2])
        ou[r] = uv0[2 * i]
        ov[r] = uv0[2 * i + 1]
        dx[r] = d.x
        dy[r] = d.y
        recorded[r] = 0
        pw[r] = 1.0
        ph[r] = 0.0
        fw[r] = 1.0
        fh[r] = 0.0
        if d.z < 0.0:
            layers[r] = layer_count(fabs(d.z), min_layers, max_layers)
            # -V.z at least MIN_DESCENT: t per unit of descent stays a finite double (depth <= 1e4)
            sc[r] = depth / (-d.z if -d.z > MIN_DESCENT else MIN_DESCENT)
            active[r] = 1.0
            its[r] = 0
            if layers[r] > longest:
                longest = layers[r]
        else:
            # Convention: a ray that never descends hits at t = 0 iff the entry point is solid.
            layers[r] = 1
            sc[r] = 0.0
            active[r] = 0.0
            its[r] = 1
            h = height_at(texels, W, H, repeat, ou[r], ov[r])
            ray_path = path_base + (i * capacity) * 3 if path_base != NULL else NULL
            record_point(ray_path, capacity, &recorded[r], ou[r], ov[r], 1.0)
            answer_level_ray(i, ou[r], ov[r], h, uv_out, w_out, t_out, hit_out, iterations_out, fetches_out, NULL)
    # The march: pass ``step`` takes sample ``step`` of every ray still above the surface.  Sample
    # ``n`` (w = 0) is at or below any surface, so every ray stops by its last layer.
    left = 0
    for r in range(count):
        left = left + (active[r] > 0.5)
    for step in range(longest + 1):
        if left <= live - live // 4:
            live = compact_tile(live, active, ou, ov, dx, dy, sc, pw, ph, fw, fh, layers, its, recorded,
                                slot_ray)
        if live == 0:
            break
        march_pass(live, step, layers, sc, ou, ov, dx, dy, su, sv, sw, sh, was, active, fw, fh, pw, ph, its,
                   texels, W, H, repeat)
        if path_base != NULL:
            for r in range(live):
                if was[r] > 0.5:
                    record_point(path_base + ((start + slot_ray[r]) * capacity) * 3, capacity, &recorded[r],
                                 su[r], sv[r], sw[r])
        left = 0  # an int count (a double sum would be a serial chain: no reassociation)
        for r in range(live):
            left = left + (active[r] > 0.5)
        if left == 0:
            break
    for r in range(count):
        fetches[r] = its[r]
        refined[r] = 1.0 if (sc[r] > 0.0) & (its[r] > 1) else 0.0  # descends, and took two samples or more
    # Refinement.
    if refine == REFINE_LINEAR:
        # POM: where the segment between the last two samples crosses the surface, with the
        # surface taken as linear between them (their differences w - h have opposite signs).
        for r in range(count):
            if refined[r] > 0.5:
                da = pw[r] - ph[r]
                db = fw[r] - fh[r]
                fw[r] = pw[r] + (fw[r] - pw[r]) * (da / (da - db))
                its[r] += 1
                if path_base != NULL:
                    t = (1.0 - fw[r]) * sc[r]
                    record_point(path_base + ((start + slot_ray[r]) * capacity) * 3, capacity, &recorded[r],
                                 ou[r] + dx[r] * t, ov[r] + dy[r] * t, fw[r])
    elif refine == REFINE_BINARY:
        # Relief mapping: bisect [lo, hi] (hi above the surface, lo in the solid); return lo.
        for r in range(count):
            hi[r] = pw[r]
            lo[r] = fw[r]
        for step in range(binary_steps):
            bisect_pass(count, sc, ou, ov, dx, dy, su, sv, sw, sh, refined, lo, hi, texels, W, H, repeat)
            if path_base != NULL:
                for r in range(count):
                    if refined[r] > 0.5:
                        record_point(path_base + ((start + slot_ray[r]) * capacity) * 3, capacity, &recorded[r],
                                     su[r], sv[r], sw[r])
        for r in range(count):
            if refined[r] > 0.5:
                fw[r] = lo[r]
                its[r] += binary_steps
                fetches[r] += binary_steps
                if path_base != NULL:
                    t = (1.0 - fw[r]) * sc[r]
                    record_point(path_base + ((start + slot_ray[r]) * capacity) * 3, capacity, &recorded[r],
                                 ou[r] + dx[r] * t, ov[r] + dy[r] * t, fw[r])
    # Answers of the rays that descend.
    for r in range(count):
        i = start + slot_ray[r]
        if sc[r] > 0.0:
            t = (1.0 - fw[r]) * sc[r]
            uv_out[2 * i] = <real>(ou[r] + dx[r] * t)
            uv_out[2 * i + 1] = <real>(ov[r] + dy[r] * t)
            w_out[i] = <real>fw[r]
            t_out[i] = <real>t
            hit_out[i] = 1
            iterations_out[i] = its[r]
            fetches_out[i] = fetches[r]
        if path_base != NULL:
            path_len[i] = recorded[r] if recorded[r] < capacity else capacity


cdef void layered_rays(const RayView* v, const Reals* x, int min_layers, int max_layers, int refine,
                       int binary_steps) noexcept:
    """Every ray of ``v``, a tile of ``TILE`` per task, on ``v.num_threads`` threads."""
    cdef Py_ssize_t tile, n = v.n, tiles = (v.n + TILE - 1) // TILE
    for tile in prange(tiles, nogil=True, num_threads=v.num_threads, schedule="dynamic"):
        layered_tile(x.uv0, x.view, x.uv, x.w, x.t, v.hit, v.iterations, v.height_fetches, &v.hm, v.depth,
                     min_layers, max_layers, refine, binary_steps, v.path, v.capacity, v.path_len, tile * TILE,
                     <int>(TILE if n - tile * TILE > TILE else n - tile * TILE))


def layered_kernel(rays, heightfield, *, int min_layers, int max_layers, int refine, int binary_steps,
                   int num_threads):
    """The layered march for every ray of ``rays`` (a ``RayBuffers``; the entry contract:
    ``_ray_common.pxd``).  ``refine``: the index of the mode in ``layered.REFINE_MODES``; the rest
    are ``layered.py``'s parameters."""
    cdef KernelRays k = kernel_rays("layered_kernel", rays, heightfield, num_threads)
    if not (1 <= min_layers <= max_layers <= MAX_KERNEL_LAYERS) or not (0 <= binary_steps <= 64) or not (0 <= refine <= 2):
        raise ValueError(f"layered_kernel: need 1 <= min_layers <= max_layers <= {MAX_KERNEL_LAYERS}, "
                         f"0 <= binary_steps <= 64 and refine in 0..2, got {min_layers}, {max_layers}, "
                         f"{binary_steps}, {refine}")
    if k.view.f64:
        layered_rays(&k.view, &k.view.r64, min_layers, max_layers, refine, binary_steps)
    else:
        layered_rays(&k.view, &k.view.r32, min_layers, max_layers, refine, binary_steps)
