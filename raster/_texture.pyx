# cython: language_level=3
"""Texture sampling and colour encoding kernels (no Python objects, no GIL, parallel).

A texture is a packed float32 array of mip levels, each ``(h, w, channels)`` row-major, level 0
first.  Texel ``(i, j)`` of a level has its centre at ``((i + 0.5) / w, (j + 0.5) / h)``.
"""

cimport cython
from cython.parallel cimport prange
from libc.math cimport floor, log2, sqrt
from libc.stdlib cimport free, malloc
from libc.string cimport memcpy

cdef extern from "raster/_vec4.h" nogil:
    void blend4 "raster_blend4"(const float* t00, const float* t10, const float* t01, const float* t11,
                                float w00, float w10, float w01, float w11, float* out)
    void prefetch "raster_prefetch"(const void* p)
    void blend4_add "raster_blend4_add"(const float* t00, const float* t10, const float* t01,
                                        const float* t11, float w00, float w10, float w01, float w11,
                                        float* acc)

ctypedef fused real:
    float
    double

DEF NEAREST = 0
DEF BILINEAR = 1
DEF TRILINEAR = 2


cdef struct Level:
    const float* texels
    int width
    int height


cdef inline double wrap_coordinate(double u, bint repeat) noexcept nogil:
    """Bring u into a range where the integer conversion cannot overflow (periodic or clamped).

    Any input lands in range: NaN (and ``inf - floor(inf)``, which is NaN) fails the ``>=``
    compare and goes to the lower bound.  For finite u the clamps change nothing.
    """
    if repeat:
        u = u - floor(u)
        return u if u >= 0.0 else 0.0
    if not (u >= -1.0):
        return -1.0
    if u > 2.0:
        return 2.0
    return u


cdef inline int wrap_neighbour(int i, int n, bint repeat) noexcept nogil:
    """Index i in [-1, n] (after wrap_coordinate) under the addressing mode, without a division."""
    if i < 0:
        return n - 1 if repeat else 0
    if i >= n:
        return 0 if repeat else n - 1
    return i


cdef inline void nearest4(const Level* L, double u, double v, bint repeat, float* out) noexcept nogil:
    cdef int c
    u = wrap_coordinate(u, repeat)
    v = wrap_coordinate(v, repeat)
    cdef int i = wrap_neighbour(<int>floor(u * L.width), L.width, repeat)
    cdef int j = wrap_neighbour(<int>floor(v * L.height), L.height, repeat)
    cdef const float* t = L.texels + (<Py_ssize_t>j * L.width + i) * 4
    for c in range(4):
        out[c] = t[c]


cdef inline void bilinear4(const Level* L, double u, double v, bint repeat, float weight, float* acc) noexcept nogil:
    """acc[0:4] += weight * bilinear(L, u, v); texels are 4 floats (RGBA-padded)."""
    cdef int c
    u = wrap_coordinate(u, repeat)
    v = wrap_coordinate(v, repeat)
    cdef double x = u * L.width - 0.5
    cdef double y = v * L.height - 0.5
    cdef double x0 = floor(x)
    cdef double y0 = floor(y)
    cdef float fx = <float>(x - x0)
    cdef float fy = <float>(y - y0)
    # After wrap_coordinate x0 lies in [-1, width - 1] (repeat) or [-1.5, 2 width] (clamp).
    cdef int i0 = <int>x0
    cdef int j0 = <int>y0
    cdef int i1 = wrap_neighbour(i0 + 1, L.width, repeat)
    cdef int j1 = wrap_neighbour(j0 + 1, L.height, repeat)
    i0 = wrap_neighbour(i0, L.width, repeat)
    j0 = wrap_neighbour(j0, L.height, repeat)
    cdef const float* t00 = L.texels + (<Py_ssize_t>j0 * L.width + i0) * 4
    cdef const float* t10 = L.texels + (<Py_ssize_t>j0 * L.width + i1) * 4
    cdef const float* t01 = L.texels + (<Py_ssize_t>j1 * L.width + i0) * 4
    cdef const float* t11 = L.texels + (<Py_ssize_t>j1 * L.width + i1) * 4
    cdef float one = 1.0  # a float, so that the weights are computed in single precision
    cdef float gx = one - fx
    cdef float gy = one - fy
    cdef float w00 = gx * gy * weight
    cdef float w10 = fx * gy * weight
    cdef float w01 = gx * fy * weight
    cdef float w11 = fx * fy * weight
    blend4_add(t00, t10, t01, t11, w00, w10, w01, w11, acc)


cdef inline int encode_index(float x, float top) noexcept nogil:
    """Index into an encoding table of ``top + 1`` entries: ``x`` clamped to [0, 1] (NaN to 0), rounded.

    Branch-free (two selects), so a loop over a block of channels vectorises; in single precision
    throughout, eight lanes to a 256-bit vector: ``x * top`` is a float of at most 65535, whose
    ulp is at most 2^-8, so adding 0.5 is exact in float as in double (the same index).
    """
    cdef float zero = 0.0, one = 1.0, half = 0.5
    x = x if x > zero else zero  # NaN fails the comparison: 0
    x = x if x < one else one
    return <int>(x * top + half)


cdef inline unsigned char encode(float x, const unsigned char* table, float top) noexcept nogil:
    return table[encode_index(x, top)]


cdef struct Pyramid:
    const float* packed
    const long long* level_offset
    const int* level_width
    const int* level_height
    int levels
    bint repeat


cdef Pyramid make_pyramid(const float[::1] packed, const long long[::1] level_offset, const int[::1] level_width,
                          const int[::1] level_height, bint repeat) except *:
    """The kernel view of ``Texture.kernel_inputs``' packed levels (checked: one size per level)."""
    cdef Pyramid p
    if (level_offset.shape[0] < 1 or level_width.shape[0] != level_offset.shape[0]
            or level_height.shape[0] != level_offset.shape[0] or packed.shape[0] == 0):
        raise ValueError("texture kernels: packed levels, offsets and sizes do not match")
    p.packed = &packed[0]
    p.level_offset = &level_offset[0]
    p.level_width = &level_width[0]
    p.level_height = &level_height[0]
    p.levels = level_offset.shape[0]
    p.repeat = repeat
    return p


cdef inline Level level(const Pyramid* p, int l) noexcept nogil:
    cdef Level L
    L.texels = p.packed + p.level_offset[l]
    L.width = p.level_width[l]
    L.height = p.level_height[l]
    return L


cdef inline void store(const float* acc, float* out, int channels) noexcept nogil:
    out[0] = acc[0]
    if channels > 1:
        out[1] = acc[1]
    if channels > 2:
        out[2] = acc[2]
    if channels > 3:
        out[3] = acc[3]


cdef inline void sample_nearest(const Pyramid* p, double u, double v, float* out, int channels) noexcept nogil:
    cdef float acc[4]
    cdef Level L = level(p, 0)
    nearest4(&L, u, v, p.repeat, acc)
    store(acc, out, channels)


cdef inline void sample_trilinear(const Pyramid* p, double u, double v, double dudx, double dvdx, double dudy,
                                  double dvdy, float* out, int channels) noexcept nogil:
    cdef float acc[4]
    cdef int l0
    cdef double rho_x, rho_y, rho, lod, frac
    acc[0] = 0.0
    acc[1] = 0.0
    acc[2] = 0.0
    acc[3] = 0.0
    cdef Level L = level(p, 0)
    rho_x = (dudx * L.width) * (dudx * L.width) + (dvdx * L.height) * (dvdx * L.height)
    rho_y = (dudy * L.width) * (dudy * L.width) + (dvdy * L.height) * (dvdy * L.height)
    rho = sqrt(rho_x if rho_x > rho_y else rho_y)
    lod = log2(rho) if rho > 1.0 else 0.0
    if lod > p.levels - 1:
        lod = p.levels - 1
    l0 = <int>floor(lod)
    frac = lod - l0
    if l0 >= p.levels - 1:
        l0 = p.levels - 1
        frac = 0.0
    L = level(p, l0)
    bilinear4(&L, u, v, p.repeat, <float>(1.0 - frac), acc)
    if frac > 0.0:
        L = level(p, l0 + 1)
        bilinear4(&L, u, v, p.repeat, <float>frac, acc)
    store(acc, out, channels)


DEF FILL_ITEMS = 4096


cdef int fill_items(unsigned char* dst, Py_ssize_t count, const unsigned char* item, int item_bytes,
                    int num_threads) noexcept nogil:
    """``dst`` = ``count`` copies of the ``item_bytes``-byte ``item``, as parallel ``memcpy`` of one
    pattern block; returns -1 when the pattern cannot be allocated.

    A per-byte store loop cannot be vectorised here (the item bytes may alias ``dst``, so they are
    reloaded after every store) and ran at ~1.5 ns a pixel: 1.4 ms of a 1280x720 frame.
    """
    cdef Py_ssize_t block = FILL_ITEMS * item_bytes
    cdef Py_ssize_t total = count * item_bytes, chunks = (count + FILL_ITEMS - 1) // FILL_ITEMS, k, start
    cdef unsigned char* pattern = <unsigned char*>malloc(block)
    if pattern == NULL:
        return -1
    for k in range(FILL_ITEMS):
        memcpy(pattern + k * item_bytes, item, item_bytes)
    for k in prange(chunks, num_threads=num_threads, schedule="static"):
        start = k * block
        memcpy(dst + start, pattern, block if total - start > block else total - start)
    free(pattern)
    return 0


DEF BLOCK = 256


cdef void bilinear_block(const Pyramid* p, const real* uv, Py_ssize_t count, float* res) noexcept nogil:
    """``res[4k:4k+4]`` = bilinear RGBA of level 0 at ``(uv[2k], uv[2k+1])`` for ``k < count <= BLOCK``.

    The same arithmetic as :func:`bilinear4`, in two loops: texel offsets and weights first (no
    memory access but ``uv``: vectorised across samples), then per sample the four 16-byte texel
    loads and the blend on one RGBA vector (``_vec4.h``).
    """
    cdef int o00[BLOCK]
    cdef int o10[BLOCK]
    cdef int o01[BLOCK]
    cdef int o11[BLOCK]
    cdef float wx[BLOCK]
    cdef float wy[BLOCK]
    cdef Level L = level(p, 0)
    cdef int W = L.width, H = L.height
    cdef bint repeat = p.repeat
    cdef Py_ssize_t k
    cdef double u, v, x, y, x0, y0
    cdef int i0, i1, j0, j1
    cdef float one = 1.0, fx, fy, gx, gy
    cdef const float* t00
    cdef const float* t10
    cdef const float* t01
    cdef const float* t11
    # Two branch-free copies of the index loop (repeat / clamp), so that each one vectorises.
    if repeat:
        for k in range(count):
            u = uv[2 * k]
            v = uv[2 * k + 1]
            u = u - floor(u)
            v = v - floor(v)
            x = u * W - 0.5
            y = v * H - 0.5
            x0 = floor(x)
            y0 = floor(y)
            wx[k] = <float>(x - x0)
            wy[k] = <float>(y - y0)
            i0 = <int>x0
            j0 = <int>y0
            # After the wrap the left / top index is -1 .. W - 1 and -1 wraps to W - 1; only a
            # non-finite uv gives anything else (inf - floor(inf) is NaN, which converts to INT_MIN
            # on x86 and 0 on ARM), and the same select sends every negative index to W - 1: no
            # index leaves the level, at no cost over the plain wrap.
            i0 = W - 1 if i0 < 0 else i0
            j0 = H - 1 if j0 < 0 else j0
            i1 = i0 + 1
            j1 = j0 + 1
            i1 = i1 - W if i1 >= W else i1
            j1 = j1 - H if j1 >= H else j1
            o00[k] = (j0 * W + i0) * 4
            o10[k] = (j0 * W + i1) * 4
            o01[k] = (j1 * W + i0) * 4
            o11[k] = (j1 * W + i1) * 4
    else:
        for k in range(count):
            u = uv[2 * k]
            v = uv[2 * k + 1]
            u = u if u > -1.0 else -1.0  # NaN fails the compare: -1
            u = u if u < 2.0 else 2.0
            v = v if v > -1.0 else -1.0
            v = v if v < 2.0 else 2.0
            x = u * W - 0.5
            y = v * H - 0.5
            x0 = floor(x)
            y0 = floor(y)
            wx[k] = <float>(x - x0)
            wy[k] = <float>(y - y0)
            i0 = <int>x0
            j0 = <int>y0
            i1 = i0 + 1
            j1 = j0 + 1
            i0 = i0 if i0 > 0 else 0
            i0 = i0 if i0 < W else W - 1
            j0 = j0 if j0 > 0 else 0
            j0 = j0 if j0 < H else H - 1
            i1 = i1 if i1 > 0 else 0
            i1 = i1 if i1 < W else W - 1
            j1 = j1 if j1 > 0 else 0
            j1 = j1 if j1 < H else H - 1
            o00[k] = (j0 * W + i0) * 4
            o10[k] = (j0 * W + i1) * 4
            o01[k] = (j1 * W + i0) * 4
            o11[k] = (j1 * W + i1) * 4
    # Every sample's four texels asked for before the first blend, so that the block's cache
    # misses overlap instead of each blend waiting for its own (albedo pass of the bench view,
    # 1 thread: 10.6-12.5 -> 5.2-5.9 ms; the two left texels alone: 5.3-6.8 ms, since the right
    # ones are in the next cache line for one sample in four).
    for k in range(count):
        prefetch(L.texels + o00[k])
        prefetch(L.texels + o01[k])
        prefetch(L.texels + o10[k])
        prefetch(L.texels + o11[k])
    for k in range(count):
        fx = wx[k]
        fy = wy[k]
        gx = one - fx
        gy = one - fy
        t00 = L.texels + o00[k]
        t10 = L.texels + o10[k]
        t01 = L.texels + o01[k]
        t11 = L.texels + o11[k]
        blend4(t00, t10, t01, t11, gx * gy, fx * gy, gx * fy, fx * fy, &res[4 * k])


cdef void bilinear_block_store(const Pyramid* p, const real* uv, Py_ssize_t start, Py_ssize_t N, float* out,
                               int channels) noexcept nogil:
    """Block ``[start, start + BLOCK)`` of :func:`sample`'s bilinear path."""
    cdef float res[4 * BLOCK]
    cdef Py_ssize_t count = N - start if N - start < BLOCK else BLOCK
    cdef Py_ssize_t k
    bilinear_block(p, uv + 2 * start, count, res)
    for k in range(count):
        store(&res[4 * k], out + (start + k) * channels, channels)


@cython.boundscheck(False)
@cython.wraparound(False)
def sample(const float[::1] packed, const long long[::1] level_offset, const int[::1] level_width,
           const int[::1] level_height, const real[:, ::1] uv,
           const real[:, ::1] duv_dx, const real[:, ::1] duv_dy,
           float[:, ::1] out, int filter, bint repeat, int num_threads):
    """Sample ``out[n] = tex(uv[n])``; ``filter`` 0 nearest, 1 bilinear (level 0), 2 trilinear.

    Texels are stored as 4 floats (RGBA-padded) so that the channel loop is one vector operation;
    ``out`` has 1 to 4 columns (the texture's channels).  Trilinear picks the level of detail
    ``log2(rho)`` with ``rho`` the longer of the two screen derivatives of uv measured in level-0
    texels (OpenGL's isotropic rule), clamped to the pyramid; ``duv_dx``/``duv_dy`` are read only then.
    """
    cdef Py_ssize_t N = uv.shape[0]
    cdef Py_ssize_t n
    cdef int channels = out.shape[1]
    cdef Pyramid p
    if channels > 4 or channels < 1:
        raise ValueError("textures have 1 to 4 channels")
    if N == 0:
        return
    if filter == TRILINEAR and (duv_dx.shape[0] != N or duv_dy.shape[0] != N):
        raise ValueError("trilinear sampling needs uv derivatives for every sample")
    p = make_pyramid(packed, level_offset, level_width, level_height, repeat)
    if filter == TRILINEAR:
        for n in prange(N, nogil=True, num_threads=num_threads, schedule="static"):
            sample_trilinear(&p, uv[n, 0], uv[n, 1], duv_dx[n, 0], duv_dx[n, 1], duv_dy[n, 0], duv_dy[n, 1],
                             &out[n, 0], channels)
    elif filter == BILINEAR:
        for n in prange((N + BLOCK - 1) // BLOCK, nogil=True, num_threads=num_threads, schedule="dynamic", chunksize=4):
            bilinear_block_store(&p, &uv[0, 0], n * BLOCK, N, &out[0, 0], channels)
    else:
        for n in prange(N, nogil=True, num_threads=num_threads, schedule="static"):
            sample_nearest(&p, uv[n, 0], uv[n, 1], &out[n, 0], channels)


@cython.boundscheck(False)
@cython.wraparound(False)
def encode_scatter(const int[::1] pixel, const float[:, ::1] colour, const unsigned char[::1] lut,
                   const unsigned char[::1] background, unsigned char[:, ::1] image, int num_threads):
    """Fill ``image`` (flat ``(H * W, C)`` uint8) with ``background`` (C bytes; skipped when empty),
    then ``image[pixel[n]] = lut[round(clamp(colour[n], 0, 1) * (len(lut) - 1))]`` per channel.

    ``lut`` maps linear intensities to encoded (sRGB) bytes.
    """
    cdef Py_ssize_t N = pixel.shape[0], n, P = image.shape[0]
    cdef int C = colour.shape[1], c
    cdef float top = lut.shape[0] - 1
    if image.shape[1] != C:
        raise ValueError("encode_scatter: image and colours have different channel counts")
    if P == 0:
        return
    # Raw pointers held in locals: byte stores may alias any memory, so reading through the
    # memoryview structs would reload their fields after every store.
    cdef unsigned char* img = &image[0, 0]
    cdef const unsigned char* table = &lut[0]
    cdef const float* col
    cdef const int* pix
    if background.shape[0] == C:
        with nogil:
            if fill_items(img, P, &background[0], C, num_threads) != 0:
                with gil:
                    raise MemoryError("encode_scatter: no memory for the background pattern")
    if N == 0:
        return
    col = &colour[0, 0]
    pix = &pixel[0]
    for n in prange(N, nogil=True, num_threads=num_threads, schedule="static"):
        for c in range(C):
            img[<Py_ssize_t>pix[n] * C + c] = encode(col[n * C + c], table, top)


cdef inline void encode_texel(const Pyramid* p, int filter, double u, double v, double dudx, double dvdx,
                              double dudy, double dvdy, const unsigned char* table, float top,
                              unsigned char* out) noexcept nogil:
    cdef float texel[4]
    # Bilinear never gets here: it has its own block path (bilinear_block_encode).
    if filter == TRILINEAR:
        sample_trilinear(p, u, v, dudx, dvdx, dudy, dvdy, texel, 3)
    else:
        sample_nearest(p, u, v, texel, 3)
    out[0] = encode(texel[0], table, top)
    out[1] = encode(texel[1], table, top)
    out[2] = encode(texel[2], table, top)


cdef void bilinear_block_encode(const Pyramid* p, const float* uv, const int* pixel, Py_ssize_t start,
                                Py_ssize_t N, const unsigned char* table, float top, unsigned char* img) noexcept nogil:
    """Block ``[start, start + BLOCK)`` of :func:`sample_encode`'s bilinear path."""
    cdef float res[4 * BLOCK]
    cdef int index[4 * BLOCK]
    cdef Py_ssize_t count = N - start if N - start < BLOCK else BLOCK
    cdef Py_ssize_t k
    cdef unsigned char* o
    bilinear_block(p, uv + 2 * start, count, res)
    # Table indices of all four channels in one vectorised loop (alpha's is computed and unused:
    # cheaper than a stride-3 loop), then the table reads and byte stores.
    for k in range(4 * count):
        index[k] = encode_index(res[k], top)
    for k in range(count):
        o = img + 3 * <Py_ssize_t>pixel[start + k]
        o[0] = table[index[4 * k]]
        o[1] = table[index[4 * k + 1]]
        o[2] = table[index[4 * k + 2]]


@cython.boundscheck(False)
@cython.wraparound(False)
def sample_encode(const float[::1] packed, const long long[::1] level_offset, const int[::1] level_width,
                  const int[::1] level_height, const int[::1] pixel, const float[:, ::1] uv,
                  const float[:, ::1] duv_dx, const float[:, ::1] duv_dy, int filter, bint repeat,
                  const unsigned char[::1] lut, const unsigned char[::1] background,
                  unsigned char[:, ::1] image, int num_threads):
    """The unlit path in one pass: ``image[pixel[n]] = lut(tex(uv[n]))`` (RGB), background elsewhere.

    Same filters as :func:`sample` (the same inline helpers); no colour buffer is written, which is
    what an unlit frame saves.  ``image`` is the flat ``(H * W, 3)`` uint8 frame.
    """
    cdef Py_ssize_t N = pixel.shape[0], n, P = image.shape[0]
    cdef Pyramid p
    cdef float top = lut.shape[0] - 1
    if image.shape[1] != 3 or background.shape[0] != 3:
        raise ValueError("sample_encode writes RGB frames")
    if P == 0:
        return
    cdef unsigned char* img = &image[0, 0]
    cdef const unsigned char* table = &lut[0]
    cdef const unsigned char* bg = &background[0]
    with nogil:
        if fill_items(img, P, bg, 3, num_threads) != 0:
            with gil:
                raise MemoryError("sample_encode: no memory for the background pattern")
    if N == 0:
        return
    if filter == TRILINEAR and (duv_dx.shape[0] != N or duv_dy.shape[0] != N):
        raise ValueError("trilinear sampling needs uv derivatives for every sample")
    p = make_pyramid(packed, level_offset, level_width, level_height, repeat)
    cdef const float* uvp = &uv[0, 0]
    cdef const int* pix = &pixel[0]
    if filter == BILINEAR:
        for n in prange((N + BLOCK - 1) // BLOCK, nogil=True, num_threads=num_threads, schedule="dynamic", chunksize=4):
            bilinear_block_encode(&p, uvp, pix, n * BLOCK, N, table, top, img)
        return
    for n in prange(N, nogil=True, num_threads=num_threads, schedule="static"):
        encode_texel(&p, filter, uvp[2 * n], uvp[2 * n + 1],
                     duv_dx[n, 0] if filter == TRILINEAR else 0.0, duv_dx[n, 1] if filter == TRILINEAR else 0.0,
                     duv_dy[n, 0] if filter == TRILINEAR else 0.0, duv_dy[n, 1] if filter == TRILINEAR else 0.0,
                     table, top, img + 3 * <Py_ssize_t>pix[n])


@cython.boundscheck(False)
@cython.wraparound(False)
def compose_scatter(const int[::1] pixel, const float[:, ::1] colour, const float[::1] background,
                    float[:, ::1] image, int num_threads):
    """Fill ``image`` (flat ``(H * W, C)`` float32) with ``background`` (C floats), then
    ``image[pixel[n]] = colour[n]``: the linear frame, without NumPy's fancy-index scatter."""
    cdef Py_ssize_t N = pixel.shape[0], n, P = image.shape[0]
    cdef int C = colour.shape[1], c
    if image.shape[1] != C or background.shape[0] != C:
        raise ValueError("compose_scatter: image, colours and background have different channel counts")
    if P == 0:
        return
    cdef float* img = &image[0, 0]
    cdef const float* bg = &background[0]
    cdef const float* col
    cdef const int* pix
    with nogil:
        if fill_items(<unsigned char*>img, P, <const unsigned char*>bg, C * sizeof(float), num_threads) != 0:
            with gil:
                raise MemoryError("compose_scatter: no memory for the background pattern")
    if N == 0:
        return
    col = &colour[0, 0]
    pix = &pixel[0]
    for n in prange(N, nogil=True, num_threads=num_threads, schedule="static"):
        for c in range(C):
            img[<Py_ssize_t>pix[n] * C + c] = col[n * C + c]
