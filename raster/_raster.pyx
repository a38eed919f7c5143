# cython: language_level=3
"""The scanline rasterizer's kernels: clipping, binning, span filling, fragment list, interpolation.

Visibility and attributes are separate passes (a "visibility buffer"):

1. ``visibility``: every triangle is clipped in homogeneous space against the near plane and a
   guard band, projected, cut into row bins, and scan-converted span by span into a z-buffer that
   also keeps the id of the nearest triangle at each pixel centre.  Bins are filled in parallel;
   each bin's rows belong to one thread and its triangles are drawn in id order, so the result is
   the same for any thread count.
2. ``interpolate``: the covered pixels, in screen order, become the fragment list (each band
   counted its rows' covered pixels, so every row knows where its fragments start), and for each, the perspective-correct barycentrics of the pixel centre in
   its triangle come straight from the triangle's clip-space vertices (homogeneous rasterization,
   Olano & Greer 1997) and the requested attributes are interpolated; nothing is interpolated for
   pixels that a nearer triangle hides.

Fill rule (D3D / OpenGL "top-left"): pixel centre ``(x + 0.5, y + 0.5)`` is inside when
``y_top <= y + 0.5 < y_bottom`` and ``x_left <= x + 0.5 < x_right``: top and left edges are
inclusive, bottom and right edges exclusive, so two triangles sharing an edge never both cover, and
never both miss, a pixel centre on it.  Edge intersections are computed from the edge's endpoints in
a canonical order (upper endpoint first), bit-identically in both triangles that share the edge.
"""

cimport cython
from cython.parallel cimport prange, threadid
from libc.math cimport ceil, sqrt, sqrtf, fabs, isfinite
from libc.stdlib cimport malloc, free
from libc.string cimport memset

cdef extern from *:
    # Pointers the compiler may assume alias nothing else (Python builds with
    # -fno-strict-aliasing, so a float* and an int* would otherwise be assumed to overlap and
    # the span loop would not vectorise).
    ctypedef float* float_restrict "float * __restrict__"
    ctypedef int* int_restrict "int * __restrict__"

import numpy as np

# Guard band, in NDC units: geometry beyond |x|, |y| > GUARD * w is clipped away, so that screen
# coordinates stay within ~GUARD/2 screen widths of the viewport and float math stays exact enough.
DEF GUARD = 64.0
DEF MAX_POLY = 9
DEF ROWS_PER_BIN = 8


cdef struct ClipVertex:
    double x, y, z, w


cdef struct ScreenTri:
    double x0, y0, x1, y1, x2, y2    # sorted by y (then x): 0 top, 2 bottom
    double za, zb, zc               # window depth z = za * px + zb * py + zc
    bint mid_left                   # the middle vertex lies left of the long edge 0 -> 2
    int ystart, yend                # rows [ystart, yend) whose centres lie inside
    int source                      # global triangle id


cdef inline bint vertex_before(const ClipVertex* a, const ClipVertex* b) noexcept nogil:
    """Lexicographic order on coordinates: the canonical endpoint order of an edge."""
    if a.x != b.x:
        return a.x < b.x
    if a.y != b.y:
        return a.y < b.y
    if a.z != b.z:
        return a.z < b.z
    return a.w < b.w


cdef inline double plane_distance(const ClipVertex* v, int plane) noexcept nogil:
    """Signed distance-like value, >= 0 inside: near plane and the four guard-band planes."""
    if plane == 0:
        return v.z + v.w
    elif plane == 1:
        return GUARD * v.w - v.x
    elif plane == 2:
        return GUARD * v.w + v.x
    elif plane == 3:
        return GUARD * v.w - v.y
    else:
        return GUARD * v.w + v.y


cdef inline void intersect(const ClipVertex* p, const ClipVertex* q, int plane, ClipVertex* out) noexcept nogil:
    """Point where edge p-q crosses ``plane``, computed from the canonically ordered endpoints."""
    cdef const ClipVertex* a = p
    cdef const ClipVertex* b = q
    if vertex_before(q, p):
        a = q
        b = p
    cdef double da = plane_distance(a, plane)
    cdef double db = plane_distance(b, plane)
    cdef double t = da / (da - db)
    out.x = a.x + t * (b.x - a.x)
    out.y = a.y + t * (b.y - a.y)
    out.z = a.z + t * (b.z - a.z)
    out.w = a.w + t * (b.w - a.w)


cdef int clip_polygon(ClipVertex* poly, int n, ClipVertex* scratch) noexcept nogil:
    """Sutherland-Hodgman against the near plane and the guard band; returns the vertex count."""
    cdef int plane, i, m
    cdef ClipVertex* src = poly
    cdef ClipVertex* dst = scratch
    cdef ClipVertex* tmp
    cdef double di, dj
    cdef bint need
    for plane in range(5):
        need = False
        for i in range(n):
            if plane_distance(&src[i], plane) < 0.0:
                need = True
                break
        if not need:
            continue
        m = 0
        for i in range(n):
            di = plane_distance(&src[i], plane)
            dj = plane_distance(&src[(i + 1) % n], plane)
            if di >= 0.0:
                dst[m] = src[i]
                m += 1
            if (di >= 0.0) != (dj >= 0.0):
                intersect(&src[i], &src[(i + 1) % n], plane, &dst[m])
                m += 1
        n = m
        tmp = src
        src = dst
        dst = tmp
        if n < 3:
            return 0
    if src != poly:
        for i in range(n):
            poly[i] = src[i]
    return n


cdef inline bint trivially_outside(const ClipVertex* v) noexcept nogil:
    """All three vertices outside one frustum plane (left, right, bottom, top, near, far)."""
    cdef int k
    cdef int left = 0, right = 0, bottom = 0, top = 0, near = 0, far = 0
    for k in range(3):
        left += v[k].x < -v[k].w
        right += v[k].x > v[k].w
        bottom += v[k].y < -v[k].w
        top += v[k].y > v[k].w
        near += v[k].z < -v[k].w
        far += v[k].z > v[k].w
    return left == 3 or right == 3 or bottom == 3 or top == 3 or near == 3 or far == 3


cdef int make_screen_tris(const double[:, ::1] clip, const int[:, ::1] tris, Py_ssize_t t,
                          bint cull_back, int width, int height, ScreenTri* out) noexcept nogil:
    """Clip triangle ``t`` and emit its screen triangles into ``out`` (may be NULL: count only)."""
    cdef ClipVertex poly[MAX_POLY]
    cdef ClipVertex scratch[MAX_POLY]
    cdef double sx[MAX_POLY]
    cdef double sy[MAX_POLY]
    cdef double sz[MAX_POLY]
    cdef int k, n, emitted = 0
    cdef Py_ssize_t vi
    cdef double inv_w, area2
    for k in range(3):
        vi = tris[t, k]
        poly[k].x = clip[vi, 0]
        poly[k].y = clip[vi, 1]
        poly[k].z = clip[vi, 2]
        poly[k].w = clip[vi, 3]
    if trivially_outside(poly):
        return 0
    n = clip_polygon(poly, 3, scratch)
    if n < 3:
        return 0
    for k in range(n):
        inv_w = 1.0 / poly[k].w
        sx[k] = (poly[k].x * inv_w * 0.5 + 0.5) * width
        sy[k] = (0.5 - poly[k].y * inv_w * 0.5) * height
        sz[k] = poly[k].z * inv_w * 0.5 + 0.5
    # Orientation of the whole (convex) polygon; front faces are clockwise on screen (y down).
    area2 = 0.0
    for k in range(n):
        area2 = area2 + sx[k] * sy[(k + 1) % n] - sx[(k + 1) % n] * sy[k]
    if area2 == 0.0 or (cull_back and area2 > 0.0):
        return 0
    for k in range(1, n - 1):
        if setup_screen_tri(sx[0], sy[0], sz[0], sx[k], sy[k], sz[k], sx[k + 1], sy[k + 1], sz[k + 1],
                            <int>t, height, &out[emitted] if out != NULL else NULL):
            emitted += 1
    return emitted


cdef bint setup_screen_tri(double ax, double ay, double az, double bx, double by, double bz,
                           double cx, double cy, double cz, int source, int height,
                           ScreenTri* st) noexcept nogil:
    """Sort by y, compute the depth plane and the row range; False when no pixel row can be inside."""
    cdef double tx, ty, tz
    # Sort the three vertices by (y, x).
    if by < ay or (by == ay and bx < ax):
        tx = ax; ty = ay; tz = az
        ax = bx; ay = by; az = bz
        bx = tx; by = ty; bz = tz
    if cy < ay or (cy == ay and cx < ax):
        tx = ax; ty = ay; tz = az
        ax = cx; ay = cy; az = cz
        cx = tx; cy = ty; cz = tz
    if cy < by or (cy == by and cx < bx):
        tx = bx; ty = by; tz = bz
        bx = cx; by = cy; bz = cz
        cx = tx; cy = ty; cz = tz
    cdef double area2 = (bx - ax) * (cy - ay) - (cx - ax) * (by - ay)
    if area2 == 0.0:
        return False
    cdef double ylo = ay, yhi = cy
    if ylo < -1.0:
        ylo = -1.0
    if yhi > height + 1.0:
        yhi = height + 1.0
    cdef int ystart = <int>ceil(ylo - 0.5)
    cdef int yend = <int>ceil(yhi - 0.5)
    if ystart < 0:
        ystart = 0
    if yend > height:
        yend = height
    if ystart >= yend:
        return False
    if st == NULL:
        return True
    st.x0 = ax; st.y0 = ay; st.x1 = bx; st.y1 = by; st.x2 = cx; st.y2 = cy
    # z = za * x + zb * y + zc through the three vertices.
    st.za = ((bz - az) * (cy - ay) - (cz - az) * (by - ay)) / area2
    st.zb = ((cz - az) * (bx - ax) - (bz - az) * (cx - ax)) / area2
    st.zc = az - st.za * ax - st.zb * ay
    # With y down and vertices sorted by y, area2 < 0 exactly when the middle vertex lies left of
    # the long edge 0 -> 2 (compare x1 with the long edge's x at y1).
    st.mid_left = area2 < 0.0
    st.ystart = ystart
    st.yend = yend
    st.source = source
    return True


cdef inline double edge_x(double xa, double ya, double xb, double yb, double yc) noexcept nogil:
    """x where the edge from the upper endpoint a to the lower endpoint b crosses row centre yc."""
    return xa + (yc - ya) * ((xb - xa) / (yb - ya))


cdef void fill_rows(const ScreenTri* st, int row_lo, int row_hi, int width,
                    float* zbuf, int* tid, long long* overdraw) noexcept nogil:
    """Scan-convert rows [row_lo, row_hi) of one screen triangle into the z/id buffers."""
    cdef int y, x, xs, xe
    cdef double yc, xl, xr, xlong, xshort, z, zrow
    cdef float zold, zcmp
    cdef int told
    cdef bint nearer
    cdef Py_ssize_t base
    cdef double za = st.za
    cdef int source = st.source
    cdef float_restrict zspan
    cdef int_restrict tspan
    if row_lo < st.ystart:
        row_lo = st.ystart
    if row_hi > st.yend:
        row_hi = st.yend
    for y in range(row_lo, row_hi):
        yc = y + 0.5
        xlong = edge_x(st.x0, st.y0, st.x2, st.y2, yc)
        if yc < st.y1:
            xshort = edge_x(st.x0, st.y0, st.x1, st.y1, yc)
        else:
            xshort = edge_x(st.x1, st.y1, st.x2, st.y2, yc)
        if st.mid_left:
            xl = xshort
            xr = xlong
        else:
            xl = xlong
            xr = xshort
        if xl < -1.0:
            xl = -1.0
        if xr > width + 1.0:
            xr = width + 1.0
        xs = <int>ceil(xl - 0.5)
        xe = <int>ceil(xr - 0.5)
        if xs < 0:
            xs = 0
        if xe > width:
            xe = width
        base = <Py_ssize_t>y * width
        zrow = st.zb * yc + st.zc
        if overdraw != NULL:
            for x in range(xs, xe):
                overdraw[base + x] += 1
        # The depth test as selects, not branches, so that the span loop vectorises (a masked
        # blend of 8 pixels at a time instead of a mispredicted branch at every depth edge); the
        # triangle's fields are in locals, since the id stores could alias them otherwise.
        # A pixel without a triangle (id -1) holds a stale depth from an earlier frame: it is
        # compared as 2 (beyond the far plane), so the z-buffer never needs clearing.  A fragment
        # beyond the far plane (z > 1) becomes 3, which loses to both.  That makes one comparison
        # of selected values, a form gcc vectorises (two combined comparisons it does not).
        zspan = zbuf + base
        tspan = tid + base
        for x in range(xs, xe):
            z = za * (x + 0.5) + zrow
            z = z if z > 0.0 else 0.0
            z = z if z <= 1.0 else 3.0
            told = tspan[x]
            zold = zspan[x]
            zcmp = zold if told >= 0 else 2.0
            nearer = z < zcmp
            zspan[x] = <float>z if nearer else zold
            tspan[x] = source if nearer else told


cdef inline int min_int(int a, int b) noexcept nogil:
    return a if a < b else b


cdef void clear_rows(int* tid, int width, int row_lo, int row_hi) noexcept nogil:
    """Rows [row_lo, row_hi): no triangle.  The z-buffer is not cleared: the depth test ignores the
    depth of a pixel without a triangle (half the clearing traffic saved)."""
    memset(tid + <Py_ssize_t>row_lo * width, 0xFF, <size_t>(row_hi - row_lo) * width * sizeof(int))  # -1


cdef void count_rows(const int* tid, int width, int row_lo, int row_hi, long long* row_count) noexcept nogil:
    """row_count[y] = covered pixels of row y, for rows [row_lo, row_hi)."""
    cdef int y, x
    cdef long long c
    cdef const int* row
    for y in range(row_lo, row_hi):
        row = tid + <Py_ssize_t>y * width
        c = 0
        for x in range(width):
            c += row[x] >= 0
        row_count[y] = c


@cython.boundscheck(False)
@cython.wraparound(False)
def visibility(const double[:, ::1] clip, const int[:, ::1] tris, bint cull_back, int width, int height,
               float[::1] zbuf, int[::1] tid, long long[::1] overdraw, long long[::1] row_start, int num_threads):
    """Fill ``tid`` (nearest triangle, -1 = none) and, where it is not -1, ``zbuf`` (its window
    depth; elsewhere ``zbuf`` holds garbage).  ``tid`` is cleared here, band by band, just before
    the band is drawn (while its rows are in cache); ``zbuf`` needs no clearing.

    ``clip`` (V, 4) clip-space vertices; ``tris`` (T, 3) vertex indices; ``overdraw`` (H*W) counts
    every fragment scan-converted at a pixel when it has H*W entries (pass an empty array to skip);
    ``row_start`` (H + 1, zeroed) receives where each row's fragments start in the fragment list
    (``row_start[H]`` = their number): each band counts its rows' covered pixels while they are in
    cache, and one serial prefix sum follows.  Returns the number
    of screen triangles drawn.
    """
    cdef Py_ssize_t T = tris.shape[0]
    cdef Py_ssize_t t
    cdef int nbins = (height + ROWS_PER_BIN - 1) // ROWS_PER_BIN
    cdef int b, k, total, b0, b1, setup_threads
    cdef long long* overdraw_ptr = &overdraw[0] if overdraw.shape[0] > 0 else NULL
    if row_start.shape[0] != height + 1:
        raise ValueError("visibility: row_start must have height + 1 entries")
    if T == 0:
        clear_rows(&tid[0], width, 0, height)
        return 0
    cdef int* counts = <int*>malloc(T * sizeof(int))
    cdef int* offsets = <int*>malloc((T + 1) * sizeof(int))
    if counts == NULL or offsets == NULL:
        free(counts); free(offsets)
        raise MemoryError("rasterize: out of memory for the triangle setup")
    cdef ScreenTri* screen = NULL
    cdef int* bin_count = NULL
    cdef int* bin_start = NULL
    cdef int* bin_fill = NULL
    cdef int* bin_items = NULL
    cdef long long nitems = 0
    cdef Py_ssize_t i
    try:
        # Pass A: how many screen triangles each triangle becomes (0..7 after clipping).  A few
        # triangles are set up serially: waking a thread costs more than clipping them.
        setup_threads = num_threads if T >= 4096 else 1
        for t in prange(T, nogil=True, num_threads=setup_threads, schedule="static"):
            counts[t] = make_screen_tris(clip, tris, t, cull_back, width, height, NULL)
        offsets[0] = 0
        for t in range(T):
            offsets[t + 1] = offsets[t] + counts[t]
        total = offsets[T]
        if total == 0:
            clear_rows(&tid[0], width, 0, height)
            return 0
        screen = <ScreenTri*>malloc(total * sizeof(ScreenTri))
        if screen == NULL:
            raise MemoryError("rasterize: out of memory for the clipped triangles")
        # Pass B: emit them, each triangle into its own slots (order = triangle id).
        for t in prange(T, nogil=True, num_threads=setup_threads, schedule="static"):
            if counts[t] > 0:
                make_screen_tris(clip, tris, t, cull_back, width, height, &screen[offsets[t]])
        # Bin by rows (serial, in id order, so every bin lists its triangles in id order).
        bin_count = <int*>malloc(nbins * sizeof(int))
        bin_start = <int*>malloc((nbins + 1) * sizeof(int))
        bin_fill = <int*>malloc(nbins * sizeof(int))
        if bin_count == NULL or bin_start == NULL or bin_fill == NULL:
            raise MemoryError("rasterize: out of memory for the row bins")
        memset(bin_count, 0, nbins * sizeof(int))
        for i in range(total):
            b0 = screen[i].ystart // ROWS_PER_BIN
            b1 = (screen[i].yend - 1) // ROWS_PER_BIN
            for b in range(b0, b1 + 1):
                bin_count[b] += 1
        bin_start[0] = 0
        for b in range(nbins):
            nitems += bin_count[b]
            if nitems > 2147483647:
                raise MemoryError("rasterize: too many triangle-bin pairs")
            bin_start[b + 1] = bin_start[b] + bin_count[b]
            bin_fill[b] = bin_start[b]
        bin_items = <int*>malloc((nitems if nitems > 0 else 1) * sizeof(int))
        if bin_items == NULL:
            raise MemoryError("rasterize: out of memory for the row bins")
        for i in range(total):
            b0 = screen[i].ystart // ROWS_PER_BIN
            b1 = (screen[i].yend - 1) // ROWS_PER_BIN
            for b in range(b0, b1 + 1):
                bin_items[bin_fill[b]] = <int>i
                bin_fill[b] += 1
        # Pass C: each bin's rows, its triangles in id order; bins in parallel (disjoint rows).
        # Each bin then counts its rows' covered pixels (while they are in cache) for the fragment
        # list's offsets.
        for b in prange(nbins, nogil=True, num_threads=num_threads, schedule="dynamic"):
            if bin_start[b + 1] > bin_start[b]:
                clear_rows(&tid[0], width, b * ROWS_PER_BIN, min_int((b + 1) * ROWS_PER_BIN, height))
                for k in range(bin_start[b], bin_start[b + 1]):
                    fill_rows(&screen[bin_items[k]], b * ROWS_PER_BIN, (b + 1) * ROWS_PER_BIN, width,
                              &zbuf[0], &tid[0], overdraw_ptr)
                count_rows(&tid[0], width, b * ROWS_PER_BIN, min_int((b + 1) * ROWS_PER_BIN, height), &row_start[1])
            else:
                clear_rows(&tid[0], width, b * ROWS_PER_BIN, min_int((b + 1) * ROWS_PER_BIN, height))
        for b in range(height):
            row_start[b + 1] += row_start[b]
        return total
    finally:
        free(counts); free(offsets); free(screen)
        free(bin_count); free(bin_start); free(bin_fill); free(bin_items)


cdef struct Attributes:
    # Inputs (per vertex, double, row-major) and outputs (per fragment, float32); NULL = not wanted.
    const double* uv
    const double* view
    const double* normal
    const double* tangent
    const double* bitangent
    const double* position
    const int* tri_object
    const int* tri_local
    float* out_uv
    float* out_duv_dx
    float* out_duv_dy
    float* out_view
    float* out_normal
    float* out_tangent
    float* out_bitangent
    float* out_position
    int* out_object
    int* out_triangle


cdef inline void lerp_unit_run(const double* attr, int i0, int i1, int i2, const double* B0, const double* B1,
                               const double* B2, long long n, float* out) noexcept nogil:
    """out[3k:3k+3] = normalise(sum_i B_i[k] * attr[i]) for a run of one triangle (vectorisable)."""
    cdef long long k
    cdef double ax = attr[3 * i0], ay = attr[3 * i0 + 1], az = attr[3 * i0 + 2]
    cdef double bx = attr[3 * i1], by = attr[3 * i1 + 1], bz = attr[3 * i1 + 2]
    cdef double cx = attr[3 * i2], cy = attr[3 * i2 + 1], cz = attr[3 * i2 + 2]
    cdef float x, y, z, nn
    cdef float zero = 0.0, one = 1.0
    # Normalising ignores scale: bring the vertex values to at most 1 first, so that the
    # single-precision squares below cannot overflow, however large the scene.
    cdef double big = fabs(ax)
    for scale in (ay, az, bx, by, bz, cx, cy, cz):
        if fabs(scale) > big:
            big = fabs(scale)
    if big > 0.0:
        big = 1.0 / big
        ax *= big; ay *= big; az *= big
        bx *= big; by *= big; bz *= big
        cx *= big; cy *= big; cz *= big
    for k in range(n):
        x = <float>(B0[k] * ax + B1[k] * bx + B2[k] * cx)
        y = <float>(B0[k] * ay + B1[k] * by + B2[k] * cy)
        z = <float>(B0[k] * az + B1[k] * bz + B2[k] * cz)
        nn = sqrtf(x * x + y * y + z * z)
        nn = one / nn if nn > zero else zero
        out[3 * k] = x * nn
        out[3 * k + 1] = y * nn
        out[3 * k + 2] = z * nn


DEF RUN_BLOCK = 32


cdef inline int run_end(const int* ids, int x, int width, int t) noexcept nogil:
    """First index after ``x`` where ``ids`` differs from ``t`` (``width`` if none).

    Whole blocks of ``RUN_BLOCK`` ids are compared at once (a fixed-length loop without an exit,
    which gcc turns into a few vector operations; at 16 it unrolls it into scalar code first); a
    pixel-by-pixel scan cost 20 % of interpolation.
    """
    cdef Py_ssize_t k
    cdef int mismatch
    cdef const int* block
    x += 1
    while x + RUN_BLOCK <= width:
        block = ids + x
        mismatch = 0
        for k in range(RUN_BLOCK):
            mismatch |= block[k] ^ t
        if mismatch != 0:
            break
        x += RUN_BLOCK
    while x < width and ids[x] == t:
        x += 1
    return x


cdef inline long long count_nonfinite32(const float* values, long long count) noexcept nogil:
    """How many of ``values`` are NaN or infinite (the exponent field all ones): integer compares
    on the bits, which vectorise, into a 32-bit count (a 64-bit one widens every lane first: a
    tenth of interpolation's time).  ``values`` is one row's uv or view: ``count`` is at most
    3 x ``MAX_PIXELS`` (``rasterizer.py``), below 2^32."""
    cdef const unsigned int* bits = <const unsigned int*>values
    cdef long long k
    cdef unsigned int bad = 0
    for k in range(count):
        bad = bad + ((bits[k] & 0x7f800000u) == 0x7f800000u)
    return bad


cdef long long interpolate_row(int y, long long f0, int* pixel, const int* tid,
                               const float* zbuf, int width, int height, const double* edge, const int* tris,
                               const Attributes* a, float* out_depth, double* scratch) noexcept nogil:
    """Fragments of row ``y`` (numbered from ``f0``): their pixel indices and every requested
    attribute; returns how many of the uv and view values it wrote are NaN or infinite.

    The row's z-buffer ids are cut into runs of consecutive pixels of one triangle; per run, the
    barycentrics go into ``scratch`` (3 x width doubles, this thread's) in one branch-free loop,
    then each requested attribute is one loop over the run with its vertex values held in
    registers, so that gcc vectorises every loop.  The count is taken over the row's uv and view
    while they are still in the first-level cache: the parallax methods' finiteness check then
    need not read them again from memory (``Fragments.finite``).
    """
    cdef long long f, n, k
    cdef int t, i0, i1, i2, x, x_end
    cdef Py_ssize_t row_base = <Py_ssize_t>y * width
    cdef const int* row_tid = tid + row_base
    cdef const float* row_z = zbuf + row_base
    cdef double dsx = 2.0 / width, dsy = -2.0 / height
    cdef double sy = (y + 0.5) * dsy + 1.0
    cdef double c0, c1, c2, g0, g1, g2, sx, e0, e1, e2, s, sg, inv
    cdef double de0x, de1x, de2x, de0y, de1y, de2y, sdx, sdy, u, v
    cdef double u0 = 0.0, u1 = 0.0, u2 = 0.0, v0 = 0.0, v1 = 0.0, v2 = 0.0  # set where uv is read
    cdef double* B0 = scratch
    cdef double* B1 = scratch + width
    cdef double* B2 = scratch + 2 * width
    cdef float* out
    cdef int obj, local
    f = f0
    x = 0
    while x < width:
        t = row_tid[x]
        x_end = run_end(row_tid, x, width, t)
        if t < 0:  # uncovered pixels
            x = x_end
            continue
        n = x_end - x
        for k in range(n):
            pixel[f + k] = <int>(row_base + x + k)
        # e_i = g_i * ndc_x + c_i: the triangle's edge functions restricted to this row.
        g0 = edge[9 * t + 0]
        g1 = edge[9 * t + 3]
        g2 = edge[9 * t + 6]
        c0 = edge[9 * t + 1] * sy + edge[9 * t + 2]
        c1 = edge[9 * t + 4] * sy + edge[9 * t + 5]
        c2 = edge[9 * t + 7] * sy + edge[9 * t + 8]
        i0 = tris[3 * t]
        i1 = tris[3 * t + 1]
        i2 = tris[3 * t + 2]
        for k in range(n):
            sx = (x + k + 0.5) * dsx - 1.0
            e0 = g0 * sx + c0
            e1 = g1 * sx + c1
            e2 = g2 * sx + c2
            # The pixel centre is inside the triangle, so exact barycentrics lie in [0, 1]: orient
            # by the sign of the sum, clamp the rounding so nothing is extrapolated, and give a
            # triangle seen exactly edge-on (sum 0) equal weights so everything stays finite.
            sg = 1.0 if e0 + e1 + e2 >= 0.0 else -1.0
            e0 = e0 * sg
            e1 = e1 * sg
            e2 = e2 * sg
            e0 = e0 if e0 > 0.0 else 0.0
            e1 = e1 if e1 > 0.0 else 0.0
            e2 = e2 if e2 > 0.0 else 0.0
            s = e0 + e1 + e2
            inv = 1.0 / s if s > 0.0 else 0.0
            B0[k] = e0 * inv if s > 0.0 else 1.0 / 3.0
            B1[k] = e1 * inv if s > 0.0 else 1.0 / 3.0
            B2[k] = e2 * inv if s > 0.0 else 1.0 / 3.0
        if out_depth != NULL:
            for k in range(n):
                out_depth[f + k] = row_z[x + k]
        if a.out_uv != NULL or a.out_duv_dx != NULL:
            u0 = a.uv[2 * i0]
            u1 = a.uv[2 * i1]
            u2 = a.uv[2 * i2]
            v0 = a.uv[2 * i0 + 1]
            v1 = a.uv[2 * i1 + 1]
            v2 = a.uv[2 * i2 + 1]
        if a.out_uv != NULL:
            out = a.out_uv + 2 * f
            for k in range(n):
                out[2 * k] = <float>(B0[k] * u0 + B1[k] * u1 + B2[k] * u2)
                out[2 * k + 1] = <float>(B0[k] * v0 + B1[k] * v1 + B2[k] * v2)
        if a.out_duv_dx != NULL:
            # uv = sum(e_i uv_i) / sum(e_i): d/dx = (sum(e_i' uv_i) - uv sum(e_i')) / sum(e_i),
            # with the unclamped edge functions (their common sign cancels).
            de0x = g0 * dsx
            de1x = g1 * dsx
            de2x = g2 * dsx
            de0y = edge[9 * t + 1] * dsy
            de1y = edge[9 * t + 4] * dsy
            de2y = edge[9 * t + 7] * dsy
            sdx = de0x + de1x + de2x
            sdy = de0y + de1y + de2y
            for k in range(n):
                sx = (x + k + 0.5) * dsx - 1.0
                s = (g0 * sx + c0) + (g1 * sx + c1) + (g2 * sx + c2)
                inv = 1.0 / s if s != 0.0 else 0.0
                u = B0[k] * u0 + B1[k] * u1 + B2[k] * u2
                v = B0[k] * v0 + B1[k] * v1 + B2[k] * v2
                a.out_duv_dx[2 * (f + k)] = <float>(((de0x * u0 + de1x * u1 + de2x * u2) - u * sdx) * inv)
                a.out_duv_dx[2 * (f + k) + 1] = <float>(((de0x * v0 + de1x * v1 + de2x * v2) - v * sdx) * inv)
                a.out_duv_dy[2 * (f + k)] = <float>(((de0y * u0 + de1y * u1 + de2y * u2) - u * sdy) * inv)
                a.out_duv_dy[2 * (f + k) + 1] = <float>(((de0y * v0 + de1y * v1 + de2y * v2) - v * sdy) * inv)
        if a.out_view != NULL:
            lerp_unit_run(a.view, i0, i1, i2, B0, B1, B2, n, a.out_view + 3 * f)
        if a.out_normal != NULL:
            lerp_unit_run(a.normal, i0, i1, i2, B0, B1, B2, n, a.out_normal + 3 * f)
        if a.out_tangent != NULL:
            lerp_unit_run(a.tangent, i0, i1, i2, B0, B1, B2, n, a.out_tangent + 3 * f)
            lerp_unit_run(a.bitangent, i0, i1, i2, B0, B1, B2, n, a.out_bitangent + 3 * f)
        if a.out_position != NULL:
            out = a.out_position + 3 * f
            for k in range(n):
                out[3 * k] = <float>(B0[k] * a.position[3 * i0] + B1[k] * a.position[3 * i1] + B2[k] * a.position[3 * i2])
                out[3 * k + 1] = <float>(B0[k] * a.position[3 * i0 + 1] + B1[k] * a.position[3 * i1 + 1]
                                         + B2[k] * a.position[3 * i2 + 1])
                out[3 * k + 2] = <float>(B0[k] * a.position[3 * i0 + 2] + B1[k] * a.position[3 * i1 + 2]
                                         + B2[k] * a.position[3 * i2 + 2])
        if a.out_object != NULL:
            obj = a.tri_object[t]
            for k in range(n):
                a.out_object[f + k] = obj
        if a.out_triangle != NULL:
            local = a.tri_local[t]
            for k in range(n):
                a.out_triangle[f + k] = local
        f += n
        x = x_end
    cdef long long bad = 0
    if a.out_uv != NULL:
        bad += count_nonfinite32(a.out_uv + 2 * f0, 2 * (f - f0))
    if a.out_view != NULL:
        bad += count_nonfinite32(a.out_view + 3 * f0, 3 * (f - f0))
    return bad


cdef inline float* fptr(float[::1] arr) noexcept:
    return &arr[0] if arr.shape[0] > 0 else NULL


@cython.boundscheck(False)
@cython.wraparound(False)
def interpolate(int[::1] pixel, const long long[::1] row_start, const int[::1] tid, const float[::1] zbuf,
                int width, int height, const double[::1] edge, const int[::1] tris,
                const int[::1] tri_object, const int[::1] tri_local,
                const double[::1] uv, const double[::1] view, const double[::1] normal,
                const double[::1] tangent, const double[::1] bitangent, const double[::1] position,
                float[::1] out_depth, float[::1] out_uv, float[::1] out_duv_dx, float[::1] out_duv_dy,
                float[::1] out_view, float[::1] out_normal, float[::1] out_tangent,
                float[::1] out_bitangent, float[::1] out_position,
                int[::1] out_object, int[::1] out_triangle, int num_threads):
    """The fragment list and its perspective-correct attributes; an empty output array is skipped.

    ``pixel`` (N,) receives the covered pixels in screen order; the fragments of row ``y`` are
    ``row_start[y]:row_start[y + 1]`` (offsets from ``visibility``'s row counts).  All arrays are
    flat (row-major ravel).  ``edge`` (T * 9): per triangle the adjugate of the
    matrix whose columns are the clip-space ``(x, y, w)`` of its vertices;
    ``e_i = edge[9t + 3i : 9t + 3i + 3] . (ndc_x, ndc_y, 1)`` is proportional to the
    perspective-correct barycentric ``b_i``, so ``b_i = e_i / sum(e)``.

    Returns how many of the uv and view values written are NaN or infinite (0 for finite vertex
    data, but for a uv beyond float32's range, say).
    """
    cdef Attributes a
    cdef int y
    cdef long long nonfinite = 0
    if pixel.shape[0] == 0:
        return 0
    a.uv = &uv[0] if uv.shape[0] > 0 else NULL
    a.view = &view[0] if view.shape[0] > 0 else NULL
    a.normal = &normal[0] if normal.shape[0] > 0 else NULL
    a.tangent = &tangent[0] if tangent.shape[0] > 0 else NULL
    a.bitangent = &bitangent[0] if bitangent.shape[0] > 0 else NULL
    a.position = &position[0] if position.shape[0] > 0 else NULL
    if ((out_object.shape[0] > 0 and 9 * tri_object.shape[0] != edge.shape[0])
            or (out_triangle.shape[0] > 0 and 9 * tri_local.shape[0] != edge.shape[0])):
        raise ValueError("interpolate: object or triangle ids asked for without one per triangle")
    a.tri_object = &tri_object[0] if tri_object.shape[0] > 0 else NULL
    a.tri_local = &tri_local[0] if tri_local.shape[0] > 0 else NULL
    a.out_uv = fptr(out_uv)
    a.out_duv_dx = fptr(out_duv_dx)
    a.out_duv_dy = fptr(out_duv_dy)
    a.out_view = fptr(out_view)
    a.out_normal = fptr(out_normal)
    a.out_tangent = fptr(out_tangent)
    a.out_bitangent = fptr(out_bitangent)
    a.out_position = fptr(out_position)
    a.out_object = &out_object[0] if out_object.shape[0] > 0 else NULL
    a.out_triangle = &out_triangle[0] if out_triangle.shape[0] > 0 else NULL
    cdef float* depth_ptr = fptr(out_depth)
    # Per-thread scratch for the barycentrics of one row (3 x width doubles each).
    cdef int threads = num_threads if num_threads > 0 else 1
    cdef double* scratch = <double*>malloc(threads * 3 * <size_t>width * sizeof(double))
    if scratch == NULL:
        raise MemoryError("rasterize: out of memory for the interpolation scratch")
    try:
        for y in prange(height, nogil=True, num_threads=threads, schedule="dynamic", chunksize=8):
            if row_start[y + 1] > row_start[y]:
                nonfinite += interpolate_row(y, row_start[y], &pixel[0], &tid[0], &zbuf[0], width, height,
                                             &edge[0], &tris[0], &a, depth_ptr,
                                             scratch + threadid() * 3 * <Py_ssize_t>width)
    finally:
        free(scratch)
    return nonfinite


# -- vertex stage ---------------------------------------------------------------------------------

@cython.boundscheck(False)
@cython.wraparound(False)
def index_bounds(const int[:, ::1] indices):
    """``(min, max)`` of a non-empty index array, in one pass."""
    cdef Py_ssize_t i, j
    cdef int lo = indices[0, 0], hi = indices[0, 0], v
    with nogil:
        for i in range(indices.shape[0]):
            for j in range(indices.shape[1]):
                v = indices[i, j]
                lo = v if v < lo else lo
                hi = v if v > hi else hi
    return lo, hi


@cython.boundscheck(False)
@cython.wraparound(False)
def first_nonfinite(const double[:, ::1] values):
    """Row of the first NaN or infinite entry of ``values``, or -1 when all are finite."""
    cdef Py_ssize_t i, j, found = -1
    with nogil:
        for i in range(values.shape[0]):
            for j in range(values.shape[1]):
                if not isfinite(values[i, j]):
                    found = i
                    break
            if found >= 0:
                break
    return found


cdef Py_ssize_t vertex_loop(const double[:, ::1] positions, const double[:, ::1] normals,
                            const double[:, ::1] tangents, const double[:, ::1] view_projection,
                            const double[::1] eye, double[:, ::1] clip, double[:, ::1] normal,
                            double[:, ::1] tangent, double[:, ::1] bitangent, double[:, ::1] view) noexcept nogil:
    """The body of :func:`vertex_stage` (same return values)."""
    cdef Py_ssize_t V = positions.shape[0], i
    cdef int r, c
    cdef double p[3]
    cdef double d[3]
    cdef double acc, nx, ny, nz, tx, ty, tz, bx, by, bz, s, length
    cdef bint frame = normal.shape[0] == V or tangent.shape[0] == V or bitangent.shape[0] == V or view.shape[0] == V
    cdef bint want_n = normal.shape[0] == V, want_t = tangent.shape[0] == V
    cdef bint want_b = bitangent.shape[0] == V, want_view = view.shape[0] == V
    for i in range(V):
        p[0] = positions[i, 0]
        p[1] = positions[i, 1]
        p[2] = positions[i, 2]
        for r in range(4):
            acc = view_projection[r, 3]
            for c in range(3):
                acc = acc + view_projection[r, c] * p[c]
            if not isfinite(acc):
                return -2
            clip[i, r] = acc
        if not frame:
            continue
        nx, ny, nz = normals[i, 0], normals[i, 1], normals[i, 2]
        length = sqrt(nx * nx + ny * ny + nz * nz)
        length = 1.0 / (length if length > 1e-300 else 1e-300)
        nx, ny, nz = nx * length, ny * length, nz * length
        tx, ty, tz = tangents[i, 0], tangents[i, 1], tangents[i, 2]
        s = tx * nx + ty * ny + tz * nz
        tx, ty, tz = tx - nx * s, ty - ny * s, tz - nz * s
        length = sqrt(tx * tx + ty * ty + tz * tz)
        if not length >= 1e-12:
            return i
        tx, ty, tz = tx / length, ty / length, tz / length
        s = tangents[i, 3]
        bx, by, bz = s * (ny * tz - nz * ty), s * (nz * tx - nx * tz), s * (nx * ty - ny * tx)
        if want_n:
            normal[i, 0], normal[i, 1], normal[i, 2] = nx, ny, nz
        if want_t:
            tangent[i, 0], tangent[i, 1], tangent[i, 2] = tx, ty, tz
        if want_b:
            bitangent[i, 0], bitangent[i, 1], bitangent[i, 2] = bx, by, bz
        if want_view:
            d[0], d[1], d[2] = p[0] - eye[0], p[1] - eye[1], p[2] - eye[2]
            view[i, 0] = d[0] * tx + d[1] * ty + d[2] * tz
            view[i, 1] = d[0] * bx + d[1] * by + d[2] * bz
            view[i, 2] = d[0] * nx + d[1] * ny + d[2] * nz
    return -1


@cython.boundscheck(False)
@cython.wraparound(False)
def vertex_stage(const double[:, ::1] positions, const double[:, ::1] normals, const double[:, ::1] tangents,
                 const double[:, ::1] view_projection, const double[::1] eye, double[:, ::1] clip,
                 double[:, ::1] normal, double[:, ::1] tangent, double[:, ::1] bitangent, double[:, ::1] view):
    """Per vertex: ``clip = view_projection @ (p, 1)`` (V, 4) and, for each output with V rows (an
    empty one is skipped), the orthonormal tangent frame and the eye-to-vertex vector in it.

    ``N = normalise(n)``, ``T = normalise(t - N (t . N))``, ``B = sign * (N x T)`` with ``(t, sign)``
    a row of ``tangents`` (V, 4); ``view = ((p - eye) . T, (p - eye) . B, (p - eye) . N)``: linear
    across a planar triangle with a constant frame, so its perspective-correct interpolation is
    exact there.  Returns -1, or -2 when a clip coordinate is not finite, or the first vertex whose
    tangent is parallel to its normal (no frame).  One pass in C: the NumPy version of this was a
    few dozen small array calls, 0.2 to 0.4 ms of serial time a frame.
    """
    cdef Py_ssize_t status
    if (positions.shape[1] != 3 or normals.shape[0] != positions.shape[0] or tangents.shape[0] != positions.shape[0]
            or tangents.shape[1] != 4 or view_projection.shape[0] != 4 or view_projection.shape[1] != 4
            or eye.shape[0] != 3 or clip.shape[0] != positions.shape[0] or clip.shape[1] != 4):
        raise ValueError("vertex_stage: inconsistent array shapes")
    with nogil:
        status = vertex_loop(positions, normals, tangents, view_projection, eye, clip, normal, tangent, bitangent,
                             view)
    return status


@cython.boundscheck(False)
@cython.wraparound(False)
def edge_table(const double[:, ::1] clip, const int[:, ::1] tris, double[:, ::1] edge):
    """Per triangle (T, 9): the adjugate of ``M = [[x0 x1 x2], [y0 y1 y2], [w0 w1 w2]]`` (clip space),
    row-major; row ``i`` is ``column_j x column_k`` for ``(i, j, k)`` cyclic, so that
    ``e_i = row_i . (ndc_x, ndc_y, 1)`` is proportional to the perspective-correct barycentric."""
    cdef Py_ssize_t t, i
    cdef int j, k
    cdef double col[3][3]
    with nogil:
        for t in range(tris.shape[0]):
            for i in range(3):
                col[i][0] = clip[tris[t, i], 0]
                col[i][1] = clip[tris[t, i], 1]
                col[i][2] = clip[tris[t, i], 3]
            for i in range(3):
                j = (i + 1) % 3
                k = (i + 2) % 3
                edge[t, 3 * i] = col[j][1] * col[k][2] - col[j][2] * col[k][1]
                edge[t, 3 * i + 1] = col[j][2] * col[k][0] - col[j][0] * col[k][2]
                edge[t, 3 * i + 2] = col[j][0] * col[k][1] - col[j][1] * col[k][0]
