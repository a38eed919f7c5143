# cython: language_level=3
"""The one sphere-tracing kernel of ``donnelly`` and ``refined``: only the maps differ.

Per ray (unit view ``V``, ``V.z < 0``; ``dir = (V.x, V.y, V.z / depth)`` per unit physical length):

*Map step*: one read of the ray's map.  Safe maps are read *nearest*: the value ``L`` of the voxel
box that holds the point bounds the free distance of every ray (of the map's directions) from
*anywhere* in its box.  So when ``L > 0`` the box holds no solid, and the ray goes to where it leaves
the box and then ``L`` further: ``t += exit + L`` (the *box step*, ``parallax_box_step`` in
``_distance_finish.h``; ``exit`` the distance along the ray to the box's boundary).  A read of 0
does not move the ray.  (Stepping by ``L`` alone, a ray in a large voxel with a small value takes
many equal steps inside the same voxel before it leaves it; the box step crosses it at once.)
Donnelly's textbook map is read trilinearly and steps ``t += dist(P(t))``, as his shader does.

*Finish step* (the map-independent part): one map read and one bilinear height fetch (the four
texels of the height-map cell under ``P(t)``).  Stop when the ray's height above the surface,
``(w - h(u, v)) * depth * texel_scale`` texels, is at most ``tolerance``.  Otherwise, if the ray
crosses the bilinear patch of that cell, go exactly to the crossing and stop (the ray is free up to
here, so that crossing is its first hit); if not, advance by the larger of two safe steps: the map's
box step (the textbook map: its distance) or the exact step to where the ray leaves the cell.  Near the surface a safe map's values
fall to zero (a voxel that touches the surface reads 0) and a pure sphere tracer would stall there;
the exact in-cell step cannot pass the surface and carries the ray on, one cell at a time, until
the map's values grow again or the crossing is found.

``fixed`` (GPU style): at most ``iterations`` map steps, no height fetch (a read of 0 ends them: the
ray would not move again, so a longer budget gives the same answer), then at most ``finish`` finish
steps (each may end the ray early).  ``adaptive``: finish steps only, at most ``iterations``.

Shape: chunks of rays per thread task, a tile of ``TILE`` at a time.  A tile's descending rays take
their map steps together, step-major over struct-of-arrays state (:func:`map_phase`); every
``COMPACT_EVERY`` steps the rays whose map phase has ended leave the tile, so a ray that reads 0
after 5 of its 16 steps costs about 8, not 16.  For ``repeat`` without recording the steps are
branch-free and vectorise (``steps_repeat_*``; the box step's divisions are replaced by the rays'
reciprocal speeds, computed a tile at a time), otherwise the same steps run in scalar form
(``steps_general``).  The rays then join the thread's finish pool (``FinishPool``), which takes one
finish step for all of its rays whenever it holds a tile's worth and re-packs after each (finished
rays swap-removed), so the finish pass (C, ``_distance_finish.h``) runs on full vectors.  The finish
computes in single precision, sixteen rays to a vector, in coordinates local to where the ray's
finish began (``_cell_step.h`` says why that is exact enough: ~1e-6 texel); the map phase and every
answer are in double.  No ray's
arithmetic depends on another's: every output is the same for any thread count.

Maps: ``maps`` is ``(M, D, H, W)``: map 0 is the Euclidean map (Donnelly's, and every refined
method's fallback), maps ``1 .. M - 1`` are refined maps, each valid for the unit directions within
a cone: ``axes[b]`` (unit, physical tangent space) and ``cos_half[b]``.  A ray reads the refined
map whose axis is nearest to its direction among those whose cone holds it, else map 0; with
``clamp`` addressing a point outside the tile ``[0, 1]^2`` reads map 0 (the clamped box distances
stay safe there, a refined map's bound does not).  Every map has its ``scale`` (texture units per
stored unit).
"""

from libc.math cimport floor, fabs
from cython.parallel cimport prange

from parallax._sampling cimport HeightMap, bilinear_height
from parallax.methods._ray_common cimport (real, Reals, RayView, KernelRays, kernel_rays, leave_unread, Vec3,
                                           unit_view, record_point, answer_level_ray)

ctypedef fused mapval:
    unsigned char
    float


cdef extern from "parallax/methods/_distance_finish.h" nogil:
    double box_step "parallax_box_step"(
        const void* map, int u8, int repeat, int mw, int mh, int md, double e_scale, long long off,
        double scale, double u, double v, double w, double du, double dv, double ru, double rv, double rw)


cdef extern from *:
    # The tile arrays as pointers that alias nothing else: without it gcc (Python builds with
    # -fno-strict-aliasing) gives up on the trilinear step loop ("no vectype"), as on the layered
    # kernel's passes.
    ctypedef double* dbl_r "double * __restrict__"
    ctypedef const double* cdbl_r "const double * __restrict__"
    ctypedef const long long* cll_r "const long long * __restrict__"


cdef struct VolumeMap:
    int W, H, D
    bint repeat
    bint small      # every voxel index (all maps, plus the 4-byte pad) fits a 32-bit int
    bint trilinear  # textbook maps: trilinear reads; safe maps: nearest


cdef inline double fetch(const mapval* m, long long idx) noexcept nogil:
    """One stored value in stored units.  uint8 maps hold ``q`` and mean ``q^2``
    (``distance_map.quantise``); they are read as the low byte of a 32-bit load (so a vectorised
    loop can gather them; ``kernel_maps`` pads the array by 4 bytes so the load stays inside)."""
    cdef double q
    if mapval is float:
        return m[idx]
    else:
        q = (<const unsigned int*>(<const unsigned char*>m + idx))[0] & 0xFF
        return q * q


cdef inline double fetch32(const mapval* m, int idx) noexcept nogil:
    """:func:`fetch` with a 32-bit index (for ``steps_repeat_*``: 32-bit gathers)."""
    cdef double q
    if mapval is float:
        return m[idx]
    else:
        q = (<const unsigned int*>(<const unsigned char*>m + idx))[0] & 0xFF
        return q * q


cdef inline double trilinear(const mapval* m, long long off, const VolumeMap* g, double u, double v, double w) noexcept nogil:
    """Trilinear read at (u, v, w) of the map starting at ``m + off``, in stored units."""
    cdef double x, y, z, fx, fy, fz, x0, y0, z0
    cdef long long i0, j0, k0, i1, j1, k1
    cdef int W = g.W, H = g.H, D = g.D
    # Every clamp is written ``not (x >= lo)`` so that NaN lands on the bound too: no point, finite
    # or not, indexes outside the map (for finite points they change nothing).
    if g.repeat:
        u = u - floor(u)
        v = v - floor(v)
        if not (u >= 0.0):
            u = 0.0
        if not (v >= 0.0):
            v = 0.0
    x = u * W - 0.5
    y = v * H - 0.5
    z = w * D - 0.5
    if not g.repeat:
        if not (x >= 0.0):
            x = 0.0
        elif x > W - 1:
            x = W - 1
        if not (y >= 0.0):
            y = 0.0
        elif y > H - 1:
            y = H - 1
    if not (z >= 0.0):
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
    # through fetch(): a uint8 map holds q and means q^2 (the blend is of distances, not of codes)
    cdef double c00 = fetch(m, a + r0 + i0) * (1.0 - fx) + fetch(m, a + r0 + i1) * fx
    cdef double c10 = fetch(m, a + r1 + i0) * (1.0 - fx) + fetch(m, a + r1 + i1) * fx
    cdef double c01 = fetch(m, b + r0 + i0) * (1.0 - fx) + fetch(m, b + r0 + i1) * fx
    cdef double c11 = fetch(m, b + r1 + i0) * (1.0 - fx) + fetch(m, b + r1 + i1) * fx
    cdef double c0 = c00 * (1.0 - fy) + c10 * fy
    cdef double c1 = c01 * (1.0 - fy) + c11 * fy
    return c0 * (1.0 - fz) + c1 * fz


cdef struct Selector:
    const double* axes      # (M, 3) unit cone axes, physical tangent space; row 0 (map 0) unused
    const double* cos_half  # (M,) cosine of each cone's half-angle
    const double* scales    # (M,) texture units per stored unit
    int count               # M
    long long volume        # voxels per map


cdef inline int choose_map(const Selector* sel, Vec3 d) noexcept nogil:
    """The refined map whose cone holds ``d`` with the nearest axis, else 0 (the Euclidean map)."""
    cdef int b, best = 0
    cdef double c, best_c = -2.0
    for b in range(1, sel.count):
        c = d.x * sel.axes[3 * b] + d.y * sel.axes[3 * b + 1] + d.z * sel.axes[3 * b + 2]
        if c >= sel.cos_half[b] and c > best_c:
            best = b
            best_c = c
    return best


DEF TILE = 256


cdef inline void count_reads(dbl_r live, dbl_r fetches, cdbl_r dstep, int count) noexcept nogil:
    """After a map step: count the read of every ray still in its map phase, and end the phase of a
    ray that read 0 (it would not move again; a ray whose phase has ended reads 0 again where it
    stands).  A loop of its own: gcc 12 does not vectorise a loop that mixes a mask from a double
    comparison with one from an int comparison (the step loops have int ones)."""
    cdef int r
    for r in range(count):
        fetches[r] = fetches[r] + live[r]
        live[r] = live[r] if dstep[r] > 0.0 else 0.0


cdef inline void steps_repeat_nearest(
    const mapval* m, const VolumeMap* g, cdbl_r ou, cdbl_r ov, cdbl_r du, cdbl_r dv, cdbl_r dw,
    cdbl_r ru, cdbl_r rv, cdbl_r rw, dbl_r tt, cll_r off, cdbl_r sc, dbl_r dstep, int count,
) noexcept nogil:
    """One map step for ``count`` pooled rays, ``repeat``, nearest reads, no recording: the box step
    of ``parallax_box_step`` (``_distance_finish.h``) with 32-bit indices, written out here so that
    the loop vectorises (one gather a step).  ``tests/parallax/test_distance_methods.py`` checks it
    against the scalar form: the same rays traced with recording on (which takes
    :func:`steps_general`) give the same answers, for either map storage and addressing."""
    cdef int r
    cdef int W = g.W, H = g.H
    cdef double Wd = g.W, Hd = g.H, Dd = g.D, Wm1 = g.W - 1, Hm1 = g.H - 1, Dm1 = g.D - 1
    cdef double t, u, v, w, px, py, pz, x, y, z, d, ex, ey, ez, ext
    for r in range(count):
        t = tt[r]
        u = ou[r] + t * du[r]
        v = ov[r] + t * dv[r]
        w = 1.0 + t * dw[r]
        u = u - floor(u)
        v = v - floor(v)
        px = u * Wd
        py = v * Hd
        pz = w * Dd
        x = floor(px)
        y = floor(py)
        z = floor(pz)
        if not (x >= 0.0):
            x = 0.0
        if x > Wm1:
            x = Wm1
        if not (y >= 0.0):
            y = 0.0
        if y > Hm1:
            y = Hm1
        if not (z >= 0.0):
            z = 0.0
        if z > Dm1:
            z = Dm1
        d = fetch32(m, <int>off[r] + (<int>z * H + <int>y) * W + <int>x) * sc[r]
        # the box step: to the box's exit, then the value, when it is > 0 (pooled rays descend)
        ex = ((x + 1.0 - px) if du[r] > 0.0 else (px - x)) * ru[r]
        ey = ((y + 1.0 - py) if dv[r] > 0.0 else (py - y)) * rv[r]
        ez = (pz - z) * rw[r]
        ext = ex if ex < ey else ey
        ext = ext if ext < ez else ez
        ext = ext if ext > 0.0 and pz <= Dd else 0.0
        d = d + ext if d > 0.0 else d
        tt[r] = t + d
        dstep[r] = d


cdef inline void steps_repeat_trilinear(
    const mapval* m, const VolumeMap* g, cdbl_r ou, cdbl_r ov, cdbl_r du, cdbl_r dv, cdbl_r dw,
    dbl_r tt, cll_r off, cdbl_r sc, dbl_r dstep, int count,
) noexcept nogil:
    """One map step for ``count`` pooled rays through a textbook map, ``repeat``, no recording: the
    same arithmetic as :func:`trilinear`, written branch-free (wraps and clamps as min/max and
    integer selects) so that the loop vectorises, with gathers for the eight voxel reads."""
    cdef int r
    cdef int W = g.W, H = g.H, D = g.D
    cdef double Wd = W, Hd = H, Dd = D, Dm1 = D - 1
    # 32-bit voxel indices (the caller checks ``g.small``): gathers with 32-bit indices are
    # faster than with 64-bit ones (measured on the layered kernel's sampler: 9 %).
    cdef int plane = W * H
    cdef double t, u, v, w, x, y, z, x0, y0, z0, fx, fy, fz, c00, c10, c01, c11, c0, c1, d
    cdef int i0, i1, j0, j1, k0, k1, a, b, r0, r1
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
        if not (z >= 0.0):  # NaN (a non-finite point) fails it too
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
        # after the wrap the left / top index is -1 .. W - 1 and -1 wraps to W - 1; only a
        # non-finite point gives anything else (NaN converts to INT_MIN on x86, 0 on ARM), and
        # the same select sends every negative index to W - 1: no index leaves the map
        i0 = W - 1 if i0 < 0 else i0
        j0 = H - 1 if j0 < 0 else j0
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
        d = (c0 * (1.0 - fz) + c1 * fz) * sc[r]
        tt[r] = t + d
        dstep[r] = d


cdef inline void steps_general(
    const mapval* base, const VolumeMap* g, const double* ou, const double* ov, const double* du,
    const double* dv, const double* dw, const double* ru, const double* rv, const double* rw, double* tt,
    const long long* off, const double* sc, double* dstep, int count, double e_scale, const double* live,
) noexcept nogil:
    """One map step for ``count`` tile rays, any addressing and read: the scalar form of the same
    steps (nearest reads: the finish's box step, ``_distance_finish.h``; with ``clamp``, a point
    outside the tile reads map 0); a ray whose phase has ended (``live`` 0) is skipped."""
    cdef int r
    cdef double t, u, v, w, ss, d
    cdef long long o
    for r in range(count):
        if live[r] == 0.0:
            dstep[r] = 0.0
            continue
        t = tt[r]
        u = ou[r] + t * du[r]
        v = ov[r] + t * dv[r]
        w = 1.0 + t * dw[r]
        if g.trilinear:
            o = off[r]
            ss = sc[r]
            if not g.repeat and (u < 0.0 or u > 1.0 or v < 0.0 or v > 1.0):
                o = 0
                ss = e_scale
            d = trilinear(base, o, g, u, v, w) * ss
        else:
            d = box_step(base, mapval is not float, g.repeat, g.W, g.H, g.D, e_scale, off[r], sc[r], u, v, w,
                         du[r], dv[r], ru[r], rv[r], rw[r])
        tt[r] = t + d
        dstep[r] = d


cdef struct Ray:
    double u0, v0, du, dv, dw   # entry point and derivatives per unit physical length
    double ru, rv, rw           # reciprocal speeds across voxels (:func:`pool_speeds`)
    long long off               # the ray's map, as an offset into the stack
    double scale


cdef inline Ray start_ray(const Selector* sel, const real* uv0, const real* view, Py_ssize_t i,
                          double depth) noexcept nogil:
    """Ray ``i``, its map chosen; ``dw < 0`` iff it descends (else it stays at its entry point).
    Returned by value so that, assigned inside ``prange``, it is private to each thread."""
    cdef Vec3 d = unit_view(view[3 * i], view[3 * i + 1], view[3 * i + 2])
    cdef int b
    cdef Ray ray
    ray.u0 = uv0[2 * i]
    ray.v0 = uv0[2 * i + 1]
    ray.du = 0.0
    ray.dv = 0.0
    ray.dw = 0.0
    ray.off = 0
    ray.scale = 0.0
    ray.ru = 1e300  # the reciprocal speeds come later, a tile at a time (:func:`pool_speeds`)
    ray.rv = 1e300
    ray.rw = 1e300
    if d.z < 0.0:
        ray.du = d.x
        ray.dv = d.y
        ray.dw = d.z / depth
        b = choose_map(sel, d)
        ray.off = b * sel.volume
        ray.scale = sel.scales[b]
    return ray


cdef inline void write_answer(
    Py_ssize_t i, const Ray* ray, double t, bint descends, int iterations, int height_fetches,
    int map_fetches, const HeightMap* hm, real* uv_out, real* w_out, real* t_out,
    unsigned char* hit_out, int* iterations_out, int* height_fetches_out, int* map_fetches_out,
    double* ray_path, int capacity, int* recorded, int* path_len,
) noexcept nogil:
    """Store ray ``i``'s answer.  A descending ray always hits (the relief has a floor); one that
    does not descend costs one height fetch and hits iff ``h(uv0) = 1``.  ``t_out`` and the counts
    may be NULL (outputs the caller does not read: ``leave_unread``)."""
    cdef double h
    if descends:
        uv_out[2 * i] = <real>(ray.u0 + t * ray.du)
        uv_out[2 * i + 1] = <real>(ray.v0 + t * ray.dv)
        w_out[i] = <real>(1.0 + t * ray.dw)
        if t_out != NULL:  # NULL: unread (RayBuffers.unread, leave_unread)
            t_out[i] = <real>t
        hit_out[i] = 1
        if iterations_out != NULL:
            iterations_out[i] = iterations
            height_fetches_out[i] = height_fetches
            map_fetches_out[i] = map_fetches
    else:
        h = bilinear_height(hm, ray.u0, ray.v0)
        record_point(ray_path, capacity, recorded, ray.u0, ray.v0, 1.0)
        answer_level_ray(i, ray.u0, ray.v0, h, uv_out, w_out, t_out, hit_out, iterations_out,
                         height_fetches_out, map_fetches_out)
    if path_len != NULL:
        path_len[i] = recorded[0] if recorded[0] < capacity else capacity


#: Pool capacity.  The finish pool passes whenever it holds ``TILE`` rays, and between passes takes
#: at most a tile's worth, so ``2 TILE`` would do (a tile in its map phase is a pool too, holding at
#: most ``TILE``); 8 more, because arrays 4 KiB apart share the L1 cache's sets, and the pool's
#: fifteen arrays at 512 doubles each evicted one another (the map steps ran half as fast).
DEF POOL = 520


cdef struct Pool:
    # Rays in one phase of the trace (the map steps, or the finish), packed at the front (finished
    # ones swap-removed after every pass, refilled from the input and the previous phase, so the
    # passes stay full and read contiguous state), struct of arrays: entry point, derivatives per
    # unit physical length and reciprocal speeds across voxels, ``t``, the ray's map (offset,
    # scale); ``ray`` the ray's index,
    # ``steps`` its steps in this phase, ``map_fetches`` its map phase's reads, ``recorded`` its
    # recorded samples.
    double ou[POOL]
    double ov[POOL]
    double du[POOL]
    double dv[POOL]
    double dw[POOL]
    double ru[POOL]
    double rv[POOL]
    double rw[POOL]
    double tt[POOL]
    double sc[POOL]
    long long off[POOL]
    Py_ssize_t ray[POOL]
    int steps[POOL]
    int map_fetches[POOL]
    int recorded[POOL]


cdef inline void pool_add(Pool* p, int n, const Ray* ray, Py_ssize_t i, double t, int map_fetches,
                          int recorded) noexcept nogil:
    """Put ray ``i`` (at ``t``) in slot ``n`` of ``p``, its phase's step count at 0."""
    p.ou[n] = ray.u0
    p.ov[n] = ray.v0
    p.du[n] = ray.du
    p.dv[n] = ray.dv
    p.dw[n] = ray.dw
    p.ru[n] = ray.ru
    p.rv[n] = ray.rv
    p.rw[n] = ray.rw
    p.tt[n] = t
    p.sc[n] = ray.scale
    p.off[n] = ray.off
    p.ray[n] = i
    p.steps[n] = 0
    p.map_fetches[n] = map_fetches
    p.recorded[n] = recorded


cdef inline void pool_ray(const Pool* p, int k, Ray* ray) noexcept nogil:
    """Pooled ray ``k``'s fixed part."""
    ray.u0 = p.ou[k]
    ray.v0 = p.ov[k]
    ray.du = p.du[k]
    ray.dv = p.dv[k]
    ray.dw = p.dw[k]
    ray.ru = p.ru[k]
    ray.rv = p.rv[k]
    ray.rw = p.rw[k]
    ray.scale = p.sc[k]
    ray.off = p.off[k]


cdef inline void pool_move(Pool* p, int dst, int src) noexcept nogil:
    """Copy pooled ray ``src`` into slot ``dst``."""
    p.ou[dst] = p.ou[src]
    p.ov[dst] = p.ov[src]
    p.du[dst] = p.du[src]
    p.dv[dst] = p.dv[src]
    p.dw[dst] = p.dw[src]
    p.ru[dst] = p.ru[src]
    p.rv[dst] = p.rv[src]
    p.rw[dst] = p.rw[src]
    p.tt[dst] = p.tt[src]
    p.sc[dst] = p.sc[src]
    p.off[dst] = p.off[src]
    p.ray[dst] = p.ray[src]
    p.steps[dst] = p.steps[src]
    p.map_fetches[dst] = p.map_fetches[src]
    p.recorded[dst] = p.recorded[src]


cdef inline void pool_speeds(Pool* p, int n, const VolumeMap* g) noexcept nogil:
    """The reciprocal speeds across voxels of the first ``n`` pooled rays (``1 / |du W|`` and so
    on, voxels per unit ``t``; 1e300 along an axis the ray does not move along), in one loop that
    vectorises (a division a ray and axis: in the scalar set-up they cost more than the map steps
    they serve)."""
    cdef int k
    cdef double Wd = g.W, Hd = g.H, Dd = g.D, a
    for k in range(n):
        a = fabs(p.du[k] * Wd)
        p.ru[k] = 1.0 / a if a > 1e-300 else 1e300
        a = fabs(p.dv[k] * Hd)
        p.rv[k] = 1.0 / a if a > 1e-300 else 1e300
        a = fabs(p.dw[k] * Dd)
        p.rw[k] = 1.0 / a if a > 1e-300 else 1e300


cdef extern from "parallax/methods/_distance_finish.h" nogil:
    ctypedef struct parallax_finish32_ctx:
        const float* texels
        int tw, th, repeat, mw, mh, md
        float e_scale, tol_w, min_advance
    void finish_pass "parallax_finish_pass_f32"(
        const parallax_finish32_ctx* c, const void* map, int u8, int n, const float* xi, const float* yi,
        const float* xf, const float* yf, const float* w0, const float* a, const float* b, const float* dw,
        const float* ru, const float* rv, const float* rw, float* t, const long long* off, const float* scale,
        const float* dist_in, float* done)


#: Largest side, in texels or voxels, of a height map or map the single-precision finish takes: its
#: local coordinates stay exact in float well below 2^24 (``_cell_step.h``).
DEF MAX_FINISH_SIDE = 4194304


cdef struct FinishPool:
    # Rays in their finish, packed at the front like ``Pool``'s.  What the single-precision finish
    # pass reads (``parallax_finish_pass_f32``'s local coordinates: the integer texel-centre cell
    # ``xi, yi`` where the finish began, the point ``xf, yf`` in it and its ``w0``; speeds ``a, b``
    # in texels and ``dw`` in w per unit t; reciprocal speeds across voxels; ``tt``, t since the
    # start of the finish; the map's scale and offset), then, in double, what the answer needs: the
    # ray's entry point and direction and ``t0``, its t where the finish began.
    float xi[POOL]
    float yi[POOL]
    float xf[POOL]
    float yf[POOL]
    float w0[POOL]
    float a[POOL]
    float b[POOL]
    float dw[POOL]
    float ru[POOL]
    float rv[POOL]
    float rw[POOL]
    float tt[POOL]
    float sc[POOL]
    long long off[POOL]
    double u0[POOL]
    double v0[POOL]
    double du[POOL]
    double dv[POOL]
    double dwd[POOL]
    double t0[POOL]
    Py_ssize_t ray[POOL]
    int steps[POOL]
    int map_fetches[POOL]
    int recorded[POOL]


cdef inline float speed32(double r) noexcept nogil:
    """A reciprocal speed in float: 1e300 (no motion along that axis) becomes 1e30, still larger than
    any exit, and finite (0 * inf would be NaN in the box step's exits)."""
    return <float>r if r < 1e30 else 1e30


cdef inline void finish_add(FinishPool* f, int n, const Ray* ray, Py_ssize_t i, double t, int map_fetches,
                            int recorded, const HeightMap* hm) noexcept nogil:
    """Put ray ``i`` (at ``t``, where its finish begins) in slot ``n`` of ``f``: its local coordinates
    from its point in double (with ``repeat`` wrapped into the first tile), its finish step count 0."""
    cdef double u = ray.u0 + t * ray.du, v = ray.v0 + t * ray.dv, x, y, xi, yi
    if hm.repeat:
        u = u - floor(u)
        v = v - floor(v)
    x = u * hm.width - 0.5
    y = v * hm.height - 0.5
    xi = floor(x)
    yi = floor(y)
    f.xi[n] = <float>xi
    f.yi[n] = <float>yi
    f.xf[n] = <float>(x - xi)
    f.yf[n] = <float>(y - yi)
    f.w0[n] = <float>(1.0 + t * ray.dw)
    f.a[n] = <float>(ray.du * hm.width)
    f.b[n] = <float>(ray.dv * hm.height)
    f.dw[n] = <float>ray.dw
    f.ru[n] = speed32(ray.ru)
    f.rv[n] = speed32(ray.rv)
    f.rw[n] = speed32(ray.rw)
    f.tt[n] = 0.0
    f.sc[n] = <float>ray.scale
    f.off[n] = ray.off
    f.u0[n] = ray.u0
    f.v0[n] = ray.v0
    f.du[n] = ray.du
    f.dv[n] = ray.dv
    f.dwd[n] = ray.dw
    f.t0[n] = t
    f.ray[n] = i
    f.steps[n] = 0
    f.map_fetches[n] = map_fetches
    f.recorded[n] = recorded


cdef inline void finish_move(FinishPool* f, int dst, int src) noexcept nogil:
    """Copy finishing ray ``src`` into slot ``dst``."""
    f.xi[dst] = f.xi[src]
    f.yi[dst] = f.yi[src]
    f.xf[dst] = f.xf[src]
    f.yf[dst] = f.yf[src]
    f.w0[dst] = f.w0[src]
    f.a[dst] = f.a[src]
    f.b[dst] = f.b[src]
    f.dw[dst] = f.dw[src]
    f.ru[dst] = f.ru[src]
    f.rv[dst] = f.rv[src]
    f.rw[dst] = f.rw[src]
    f.tt[dst] = f.tt[src]
    f.sc[dst] = f.sc[src]
    f.off[dst] = f.off[src]
    f.u0[dst] = f.u0[src]
    f.v0[dst] = f.v0[src]
    f.du[dst] = f.du[src]
    f.dv[dst] = f.dv[src]
    f.dwd[dst] = f.dwd[src]
    f.t0[dst] = f.t0[src]
    f.ray[dst] = f.ray[src]
    f.steps[dst] = f.steps[src]
    f.map_fetches[dst] = f.map_fetches[src]
    f.recorded[dst] = f.recorded[src]


cdef inline double finish_t(const FinishPool* f, int k) noexcept nogil:
    """Finishing ray ``k``'s t (from its entry point), in double."""
    return f.t0[k] + <double>f.tt[k]


cdef inline void finish_ray(const FinishPool* f, int k, Ray* ray) noexcept nogil:
    """Finishing ray ``k``'s entry point and direction (all its answer needs)."""
    ray.u0 = f.u0[k]
    ray.v0 = f.v0[k]
    ray.du = f.du[k]
    ray.dv = f.dv[k]
    ray.dw = f.dwd[k]


cdef inline void textbook_reads(
    const mapval* m, const VolumeMap* g, const FinishPool* f, double e_scale, int n, float* dist,
) noexcept nogil:
    """The trilinear map reads of one finish step (the textbook maps), into ``dist`` (texture
    units); the safe maps' nearest reads happen inside ``finish_pass``.  With ``clamp``, a point
    outside the tile reads map 0."""
    cdef int k
    cdef double t, u, v, w
    cdef bint outside
    for k in range(n):
        t = finish_t(f, k)
        u = f.u0[k] + t * f.du[k]
        v = f.v0[k] + t * f.dv[k]
        w = 1.0 + t * f.dwd[k]
        outside = not g.repeat and (u < 0.0 or u > 1.0 or v < 0.0 or v > 1.0)
        dist[k] = <float>(trilinear(m, 0 if outside else f.off[k], g, u, v, w) * (e_scale if outside else f.sc[k]))


cdef inline void retire(const RayView* rv, const Reals* x, const Ray* ray, Py_ssize_t i, double t,
                        bint descends, int map_fetches, int finish_steps, int* recorded) noexcept nogil:
    """Write ray ``i``'s answer."""
    write_answer(i, ray, t, descends, map_fetches + finish_steps, finish_steps, map_fetches + finish_steps,
                 &rv.hm, x.uv, x.w, x.t, rv.hit, rv.iterations, rv.height_fetches, rv.map_fetches,
                 rv.path + i * rv.capacity * 3 if rv.path != NULL else NULL, rv.capacity, recorded,
                 rv.path_len)


cdef inline void record_pool(const RayView* rv, Pool* p, int k) noexcept nogil:
    """Append pool ray ``k``'s current point to its recorded path."""
    cdef double t = p.tt[k]
    if rv.path != NULL:
        record_point(rv.path + p.ray[k] * rv.capacity * 3, rv.capacity, &p.recorded[k],
                     p.ou[k] + t * p.du[k], p.ov[k] + t * p.dv[k], 1.0 + t * p.dw[k])


cdef inline void record_finish(const RayView* rv, FinishPool* f, int k) noexcept nogil:
    """Append finishing ray ``k``'s current point to its recorded path."""
    cdef double t = finish_t(f, k)
    if rv.path != NULL:
        record_point(rv.path + f.ray[k] * rv.capacity * 3, rv.capacity, &f.recorded[k],
                     f.u0[k] + t * f.du[k], f.v0[k] + t * f.dv[k], 1.0 + t * f.dwd[k])


cdef inline int pool_pass(
    const mapval* m, const VolumeMap* g, const parallax_finish32_ctx* ctx, FinishPool* f, int n, int finish,
    const RayView* rv, const Reals* x,
) noexcept nogil:
    """One finish step for the ``n`` rays of the finish pool; finished ones are answered and leave
    the pool.  Returns how many remain (packed at the front)."""
    cdef float done[POOL]
    cdef float dist[POOL]
    cdef int k, kept
    cdef Ray ray
    if rv.path != NULL:
        for k in range(n):
            record_finish(rv, f, k)
    if g.trilinear:
        textbook_reads(m, g, f, ctx.e_scale, n, dist)
    finish_pass(ctx, m, mapval is not float, n, f.xi, f.yi, f.xf, f.yf, f.w0, f.a, f.b, f.dw, f.ru, f.rv, f.rw,
                f.tt, f.off, f.sc, dist if g.trilinear else NULL, done)
    for k in range(n):
        f.steps[k] = f.steps[k] + 1
    # Finished rays leave by swap-remove, the last pooled ray taking their slot: walking down, every
    # slot above k is already settled, so a move costs one copy per finished ray, not one per ray
    # behind it.  The pool's order does not matter: no ray's arithmetic depends on another's.
    kept = n
    for k in range(n - 1, -1, -1):
        if done[k] != 0.0 or f.steps[k] >= finish:
            if done[k] != 1.0:  # the crossing, or the budget ran out after an advance
                record_finish(rv, f, k)
            finish_ray(f, k, &ray)
            retire(rv, x, &ray, f.ray[k], finish_t(f, k), True, f.map_fetches[k], f.steps[k], &f.recorded[k])
            kept = kept - 1
            if k != kept:
                finish_move(f, k, kept)
    return kept


#: Map steps a tile takes between compactions: a ray whose read was 0 stops costing after at most
#: this many more (idle) steps, and the bookkeeping runs once per this many vector passes.
DEF COMPACT_EVERY = 4


cdef inline void leave_map_phase(Pool* p, int k, int reads, FinishPool* f, int* nf, int finish, const RayView* rv,
                                 const Reals* x) noexcept nogil:
    """Tile ray ``k`` ends its map phase after ``reads`` map reads: into the finish pool ``f``, or,
    without a finish, answered where the map left it."""
    cdef Ray ray
    pool_ray(p, k, &ray)
    if finish > 0:
        finish_add(f, nf[0], &ray, p.ray[k], p.tt[k], reads, p.recorded[k], &rv.hm)
        nf[0] = nf[0] + 1
    else:
        record_pool(rv, p, k)
        retire(rv, x, &ray, p.ray[k], p.tt[k], True, reads, 0, &p.recorded[k])


cdef inline void map_phase(
    const mapval* m, const VolumeMap* g, const Selector* sel, Pool* s, int n, int map_steps, FinishPool* f,
    int* nf, int finish, const RayView* rv, const Reals* x,
) noexcept nogil:
    """The map phase of one tile's ``n`` descending rays (``s``, a pool holding the tile), which all
    start it together: at most ``map_steps`` map steps each, a read of 0 ending a ray's phase (it
    would not move again).  The steps run step-major over the tile's live rays; every
    ``COMPACT_EVERY`` steps the rays whose phase has ended leave (swap-removed), so a ray costs
    about the steps it takes, not the budget.  Every ray then goes on to the finish pool ``f``
    (room for the whole tile), or is answered.  ``live`` is 1.0 until a map read of 0 ends the
    ray's phase, ``fetches`` counts its map reads (doubles: the vectorised loops keep every lane the
    same width)."""
    cdef double live[TILE]
    cdef double fetches[TILE]
    cdef double dstep[TILE]
    cdef int k, it, done = 0, batch, kept
    cdef bint vector = g.repeat and g.small and rv.path == NULL
    for k in range(n):
        live[k] = 1.0
        fetches[k] = 0.0
    while n > 0 and done < map_steps:
        batch = COMPACT_EVERY if done + COMPACT_EVERY <= map_steps else map_steps - done
        for it in range(batch):
            if rv.path != NULL:
                for k in range(n):
                    if live[k] != 0.0:
                        record_pool(rv, s, k)
            if vector and g.trilinear:
                steps_repeat_trilinear(m, g, s.ou, s.ov, s.du, s.dv, s.dw, s.tt, s.off, s.sc, dstep, n)
            elif vector:
                steps_repeat_nearest(m, g, s.ou, s.ov, s.du, s.dv, s.dw, s.ru, s.rv, s.rw, s.tt, s.off, s.sc,
                                     dstep, n)
            else:
                steps_general(m, g, s.ou, s.ov, s.du, s.dv, s.dw, s.ru, s.rv, s.rw, s.tt, s.off, s.sc, dstep,
                              n, sel.scales[0], live)
            count_reads(live, fetches, dstep, n)
        done = done + batch
        kept = n
        for k in range(n - 1, -1, -1):
            if live[k] != 0.0 and done < map_steps:
                continue
            leave_map_phase(s, k, <int>fetches[k], f, nf, finish, rv, x)
            kept = kept - 1
            if k != kept:
                pool_move(s, k, kept)
                live[k] = live[kept]
                fetches[k] = fetches[kept]
        n = kept
    for k in range(n):  # no map steps at all (``adaptive``): every ray goes straight on
        leave_map_phase(s, k, 0, f, nf, finish, rv, x)


cdef void trace_chunk(
    const RayView* rv, const Reals* x, const mapval* base, const VolumeMap* g, const Selector* sel,
    const parallax_finish32_ctx* ctx, int map_steps, int finish, Py_ssize_t start, Py_ssize_t stop,
) noexcept nogil:
    """Rays ``start .. stop - 1``, a tile of ``TILE`` at a time: the tile's descending rays take
    their map steps together (:func:`map_phase`: step-major, a branch-free body over contiguous data
    that the compiler vectorises, gathers for the voxel reads, as ``docs/performance.md``
    measures), then join the finish pool, which advances whenever it holds a full tile's worth, so
    its passes run on full vectors of rays that still need a step."""
    cdef Pool tp  # the tile in its map phase
    cdef FinishPool fp
    cdef Ray ray
    cdef int r, count, nt, nf = 0, recorded
    cdef Py_ssize_t i, first
    first = start
    while first < stop:
        count = TILE if first + TILE <= stop else <int>(stop - first)
        nt = 0
        for r in range(count):
            i = first + r
            ray = start_ray(sel, x.uv0, x.view, i, rv.depth)
            recorded = 0
            if not (ray.dw < 0.0):
                retire(rv, x, &ray, i, 0.0, False, 0, 0, &recorded)
            else:
                pool_add(&tp, nt, &ray, i, 0.0, 0, 0)
                nt = nt + 1
        if nt > 0:
            pool_speeds(&tp, nt, g)
            map_phase(base, g, sel, &tp, nt, map_steps, &fp, &nf, finish, rv, x)
        while nf >= TILE:
            nf = pool_pass(base, g, ctx, &fp, nf, finish, rv, x)
        first = first + count
    while nf > 0:
        nf = pool_pass(base, g, ctx, &fp, nf, finish, rv, x)


cdef void distance_rays(const RayView* rv, const Reals* x, const mapval* base, const VolumeMap* g,
                        const Selector* sel, const parallax_finish32_ctx* ctx, int map_steps, int finish) noexcept:
    """Every ray of ``rv``, in chunks of 8 tiles per thread task (long enough for the finish pool to
    stay full), on ``rv.num_threads`` threads."""
    cdef Py_ssize_t n = rv.n, chunk = 8 * TILE, nchunks = (rv.n + chunk - 1) // chunk, c
    for c in prange(nchunks, nogil=True, num_threads=rv.num_threads, schedule="dynamic"):
        trace_chunk(rv, x, base, g, sel, ctx, map_steps, finish, c * chunk,
                    n if (c + 1) * chunk > n else (c + 1) * chunk)


def distance_trace(rays, heightfield, *, const mapval[:, :, :, ::1] maps, const double[::1] scales,
                   const double[:, ::1] axes, const double[::1] cos_half, bint trilinear, int iterations,
                   int finish, bint adaptive, double tolerance, int num_threads):
    """Trace every ray of ``rays`` (a ``RayBuffers``; the entry contract: ``_ray_common.pxd``), see
    the module docstring; ``maps`` .. ``trilinear``: ``_distance_common.KernelMaps``.

    ``fixed``: at most ``iterations`` map steps, then at most ``finish`` finish steps;
    ``adaptive``: at most ``iterations`` finish steps (``finish`` is ignored).
    """
    cdef KernelRays k = kernel_rays("distance_trace", rays, heightfield, num_threads)
    cdef double texel_scale = float(heightfield.texel_scale)
    if maps.shape[1] < 1 or maps.shape[2] < 1 or maps.shape[3] < 1:
        raise ValueError("distance_trace: the maps are empty")
    if not (texel_scale >= 1.0 and texel_scale < 1e300 and tolerance > 0.0):
        raise ValueError(f"distance_trace: texel_scale must be finite and >= 1, tolerance > 0, got "
                         f"{texel_scale!r}, {tolerance!r}")
    cdef int M = maps.shape[0]
    if M < 1 or scales.shape[0] != M or axes.shape[0] != M or axes.shape[1] != 3 or cos_half.shape[0] != M:
        raise ValueError("distance_trace: maps (M, D, H, W) need M scales, M axes (M, 3) and M cosines")
    if iterations < 0 or finish < 0:
        raise ValueError("distance_trace: iterations and finish must be >= 0")
    cdef const HeightMap* hm = &k.view.hm
    cdef VolumeMap g
    g.D = maps.shape[1]
    g.H = maps.shape[2]
    g.W = maps.shape[3]
    g.repeat = hm.repeat
    g.trilinear = trilinear
    cdef Selector sel
    sel.axes = &axes[0, 0]
    sel.cos_half = &cos_half[0]
    sel.scales = &scales[0]
    sel.count = M
    sel.volume = <long long>g.D * g.H * g.W
    g.small = M * sel.volume + 4 < 2147483647
    if max(hm.width, hm.height, g.W, g.H, g.D) > MAX_FINISH_SIDE:
        raise ValueError(f"distance_trace: the height map ({hm.width} x {hm.height} texels) and the maps "
                         f"({g.W} x {g.H} x {g.D} voxels) must be at most {MAX_FINISH_SIDE} a side (the "
                         f"single-precision finish)")
    cdef parallax_finish32_ctx ctx
    ctx.texels = hm.texels
    ctx.tw = hm.width
    ctx.th = hm.height
    ctx.repeat = hm.repeat
    ctx.mw = g.W
    ctx.mh = g.H
    ctx.md = g.D
    ctx.e_scale = <float>scales[0]
    ctx.tol_w = <float>(tolerance / (k.view.depth * texel_scale))  # the tolerance in w units
    ctx.min_advance = <float>(1e-7 / texel_scale)
    leave_unread(k, rays)  # NULL output pointers: write_answer skips them
    cdef int map_steps = 0 if adaptive else iterations
    cdef int finish_steps = iterations if adaptive else finish
    if k.view.f64:
        distance_rays(&k.view, &k.view.r64, &maps[0, 0, 0, 0], &g, &sel, &ctx, map_steps, finish_steps)
    else:
        distance_rays(&k.view, &k.view.r32, &maps[0, 0, 0, 0], &g, &sel, &ctx, map_steps, finish_steps)
