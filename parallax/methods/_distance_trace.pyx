# cython: language_level=3
"""The one sphere-tracing kernel of ``donnelly`` and ``refined``: only the maps differ.

Per ray (unit view ``V``, ``V.z < 0``; ``dir = (V.x, V.y, V.z / depth)`` per unit physical length):

*Map step*: one read of the ray's map.  Safe maps are read *nearest*: the value ``L`` of the voxel
box that holds the point bounds the free distance of every ray (of the map's directions) from
*anywhere* in its box.  So when ``L > 0`` the box holds no solid, and the ray goes to where it leaves
the box and then ``L`` further: ``t += exit + L`` (the *box step*, ``parallax_box_step_f32`` in
``_distance_finish.h``; ``exit`` the distance along the ray to the box's boundary).  A read of 0
does not move the ray.  (Stepping by ``L`` alone, a ray in a large voxel with a small value takes
many equal steps inside the same voxel before it leaves it; the box step crosses it at once.)
Donnelly's textbook map is read trilinearly and steps ``t += dist(P(t))``, as his shader does.

*Finish step* (the map-independent part): one map read, one bilinear height fetch (the four
texels of the height-map cell under ``P(t)``) and one read of the cell's block maximum (the largest
texel over its block of ``2 x 2`` cells: ``_distance_common.finish_block_maxima``).  Stop when the ray's
height above the surface, ``(w - h(u, v)) * depth * texel_scale`` texels, is at most ``tolerance``.
Otherwise, if the ray crosses the bilinear patch of that cell, go exactly to the crossing and stop
(the ray is free up to here, so that crossing is its first hit); if not, advance by the largest of
three safe steps: the map's box step (the textbook map: its distance), the block step (to where the
ray leaves the block or comes down to its maximum: ``parallax_block_step_f32``) or the exact step to
where the ray leaves the cell.  Near the surface a safe map's values fall to zero (a voxel that
touches the surface reads 0) and a pure sphere tracer would stall there; the block step takes the
ray down to flat ground in one step, and the exact in-cell step cannot pass the surface and carries
the ray on, one cell at a time, until the map's values grow again or the crossing is found.

``fixed`` (GPU style): at most ``iterations`` map steps, no height fetch (a read of 0 ends them: the
ray would not move again, so a longer budget gives the same answer), then at most ``finish`` finish
steps (each may end the ray early).  ``adaptive``: finish steps only, at most ``iterations``.

Shape: chunks of rays per thread task, a tile of ``TILE`` at a time.  A tile's descending rays take
their map steps together, step-major over struct-of-arrays state (:func:`map_phase`); every
``COMPACT_EVERY`` steps the rays whose map phase has ended leave the tile, so a ray that reads 0
after 5 of its 16 steps costs about 8, not 16.  The rays then join the thread's finish pool, which
takes one finish step for all of its rays whenever it holds a tile's worth and re-packs after each
(finished rays swap-removed), so the finish passes run on full vectors.  Both passes are C loops
(``_distance_finish.h``), branch-free, vectorised with gathers; the box step's divisions are
replaced by the rays' reciprocal speeds, computed a tile at a time.  They compute in single
precision, sixteen rays to a vector: the ray is kept in coordinates local to its entry point
(``Pool``), so a float's rounding moves it by a few float spacings of the distance it has
travelled, and the box step lowers every map value by a margin that covers that (1e-3 texel on a
1024-texel map; ``parallax_box_step_f32``).  Answers are written in double from the entry point.
No ray's arithmetic depends on another's: every output is the same for any thread count.

Maps: ``maps`` is ``(M, D, H, W)``: map 0 is the Euclidean map (Donnelly's, and every refined
method's fallback), maps ``1 .. M - 1`` are refined maps, each valid for the unit directions within
a cone: ``axes[b]`` (unit, physical tangent space) and ``cos_half[b]``.  A ray reads the refined
map whose axis is nearest to its direction among those whose cone holds it, else map 0; with
``clamp`` addressing a point outside the tile ``[0, 1]^2`` reads map 0 (the clamped box distances
stay safe there, a refined map's bound does not).  Every map has its ``scale`` (texture units per
stored unit).
"""

from libc.math cimport floor
from cython.parallel cimport prange

from parallax._sampling cimport HeightMap, bilinear_height
from parallax.methods._ray_common cimport (real, Reals, RayView, KernelRays, kernel_rays, leave_unread, Vec3,
                                           unit_view, plain_unit_view, record_point, answer_hit, answer_level_ray)

ctypedef fused mapval:
    unsigned char
    float


cdef struct Selector:
    const double* axes      # (M, 3) unit cone axes, physical tangent space; row 0 (map 0) unused
    const double* cos_half  # (M,) cosine of each cone's half-angle
    const double* scales    # (M,) texture units per stored unit
    int count               # M
    long long volume        # voxels per map


DEF TILE = 256

#: Largest side, in texels or voxels, of a height map or map the single-precision tracer takes: its
#: integer cell coordinates stay exact in float (below 2^24) with room to spare.
DEF MAX_SIDE = 4194304


cdef struct Ray:
    double u0, v0, du, dv, dw   # entry point and derivatives per unit physical length (an answer's)


cdef struct Directions:
    # The unit views of one chunk's rays, in double (``chunk_directions``): for the answers, which
    # the pool's float state would round.  Ray ``i``'s is at ``i - start``.
    double* x
    double* y
    double* z
    Py_ssize_t start


cdef inline void chunk_directions(const Reals* x, Directions* dirs, Py_ssize_t first, int count) noexcept nogil:
    """The unit views of rays ``first .. first + count - 1``, in one loop that vectorises
    (``plain_unit_view``), then :func:`unit_view` for the few it marks."""
    cdef int r, c
    cdef Py_ssize_t i
    cdef Vec3 d
    for r in range(count):
        i = first + r
        c = <int>(i - dirs.start)
        d = plain_unit_view(x.view[3 * i], x.view[3 * i + 1], x.view[3 * i + 2])
        dirs.x[c] = d.x
        dirs.y[c] = d.y
        dirs.z[c] = d.z
    for r in range(count):
        i = first + r
        c = <int>(i - dirs.start)
        if dirs.z[c] != dirs.z[c]:  # marked: a tiny, huge or non-finite view
            d = unit_view(x.view[3 * i], x.view[3 * i + 1], x.view[3 * i + 2])
            dirs.x[c] = d.x
            dirs.y[c] = d.y
            dirs.z[c] = d.z


cdef inline Vec3 direction(const Directions* dirs, Py_ssize_t i) noexcept nogil:
    cdef Vec3 d
    cdef int c = <int>(i - dirs.start)
    d.x = dirs.x[c]
    d.y = dirs.y[c]
    d.z = dirs.z[c]
    return d


cdef inline void write_answer(
    Py_ssize_t i, const Ray* ray, double t, bint descends, int iterations, int height_fetches,
    int map_fetches, const HeightMap* hm, real* uv_out, real* w_out, real* t_out,
    unsigned char* hit_out, int* iterations_out, int* height_fetches_out, int* map_fetches_out,
    double* ray_path, int capacity, int* recorded, int* path_len,
) noexcept nogil:
    """Store ray ``i``'s answer.  A descending ray always hits (the relief has a floor); one that
    does not descend costs one height fetch and hits iff ``h(uv0) = 1``.  ``w_out``, ``t_out``,
    ``hit_out`` and the counts may be NULL (outputs the caller does not read: ``leave_unread``)."""
    cdef double h
    if descends:
        answer_hit(i, ray.u0 + t * ray.du, ray.v0 + t * ray.dv, 1.0 + t * ray.dw, t, iterations, height_fetches,
                   map_fetches, uv_out, w_out, t_out, hit_out, iterations_out, height_fetches_out, map_fetches_out)
    else:
        h = bilinear_height(hm, ray.u0, ray.v0)
        record_point(ray_path, capacity, recorded, ray.u0, ray.v0, 1.0)
        answer_level_ray(i, ray.u0, ray.v0, h, uv_out, w_out, t_out, hit_out, iterations_out,
                         height_fetches_out, map_fetches_out)
    if path_len != NULL:
        path_len[i] = recorded[0] if recorded[0] < capacity else capacity


#: Pool capacity.  The finish pool passes whenever it holds ``TILE`` rays, and between passes takes
#: at most a tile's worth, so ``2 TILE`` would do (a tile in its map phase is a pool too, holding at
#: most ``TILE``); 8 more, because arrays 4 KiB apart share the L1 cache's sets (when the pool held
#: doubles, its arrays of 512 evicted one another and the map steps ran half as fast).
DEF POOL = 520


cdef struct Pool:
    # Rays in one phase of the trace (the map steps, or the finish), packed at the front (finished
    # ones swap-removed after every pass, refilled from the input and the previous phase, so the
    # passes stay full and read contiguous state), struct of arrays, in the single-precision form
    # ``_distance_finish.h`` describes (``parallax_trace32_ctx``): the entry point's integer cell
    # ``xi, yi`` and its place ``xf, yf`` in it, the speeds ``a, b`` (texels) and ``dw`` (w) per
    # unit t, the reciprocal speeds across voxels ``ru, rv, rw``, ``t``, the ray's map (``off``,
    # ``sc``); ``ray`` the ray's index, ``steps`` its finish steps, ``map_fetches`` its map phase's
    # reads, ``recorded`` its recorded samples.
    float xi[POOL]
    float yi[POOL]
    float xf[POOL]
    float yf[POOL]
    float a[POOL]
    float b[POOL]
    float dw[POOL]
    float ru[POOL]
    float rv[POOL]
    float rw[POOL]
    float tt[POOL]
    float sc[POOL]
    long long off[POOL]
    Py_ssize_t ray[POOL]
    int steps[POOL]
    int map_fetches[POOL]
    int recorded[POOL]


cdef inline void pool_copy(const Pool* p, int k, Pool* q, int n) noexcept nogil:
    """Copy ray ``k`` of ``p`` into slot ``n`` of ``q``."""
    q.xi[n] = p.xi[k]
    q.yi[n] = p.yi[k]
    q.xf[n] = p.xf[k]
    q.yf[n] = p.yf[k]
    q.a[n] = p.a[k]
    q.b[n] = p.b[k]
    q.dw[n] = p.dw[k]
    q.ru[n] = p.ru[k]
    q.rv[n] = p.rv[k]
    q.rw[n] = p.rw[k]
    q.tt[n] = p.tt[k]
    q.sc[n] = p.sc[k]
    q.off[n] = p.off[k]
    q.ray[n] = p.ray[k]
    q.steps[n] = p.steps[k]
    q.map_fetches[n] = p.map_fetches[k]
    q.recorded[n] = p.recorded[k]


cdef inline void pool_move(Pool* p, int dst, int src) noexcept nogil:
    """Copy pooled ray ``src`` into slot ``dst``."""
    pool_copy(p, src, p, dst)


cdef inline void pool_answer_ray(const RayView* rv, const Reals* x, const Directions* dirs, const Pool* p, int k,
                                 Ray* ray) noexcept nogil:
    """Pooled ray ``k``'s entry point and direction in double, from its input (the pool holds them
    rounded to float): so that its answer is a point of its ray to double rounding."""
    cdef Py_ssize_t i = p.ray[k]
    cdef Vec3 d = direction(dirs, i)
    ray.u0 = x.uv0[2 * i]
    ray.v0 = x.uv0[2 * i + 1]
    ray.du = d.x
    ray.dv = d.y
    ray.dw = d.z / rv.depth


cdef extern from "parallax/methods/_distance_finish.h" nogil:
    ctypedef struct parallax_trace32_ctx:
        const float* texels
        int tw, th, repeat, mw, mh, md
        float e_scale, tol_w, min_advance
        const float* block_max
        int bw, block_shift
        float cells_x, cells_y
    void map_pass "parallax_map_pass_f32"(
        const parallax_trace32_ctx* c, const void* map, int u8, int trilinear, int n, const float* xi,
        const float* yi, const float* xf, const float* yf, const float* a, const float* b, const float* dw,
        const float* ru, const float* rv, const float* rw, float* t, const long long* off, const float* scale,
        float* dstep)
    void finish_pass "parallax_finish_pass_f32"(
        const parallax_trace32_ctx* c, const void* map, int u8, int trilinear, int n, const float* xi,
        const float* yi, const float* xf, const float* yf, const float* a, const float* b, const float* dw,
        const float* ru, const float* rv, const float* rw, float* t, const long long* off, const float* scale,
        float* done)
    void tile_load "parallax_tile_load_f32"(
        const parallax_trace32_ctx* c, int n, double depth, float scale0, const double* u0, const double* v0,
        const double* dx, const double* dy, const double* dz, float* xi, float* yi, float* xf, float* yf,
        float* a, float* b, float* dw, float* ru, float* rv, float* rw, float* t, float* scale, long long* off)
    void choose_maps "parallax_choose_maps"(
        int n, int count, const double* axes, const double* cos_half, const double* scales, long long volume,
        const double* dx, const double* dy, const double* dz, double* best_c, int* best, long long* off,
        float* scale)


cdef inline void retire(const RayView* rv, const Reals* x, const Ray* ray, Py_ssize_t i, double t,
                        bint descends, int map_fetches, int finish_steps, int* recorded) noexcept nogil:
    """Write ray ``i``'s answer: ``map_fetches`` map steps and ``finish_steps`` finish steps, each of
    which read the map, the four texels of a height cell and the cell's block maximum (counted with
    the map reads: baked data of the method's own, one value read nearest)."""
    write_answer(i, ray, t, descends, map_fetches + finish_steps, finish_steps, map_fetches + 2 * finish_steps,
                 &rv.hm, x.uv, x.w, x.t, rv.hit, rv.iterations, rv.height_fetches, rv.map_fetches,
                 rv.path + i * rv.capacity * 3 if rv.path != NULL else NULL, rv.capacity, recorded,
                 rv.path_len)


cdef inline void retire_pooled(const RayView* rv, const Reals* x, const Directions* dirs, Pool* p, int k) noexcept nogil:
    """Write pooled ray ``k``'s answer where it stands."""
    cdef Ray ray
    pool_answer_ray(rv, x, dirs, p, k, &ray)
    retire(rv, x, &ray, p.ray[k], p.tt[k], True, p.map_fetches[k], p.steps[k], &p.recorded[k])


cdef inline void record_pool(const RayView* rv, const Reals* x, const Directions* dirs, Pool* p, int k) noexcept nogil:
    """Append pool ray ``k``'s current point to its recorded path."""
    cdef Ray ray
    cdef double t = p.tt[k]
    if rv.path != NULL:
        pool_answer_ray(rv, x, dirs, p, k, &ray)
        record_point(rv.path + p.ray[k] * rv.capacity * 3, rv.capacity, &p.recorded[k],
                     ray.u0 + t * ray.du, ray.v0 + t * ray.dv, 1.0 + t * ray.dw)


cdef inline int pool_pass(
    const mapval* m, bint trilinear, const parallax_trace32_ctx* ctx, Pool* p, int n, int finish,
    const RayView* rv, const Reals* x, const Directions* dirs,
) noexcept nogil:
    """One finish step for the ``n`` rays of the finish pool; finished ones are answered and leave
    the pool.  Returns how many remain (packed at the front)."""
    cdef float done[POOL]
    cdef int gone[POOL]
    cdef int j, k, kept, leaving = 0
    if rv.path != NULL:
        for k in range(n):
            record_pool(rv, x, dirs, p, k)
    finish_pass(ctx, m, mapval is not float, trilinear, n, p.xi, p.yi, p.xf, p.yf, p.a, p.b, p.dw, p.ru, p.rv,
                p.rw, p.tt, p.off, p.sc, done)
    for k in range(n):
        p.steps[k] = p.steps[k] + 1
    for k in range(n):  # the finished rays, listed without a branch (which rays end is data)
        gone[leaving] = k
        leaving = leaving + ((done[k] != 0.0) | (p.steps[k] >= finish))
    # Finished rays leave by swap-remove, the last pooled ray taking their slot: walking down, every
    # slot above k is already settled, so a move costs one copy per finished ray, not one per ray
    # behind it.  The pool's order does not matter: no ray's arithmetic depends on another's.
    kept = n
    for j in range(leaving - 1, -1, -1):
        k = gone[j]
        if rv.path != NULL and done[k] != 1.0:  # the crossing, or the budget ran out after an advance
            record_pool(rv, x, dirs, p, k)
        retire_pooled(rv, x, dirs, p, k)
        kept = kept - 1
        if k != kept:
            pool_move(p, k, kept)
    return kept


cdef inline void count_reads(float* live, float* fetches, const float* dstep, int count) noexcept nogil:
    """After a map step: count the read of every ray still in its map phase, and end the phase of a
    ray that read 0 (it would not move again; a ray whose phase has ended reads 0 again where it
    stands)."""
    cdef int r
    for r in range(count):
        fetches[r] = fetches[r] + live[r]
        live[r] = live[r] if dstep[r] > 0.0 else 0.0


#: Map steps a tile takes between compactions: a ray whose read was 0 stops costing after at most
#: this many more (idle) steps, and the bookkeeping runs once per this many vector passes.
DEF COMPACT_EVERY = 4


cdef inline void leave_map_phase(Pool* p, int k, int reads, Pool* f, int* nf, int finish, const RayView* rv,
                                 const Reals* x, const Directions* dirs) noexcept nogil:
    """Tile ray ``k`` ends its map phase after ``reads`` map reads: into the finish pool ``f``, or,
    without a finish, answered where the map left it."""
    p.map_fetches[k] = reads
    if finish > 0:
        pool_copy(p, k, f, nf[0])
        nf[0] = nf[0] + 1
    else:
        record_pool(rv, x, dirs, p, k)
        retire_pooled(rv, x, dirs, p, k)


cdef inline void map_phase(
    const mapval* m, bint trilinear, const parallax_trace32_ctx* ctx, Pool* s, int n, int map_steps, Pool* f,
    int* nf, int finish, const RayView* rv, const Reals* x, const Directions* dirs,
) noexcept nogil:
    """The map phase of one tile's ``n`` descending rays (``s``, a pool holding the tile), which all
    start it together: at most ``map_steps`` map steps each, a read of 0 ending a ray's phase (it
    would not move again).  The steps run step-major over the tile's live rays; every
    ``COMPACT_EVERY`` steps the rays whose phase has ended leave (swap-removed), so a ray costs
    about the steps it takes, not the budget.  Every ray then goes on to the finish pool ``f``
    (room for the whole tile), or is answered.  ``live`` is 1.0 until a map read of 0 ends the
    ray's phase, ``fetches`` counts its map reads (floats: the vectorised loops keep every lane the
    same width)."""
    cdef float live[TILE]
    cdef float fetches[TILE]
    cdef float dstep[TILE]
    cdef int k, it, done = 0, batch, kept
    for k in range(n):
        live[k] = 1.0
        fetches[k] = 0.0
    while n > 0 and done < map_steps:
        batch = COMPACT_EVERY if done + COMPACT_EVERY <= map_steps else map_steps - done
        for it in range(batch):
            if rv.path != NULL:
                for k in range(n):
                    if live[k] != 0.0:
                        record_pool(rv, x, dirs, s, k)
            map_pass(ctx, m, mapval is not float, trilinear, n, s.xi, s.yi, s.xf, s.yf, s.a, s.b, s.dw, s.ru,
                     s.rv, s.rw, s.tt, s.off, s.sc, dstep)
            count_reads(live, fetches, dstep, n)
        done = done + batch
        kept = n
        for k in range(n - 1, -1, -1):
            if live[k] != 0.0 and done < map_steps:
                continue
            leave_map_phase(s, k, <int>fetches[k], f, nf, finish, rv, x, dirs)
            kept = kept - 1
            if k != kept:
                pool_move(s, k, kept)
                live[k] = live[kept]
                fetches[k] = fetches[kept]
        n = kept
    for k in range(n):  # no map steps at all (``adaptive``): every ray goes straight on
        leave_map_phase(s, k, 0, f, nf, finish, rv, x, dirs)


DEF CHUNK = 2048  # rays per thread task: 8 tiles, long enough for the finish pool to stay full


cdef void trace_chunk(
    const RayView* rv, const Reals* x, const mapval* base, bint trilinear, const Selector* sel,
    const parallax_trace32_ctx* ctx, int map_steps, int finish, Py_ssize_t start, Py_ssize_t stop,
) noexcept nogil:
    """Rays ``start .. stop - 1`` (at most ``CHUNK``), a tile of ``TILE`` at a time: the tile's
    descending rays take their map steps together (:func:`map_phase`), then join the finish pool,
    which advances whenever it holds a full tile's worth, so its passes run on full vectors of rays
    that still need a step."""
    cdef Pool tp  # the tile in its map phase
    cdef Pool fp  # the finish pool
    cdef double dx[CHUNK]
    cdef double dy[CHUNK]
    cdef double dz[CHUNK]
    cdef Directions dirs
    cdef Ray level  # a ray that does not descend
    cdef double u0[TILE]
    cdef double v0[TILE]
    cdef double sx[TILE]
    cdef double sy[TILE]
    cdef double sz[TILE]
    cdef const double* tx
    cdef const double* ty
    cdef const double* tz
    cdef double best_c[TILE]
    cdef int best[TILE]
    cdef int r, count, nt, nf = 0, recorded, c0
    cdef Py_ssize_t i, first
    dirs.x = dx
    dirs.y = dy
    dirs.z = dz
    dirs.start = start
    level.du = 0.0
    level.dv = 0.0
    level.dw = 0.0
    first = start
    while first < stop:
        count = TILE if first + TILE <= stop else <int>(stop - first)
        chunk_directions(x, &dirs, first, count)
        c0 = <int>(first - start)
        nt = 0
        for r in range(count):
            nt = nt + (dz[c0 + r] < 0.0)
        if nt == count:  # every ray descends (the rule in a frame): a loop that vectorises
            for r in range(count):
                u0[r] = x.uv0[2 * (first + r)]
                v0[r] = x.uv0[2 * (first + r) + 1]
                tp.ray[r] = first + r
            tx = dx + c0
            ty = dy + c0
            tz = dz + c0
        else:  # the descending rays to the front; the others are answered where they enter
            nt = 0
            for r in range(count):
                i = first + r
                if dz[c0 + r] < 0.0:
                    u0[nt] = x.uv0[2 * i]
                    v0[nt] = x.uv0[2 * i + 1]
                    sx[nt] = dx[c0 + r]
                    sy[nt] = dy[c0 + r]
                    sz[nt] = dz[c0 + r]
                    tp.ray[nt] = i
                    nt = nt + 1
                else:
                    level.u0 = x.uv0[2 * i]
                    level.v0 = x.uv0[2 * i + 1]
                    recorded = 0
                    retire(rv, x, &level, i, 0.0, False, 0, 0, &recorded)
            tx = sx
            ty = sy
            tz = sz
        for r in range(nt):
            tp.steps[r] = 0
            tp.map_fetches[r] = 0
            tp.recorded[r] = 0
        tile_load(ctx, nt, rv.depth, <float>sel.scales[0], u0, v0, tx, ty, tz, tp.xi, tp.yi, tp.xf, tp.yf, tp.a, tp.b,
                  tp.dw, tp.ru, tp.rv, tp.rw, tp.tt, tp.sc, tp.off)
        if sel.count > 1:  # the refined maps: each ray's own
            choose_maps(nt, sel.count, sel.axes, sel.cos_half, sel.scales, sel.volume, tx, ty, tz, best_c, best,
                        tp.off, tp.sc)
        if nt > 0:
            map_phase(base, trilinear, ctx, &tp, nt, map_steps, &fp, &nf, finish, rv, x, &dirs)
        while nf >= TILE:
            nf = pool_pass(base, trilinear, ctx, &fp, nf, finish, rv, x, &dirs)
        first = first + count
    while nf > 0:
        nf = pool_pass(base, trilinear, ctx, &fp, nf, finish, rv, x, &dirs)


cdef void distance_rays(const RayView* rv, const Reals* x, const mapval* base, bint trilinear, const Selector* sel,
                        const parallax_trace32_ctx* ctx, int map_steps, int finish) noexcept:
    """Every ray of ``rv``, in chunks of ``CHUNK`` per thread task, on ``rv.num_threads`` threads."""
    cdef Py_ssize_t n = rv.n, chunk = CHUNK, nchunks = (rv.n + chunk - 1) // chunk, c
    for c in prange(nchunks, nogil=True, num_threads=rv.num_threads, schedule="dynamic"):
        trace_chunk(rv, x, base, trilinear, sel, ctx, map_steps, finish, c * chunk,
                    n if (c + 1) * chunk > n else (c + 1) * chunk)


def distance_trace(rays, heightfield, *, const mapval[:, :, :, ::1] maps, const double[::1] scales,
                   const double[:, ::1] axes, const double[::1] cos_half, bint trilinear,
                   const float[:, ::1] block_max, int block_shift, int iterations, int finish, bint adaptive,
                   double tolerance, int num_threads):
    """Trace every ray of ``rays`` (a ``RayBuffers``; the entry contract: ``_ray_common.pxd``), see
    the module docstring; ``maps`` .. ``trilinear``: ``_distance_common.KernelMaps``.

    ``fixed``: at most ``iterations`` map steps, then at most ``finish`` finish steps;
    ``adaptive``: at most ``iterations`` finish steps (``finish`` is ignored).  ``block_max``: the
    height field's block maxima for blocks of ``2^block_shift`` cells
    (``_distance_common.finish_block_maxima``, whose shape is checked here).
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
    cdef int D = maps.shape[1], H = maps.shape[2], W = maps.shape[3]
    cdef Selector sel
    sel.axes = &axes[0, 0]
    sel.cos_half = &cos_half[0]
    sel.scales = &scales[0]
    sel.count = M
    sel.volume = <long long>D * H * W
    if max(hm.width, hm.height, W, H, D) > MAX_SIDE:
        raise ValueError(f"distance_trace: the height map ({hm.width} x {hm.height} texels) and the maps "
                         f"({W} x {H} x {D} voxels) must be at most {MAX_SIDE} a side (the tracer's "
                         f"single precision)")
    cdef parallax_trace32_ctx ctx
    ctx.texels = hm.texels
    ctx.tw = hm.width
    ctx.th = hm.height
    ctx.repeat = hm.repeat
    ctx.mw = W
    ctx.mh = H
    ctx.md = D
    ctx.e_scale = <float>scales[0]
    ctx.tol_w = <float>(tolerance / (k.view.depth * texel_scale))  # the tolerance in w units
    ctx.min_advance = <float>(1e-7 / texel_scale)
    cdef int cells_x = hm.width if hm.repeat else hm.width - 1
    cdef int cells_y = hm.height if hm.repeat else hm.height - 1
    if not (0 <= block_shift <= 16):
        raise ValueError(f"distance_trace: block_shift must be in 0 .. 16, got {block_shift}")
    cdef int side = 1 << block_shift
    if block_max.shape[0] != max(1, (cells_y + side - 1) // side) or block_max.shape[1] != max(1, (cells_x + side - 1) // side):
        raise ValueError(f"distance_trace: block_max must be ({max(1, (cells_y + side - 1) // side)}, "
                         f"{max(1, (cells_x + side - 1) // side)}) for blocks of {side} cells, got "
                         f"({block_max.shape[0]}, {block_max.shape[1]})")
    ctx.block_max = &block_max[0, 0]
    ctx.bw = block_max.shape[1]
    ctx.block_shift = block_shift
    ctx.cells_x = cells_x
    ctx.cells_y = cells_y
    leave_unread(k, rays, answers=True)  # NULL output pointers: write_answer skips them
    cdef int map_steps = 0 if adaptive else iterations
    cdef int finish_steps = iterations if adaptive else finish
    if k.view.f64:
        distance_rays(&k.view, &k.view.r64, &maps[0, 0, 0, 0], trilinear, &sel, &ctx, map_steps, finish_steps)
    else:
        distance_rays(&k.view, &k.view.r32, &maps[0, 0, 0, 0], trilinear, &sel, &ctx, map_steps, finish_steps)
