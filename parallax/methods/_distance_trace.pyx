# cython: language_level=3
"""The one sphere-tracing kernel of ``donnelly`` and ``refined``: only the maps differ.

Per ray (unit view ``V``, ``V.z < 0``; ``dir = (V.x, V.y, V.z / depth)`` per unit physical length):

*Map step*: ``t += dist(P(t))``, one read of the ray's map.  Safe maps are read *nearest* (the value
of the voxel box that holds the point: every value bounds the distance from anywhere in its box);
Donnelly's textbook map is read trilinearly, as his shader does.

*Finish step* (the map-independent part): one map read and one bilinear height fetch (the four
texels of the height-map cell under ``P(t)``).  Stop when the ray's height above the surface,
``(w - h(u, v)) * depth * texel_scale`` texels, is at most ``tolerance``.  Otherwise, if the ray
crosses the bilinear patch of that cell, go exactly to the crossing and stop (the ray is free up to
here, so that crossing is its first hit); if not, advance by the larger of two safe steps: the map's
distance or the exact step to where the ray leaves the cell.  Near the surface a safe map's values
fall to zero (a voxel that touches the surface reads 0) and a pure sphere tracer would stall there;
the exact in-cell step cannot pass the surface and carries the ray on, one cell at a time, until
the map's values grow again or the crossing is found.

``fixed`` (GPU style): exactly ``iterations`` map steps with no early exit and no height fetch, then
at most ``finish`` finish steps (each may end the ray early).  Rays go in tiles of ``TILE``
advanced step-major (struct-of-arrays state); for ``repeat`` without recording the map steps are
branch-free and vectorise (``steps_repeat_*``), otherwise the same arithmetic runs in scalar form
(``steps_general``).  ``adaptive``: finish steps only, at most ``iterations`` of them.

Maps: ``maps`` is ``(M, D, H, W)``: map 0 is the Euclidean map (Donnelly's, and every refined
method's fallback), maps ``1 .. M - 1`` are refined maps, each valid for the unit directions within
a cone: ``axes[b]`` (unit, physical tangent space) and ``cos_half[b]``.  A ray reads the refined
map whose axis is nearest to its direction among those whose cone holds it, else map 0; with
``clamp`` addressing a point outside the tile ``[0, 1]^2`` reads map 0 (the clamped box distances
stay safe there, a refined map's bound does not).  Every map has its ``scale`` (texture units per
stored unit).
"""

from libc.math cimport floor, ceil, sqrt, fabs, INFINITY
from cython.parallel cimport prange

from parallax._sampling cimport HeightMap, bilinear_height, clamp_index, height_map
from parallax.methods._ray_common cimport real, Vec3, unit_view, record_point

ctypedef fused mapval:
    unsigned char
    float


cdef struct VolumeMap:
    int W, H, D
    bint repeat
    bint small      # every voxel index (all maps, plus the 4-byte pad) fits a 32-bit int
    bint trilinear  # textbook maps: trilinear reads; safe maps: nearest


cdef inline double trilinear(const mapval* m, long long off, const VolumeMap* g, double u, double v, double w) noexcept nogil:
    """Trilinear read at (u, v, w) of the map starting at ``m + off``, in stored units."""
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
    cdef long long a = off + k0 * plane, b = off + k1 * plane
    cdef long long r0 = j0 * W, r1 = j1 * W
    cdef double c00 = m[a + r0 + i0] * (1.0 - fx) + m[a + r0 + i1] * fx
    cdef double c10 = m[a + r1 + i0] * (1.0 - fx) + m[a + r1 + i1] * fx
    cdef double c01 = m[b + r0 + i0] * (1.0 - fx) + m[b + r0 + i1] * fx
    cdef double c11 = m[b + r1 + i0] * (1.0 - fx) + m[b + r1 + i1] * fx
    cdef double c0 = c00 * (1.0 - fy) + c10 * fy
    cdef double c1 = c01 * (1.0 - fy) + c11 * fy
    return c0 * (1.0 - fz) + c1 * fz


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


cdef inline double nearest(const mapval* m, long long off, const VolumeMap* g, double u, double v, double w) noexcept nogil:
    """The stored value of the voxel box holding (u, v, w): repeat-wrapped (or clamped) in ``u``,
    ``v``, clamped in ``w``.  The clamps are written so that NaN lands on voxel 0, in bounds."""
    cdef double x, y, z
    if g.repeat:
        u = u - floor(u)
        v = v - floor(v)
    x = floor(u * g.W)
    y = floor(v * g.H)
    z = floor(w * g.D)
    if not (x >= 0.0):
        x = 0.0
    if x > g.W - 1:
        x = g.W - 1
    if not (y >= 0.0):
        y = 0.0
    if y > g.H - 1:
        y = g.H - 1
    if not (z >= 0.0):
        z = 0.0
    if z > g.D - 1:
        z = g.D - 1
    return fetch(m, off + (<long long>z * g.H + <long long>y) * g.W + <long long>x)


cdef inline double read_map(const mapval* m, long long off, const VolumeMap* g, double u, double v, double w) noexcept nogil:
    """One map read at (u, v, w), in stored units: nearest for safe maps, trilinear for textbook."""
    if g.trilinear:
        return trilinear(m, off, g, u, v, w)
    return nearest(m, off, g, u, v, w)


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


cdef inline void steps_repeat_nearest(
    const mapval* m, const VolumeMap* g, const double* ou, const double* ov, const double* du,
    const double* dv, const double* dw, double* tt, const long long* off, const double* sc,
    int count, int iterations,
) noexcept nogil:
    """Map steps of one tile, ``repeat``, nearest reads, no recording: :func:`nearest` written
    branch-free (clamps as compares) so that the loop over the tile vectorises (one gather)."""
    cdef int it, r
    cdef int W = g.W, H = g.H
    cdef double Wd = g.W, Hd = g.H, Dd = g.D, Wm1 = g.W - 1, Hm1 = g.H - 1, Dm1 = g.D - 1
    cdef double t, u, v, w, x, y, z
    for it in range(iterations):
        for r in range(count):
            t = tt[r]
            u = ou[r] + t * du[r]
            v = ov[r] + t * dv[r]
            w = 1.0 + t * dw[r]
            u = u - floor(u)
            v = v - floor(v)
            x = floor(u * Wd)
            y = floor(v * Hd)
            z = floor(w * Dd)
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
            tt[r] = t + fetch32(m, <int>off[r] + (<int>z * H + <int>y) * W + <int>x) * sc[r]


cdef inline void steps_repeat_trilinear(
    const mapval* m, const VolumeMap* g, const double* ou, const double* ov, const double* du,
    const double* dv, const double* dw, double* tt, const long long* off, const double* sc,
    int count, int iterations,
) noexcept nogil:
    """Map steps of one tile for the textbook maps, ``repeat``, no recording: the same arithmetic
    as :func:`trilinear`, written branch-free (wraps and clamps as min/max and integer selects) so
    that the loop over the tile vectorises, with gathers for the eight voxel reads."""
    cdef int it, r
    cdef int W = g.W, H = g.H, D = g.D
    cdef double Wd = W, Hd = H, Dd = D, Dm1 = D - 1
    # 32-bit voxel indices (the caller checks ``g.small``): gathers with 32-bit indices are
    # faster than with 64-bit ones (measured on the layered kernel's sampler: 9 %).
    cdef int plane = W * H
    cdef double t, u, v, w, x, y, z, x0, y0, z0, fx, fy, fz, c00, c10, c01, c11, c0, c1
    cdef int i0, i1, j0, j1, k0, k1, a, b, r0, r1
    for it in range(iterations):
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
            if z < 0.0:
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
            i0 = i0 + W * (i0 < 0)
            j0 = j0 + H * (j0 < 0)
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
            tt[r] = t + (c0 * (1.0 - fz) + c1 * fz) * sc[r]


cdef inline void steps_general(
    const mapval* base, const VolumeMap* g, const double* ou, const double* ov, const double* du,
    const double* dv, const double* dw, double* tt, const long long* off, const double* sc,
    int count, int iterations, double e_scale, double* path_base, int capacity, Py_ssize_t start,
) noexcept nogil:
    """Map steps of one tile, any addressing and read, with recording (the scalar form)."""
    cdef int it, r
    cdef double t, u, v, w, ss
    cdef long long o
    cdef double* rp
    for it in range(iterations):
        for r in range(count):
            t = tt[r]
            u = ou[r] + t * du[r]
            v = ov[r] + t * dv[r]
            w = 1.0 + t * dw[r]
            o = off[r]
            ss = sc[r]
            if not g.repeat and (u < 0.0 or u > 1.0 or v < 0.0 or v > 1.0):
                o = 0
                ss = e_scale
            if path_base != NULL and it < capacity:
                rp = path_base + ((start + r) * capacity + it) * 3
                rp[0] = u
                rp[1] = v
                rp[2] = w
            tt[r] = t + read_map(base, o, g, u, v, w) * ss


cdef struct Ray:
    double u0, v0, du, dv, dw   # entry point and derivatives per unit physical length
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
    does not descend costs one height fetch and hits iff ``h(uv0) = 1``."""
    cdef double h
    if descends:
        uv_out[2 * i] = <real>(ray.u0 + t * ray.du)
        uv_out[2 * i + 1] = <real>(ray.v0 + t * ray.dv)
        w_out[i] = <real>(1.0 + t * ray.dw)
        t_out[i] = <real>t
        hit_out[i] = 1
        iterations_out[i] = iterations
        height_fetches_out[i] = height_fetches
        map_fetches_out[i] = map_fetches
    else:
        h = bilinear_height(hm, ray.u0, ray.v0)
        record_point(ray_path, capacity, recorded, ray.u0, ray.v0, 1.0)
        uv_out[2 * i] = <real>ray.u0
        uv_out[2 * i + 1] = <real>ray.v0
        w_out[i] = 1.0
        t_out[i] = 0.0
        hit_out[i] = 1 if h >= 1.0 else 0
        iterations_out[i] = 1
        height_fetches_out[i] = 1
        map_fetches_out[i] = 0
    if path_len != NULL:
        path_len[i] = recorded[0] if recorded[0] < capacity else capacity


cdef struct Tile:
    # One tile's ray state, struct of arrays (``TILE`` rays): entry point, derivatives per unit
    # physical length, the ray's map (offset, scale), its ``t``, steps taken and samples recorded.
    double ou[TILE]
    double ov[TILE]
    double du[TILE]
    double dv[TILE]
    double dw[TILE]
    double tt[TILE]
    double sc[TILE]
    long long off[TILE]
    unsigned char desc[TILE]
    int steps[TILE]
    int recorded[TILE]


cdef struct Going:
    # The rays of a tile still in their finish, packed at the front (compacted after every pass,
    # so the passes read contiguous state and vectorise): ray state as in ``Tile``, ``tile_index``
    # the ray's slot in its tile.
    double ou[TILE]
    double ov[TILE]
    double du[TILE]
    double dv[TILE]
    double dw[TILE]
    double tt[TILE]
    double sc[TILE]
    long long off[TILE]
    int tile_index[TILE]


cdef extern from "parallax/methods/_distance_finish.h" nogil:
    ctypedef struct parallax_finish_ctx:
        const float* texels
        int tw, th, repeat, mw, mh, md
        double e_scale, tol_w, min_advance
    void finish_pass "parallax_finish_pass"(
        const parallax_finish_ctx* c, const void* map, int u8, int n, const double* ou,
        const double* ov, const double* du, const double* dv, const double* dw, double* t,
        const long long* off, const double* scale, const double* dist_in, double* done)


cdef inline void textbook_reads(
    const mapval* m, const VolumeMap* g, const Going* s, double e_scale, int n, double* dist,
) noexcept nogil:
    """The trilinear map reads of one finish step (the textbook maps), into ``dist`` (texture
    units); the safe maps' nearest reads happen inside ``finish_pass``.  With ``clamp``, a point
    outside the tile reads map 0."""
    cdef int k
    cdef double t, u, v, w
    cdef bint outside
    for k in range(n):
        t = s.tt[k]
        u = s.ou[k] + t * s.du[k]
        v = s.ov[k] + t * s.dv[k]
        w = 1.0 + t * s.dw[k]
        outside = not g.repeat and (u < 0.0 or u > 1.0 or v < 0.0 or v > 1.0)
        dist[k] = trilinear(m, 0 if outside else s.off[k], g, u, v, w) * (e_scale if outside else s.sc[k])


cdef inline void record_at(Tile* s, int r, double t, double* tile_path, int capacity) noexcept nogil:
    """Append ray ``r``'s point at ``t`` to its recorded path (``tile_path``: the tile's first row)."""
    if tile_path != NULL:
        record_point(tile_path + <Py_ssize_t>r * capacity * 3, capacity, &s.recorded[r],
                     s.ou[r] + t * s.du[r], s.ov[r] + t * s.dv[r], 1.0 + t * s.dw[r])


cdef inline void finish_tile(
    const mapval* m, const VolumeMap* g, const HeightMap* hm, Tile* s, int count, int max_steps,
    double e_scale, double tol_w, double min_advance, double* tile_path, int capacity,
) noexcept nogil:
    """At most ``max_steps`` finish steps for every descending ray of a tile.  The rays still going
    are packed at the front of ``Going`` and re-packed after each pass, so a pass costs only those
    rays and reads contiguous state."""
    cdef Going c
    cdef double done[TILE]
    cdef double dist[TILE]
    cdef int n = 0, k, r, kept, it
    cdef parallax_finish_ctx ctx
    ctx.texels = hm.texels
    ctx.tw = hm.width
    ctx.th = hm.height
    ctx.repeat = hm.repeat
    ctx.mw = g.W
    ctx.mh = g.H
    ctx.md = g.D
    ctx.e_scale = e_scale
    ctx.tol_w = tol_w
    ctx.min_advance = min_advance
    for r in range(count):
        if s.desc[r]:
            c.ou[n] = s.ou[r]
            c.ov[n] = s.ov[r]
            c.du[n] = s.du[r]
            c.dv[n] = s.dv[r]
            c.dw[n] = s.dw[r]
            c.tt[n] = s.tt[r]
            c.sc[n] = s.sc[r]
            c.off[n] = s.off[r]
            c.tile_index[n] = r
            n = n + 1
    for it in range(max_steps):
        if n == 0:
            break
        if tile_path != NULL:
            for k in range(n):
                record_at(s, c.tile_index[k], c.tt[k], tile_path, capacity)
        if g.trilinear:
            textbook_reads(m, g, &c, e_scale, n, dist)
        finish_pass(&ctx, m, mapval is not float, n, c.ou, c.ov, c.du, c.dv, c.dw, c.tt, c.off, c.sc,
                    dist if g.trilinear else NULL, done)
        kept = 0
        for k in range(n):
            if done[k]:
                r = c.tile_index[k]
                s.tt[r] = c.tt[k]
                s.steps[r] = it + 1
                if done[k] == 2:
                    record_at(s, r, c.tt[k], tile_path, capacity)
            else:
                c.ou[kept] = c.ou[k]
                c.ov[kept] = c.ov[k]
                c.du[kept] = c.du[k]
                c.dv[kept] = c.dv[k]
                c.dw[kept] = c.dw[k]
                c.tt[kept] = c.tt[k]
                c.sc[kept] = c.sc[k]
                c.off[kept] = c.off[k]
                c.tile_index[kept] = c.tile_index[k]
                kept = kept + 1
        n = kept
    for k in range(n):  # the budget ran out after an advance: the answer is where the ray is
        r = c.tile_index[k]
        s.tt[r] = c.tt[k]
        s.steps[r] = max_steps
        record_at(s, r, c.tt[k], tile_path, capacity)


cdef void trace_tile(
    const real* uv0, const real* view, real* uv_out, real* w_out, real* t_out, unsigned char* hit_out,
    int* iterations_out, int* height_fetches_out, int* map_fetches_out,
    const HeightMap* hm, const mapval* base, const VolumeMap* g, const Selector* sel,
    double depth, int map_steps, int finish, double tol_w, double min_advance,
    double* path_base, int capacity, int* path_len, Py_ssize_t start, int count,
) noexcept nogil:
    """Rays ``start .. start + count - 1`` (count <= TILE): ``map_steps`` map steps, then at most
    ``finish`` finish steps (``adaptive``: no map steps, ``finish = iterations``).

    The map steps run step-major over the tile's state (struct of arrays): a branch-free body over
    contiguous data that the compiler vectorises (gathers for the voxel reads), as
    ``docs/performance.md`` measures; the finish the same way, on the rays still going.
    """
    cdef Tile s
    cdef Ray ray
    cdef int r
    cdef Py_ssize_t i
    cdef double* tile_path = path_base + start * capacity * 3 if path_base != NULL else NULL
    for r in range(count):
        ray = start_ray(sel, uv0, view, start + r, depth)
        s.desc[r] = ray.dw < 0.0
        s.ou[r] = ray.u0
        s.ov[r] = ray.v0
        s.du[r] = ray.du  # a ray that does not descend idles at its entry point
        s.dv[r] = ray.dv
        s.dw[r] = ray.dw
        s.off[r] = ray.off
        s.sc[r] = ray.scale
        s.tt[r] = 0.0
        s.steps[r] = 0
        s.recorded[r] = 0
    if map_steps > 0:
        if g.repeat and g.small and path_base == NULL:
            if g.trilinear:
                steps_repeat_trilinear(base, g, s.ou, s.ov, s.du, s.dv, s.dw, s.tt, s.off, s.sc, count, map_steps)
            else:
                steps_repeat_nearest(base, g, s.ou, s.ov, s.du, s.dv, s.dw, s.tt, s.off, s.sc, count, map_steps)
        else:
            steps_general(base, g, s.ou, s.ov, s.du, s.dv, s.dw, s.tt, s.off, s.sc, count, map_steps,
                          sel.scales[0], path_base, capacity, start)
            for r in range(count):
                s.recorded[r] = map_steps if s.desc[r] else 0
    finish_tile(base, g, hm, &s, count, finish, sel.scales[0], tol_w, min_advance, tile_path, capacity)
    for r in range(count):
        i = start + r
        ray.u0 = s.ou[r]
        ray.v0 = s.ov[r]
        ray.du = s.du[r]
        ray.dv = s.dv[r]
        ray.dw = s.dw[r]
        write_answer(i, &ray, s.tt[r], s.desc[r], map_steps + s.steps[r], s.steps[r], map_steps + s.steps[r],
                     hm, uv_out, w_out, t_out, hit_out, iterations_out, height_fetches_out,
                     map_fetches_out, tile_path + <Py_ssize_t>r * capacity * 3 if tile_path != NULL else NULL,
                     capacity, &s.recorded[r], path_len)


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
    const mapval[:, :, :, ::1] maps,
    const double[::1] scales,
    const double[:, ::1] axes,
    const double[::1] cos_half,
    bint trilinear,
    int iterations,
    int finish,
    bint adaptive,
    double tolerance,
    double[:, :, ::1] path,
    int[::1] path_len,
    int num_threads,
):
    """Trace every ray (see the module docstring); fills the output arrays in place.

    ``fixed``: ``iterations`` map steps then at most ``finish`` finish steps; ``adaptive``: at most
    ``iterations`` finish steps (``finish`` is ignored).
    """
    cdef Py_ssize_t n = uv0.shape[0]
    cdef HeightMap hm = height_map(heights, repeat)
    cdef int M = maps.shape[0]
    if M < 1 or scales.shape[0] != M or axes.shape[0] != M or axes.shape[1] != 3 or cos_half.shape[0] != M:
        raise ValueError("distance_trace: maps (M, D, H, W) need M scales, M axes (M, 3) and M cosines")
    if iterations < 0 or finish < 0:
        raise ValueError("distance_trace: iterations and finish must be >= 0")
    cdef VolumeMap g
    g.D = maps.shape[1]
    g.H = maps.shape[2]
    g.W = maps.shape[3]
    g.repeat = repeat
    g.trilinear = trilinear
    cdef Selector sel
    sel.axes = &axes[0, 0]
    sel.cos_half = &cos_half[0]
    sel.scales = &scales[0]
    sel.count = M
    sel.volume = <long long>g.D * g.H * g.W
    g.small = M * sel.volume + 4 < 2147483647
    cdef const mapval* base = &maps[0, 0, 0, 0]
    cdef bint recording = path is not None
    cdef int capacity = path.shape[1] if recording else 0
    cdef double* path_base = &path[0, 0, 0] if recording and n > 0 else NULL
    cdef double tol_w = tolerance / (depth * texel_scale)  # tolerance in w units
    cdef double min_advance = 1e-7 / texel_scale
    cdef Py_ssize_t ntiles = (n + TILE - 1) // TILE, tile
    cdef int* path_len_ptr = &path_len[0] if recording and n > 0 else NULL
    cdef int map_steps = 0 if adaptive else iterations
    cdef int finish_steps = iterations if adaptive else finish
    if n == 0:
        return
    for tile in prange(ntiles, nogil=True, num_threads=num_threads, schedule="dynamic", chunksize=4):
        trace_tile(
            &uv0[0, 0], &view[0, 0], &uv_out[0, 0], &w_out[0], &t_out[0], &hit_out[0],
            &iterations_out[0], &height_fetches_out[0], &map_fetches_out[0],
            &hm, base, &g, &sel, depth, map_steps, finish_steps, tol_w, min_advance,
            path_base, capacity, path_len_ptr, tile * TILE,
            TILE if (tile + 1) * TILE <= n else <int>(n - tile * TILE),
        )
