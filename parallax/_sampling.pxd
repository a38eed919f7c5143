# cython: language_level=3
"""Inline height-map sampling shared by every parallax kernel (one implementation of the surface).

The surface is the bilinear interpolation of texel heights at texel centres
((i + 0.5) / W, (j + 0.5) / H), with repeat (wrap) or clamp (edge texel) addressing: exactly
``HeightField.sample``.  Everything here is C: no Python objects, callable without the GIL.
"""

from libc.math cimport floor

cdef struct HeightMap:
    const float* texels   # row-major (height, width), row 0 = top (v = 0)
    int width
    int height
    bint repeat           # True: repeat addressing; False: clamp


cdef inline HeightMap height_map(const float[:, ::1] heights, bint repeat) noexcept:
    """The kernel view of a ``HeightField.heights`` array (called with the GIL, before a loop)."""
    cdef HeightMap m
    m.texels = &heights[0, 0]
    m.width = <int>heights.shape[1]
    m.height = <int>heights.shape[0]
    m.repeat = repeat
    return m


cdef inline int wrap_index(long long i, int n) noexcept nogil:
    """``i`` modulo ``n``, non-negative."""
    cdef long long r = i % n
    if r < 0:
        r += n
    return <int>r


cdef inline int clamp_index(long long i, int n) noexcept nogil:
    if i < 0:
        return 0
    if i >= n:
        return n - 1
    return <int>i


cdef inline double texel(const HeightMap* m, long long i, long long j) noexcept nogil:
    """Height of texel (column i, row j) under the map's addressing."""
    cdef int ii, jj
    if m.repeat:
        ii = wrap_index(i, m.width)
        jj = wrap_index(j, m.height)
    else:
        ii = clamp_index(i, m.width)
        jj = clamp_index(j, m.height)
    return m.texels[<Py_ssize_t>jj * m.width + ii]


cdef inline double bilinear_height(const HeightMap* m, double u, double v) noexcept nogil:
    """h(u, v): bilinear height at texture coordinates (u, v), in [0, 1].

    The neighbour indices are found with compares (cmov), not integer division: after the wrap
    below, the left/top texel index lies in [-1, n - 1] (repeat) or [-n - 2, 2n] (clamp), for
    any input (NaN and infinities included).
    Identical, bit for bit, to ``texel()`` on the four corners.
    """
    cdef double x, y, fx, fy, x0, y0
    cdef int W = m.width, H = m.height
    cdef int i0, i1, j0, j1
    # Bring (u, v) into a range where the integer conversion cannot overflow.  The clamps are
    # written ``not (x >= lo)`` so that NaN (and inf - floor(inf), which is NaN) lands on the
    # bound too: no input, finite or not, indexes outside the texels.  For finite uv they change
    # nothing (a wrapped coordinate is already in [0, 1]).
    if m.repeat:
        u = u - floor(u)
        v = v - floor(v)
        if not (u >= 0.0):
            u = 0.0
        if not (v >= 0.0):
            v = 0.0
    else:
        if not (u >= -1.0):
            u = -1.0
        elif u > 2.0:
            u = 2.0
        if not (v >= -1.0):
            v = -1.0
        elif v > 2.0:
            v = 2.0
    x = u * W - 0.5
    y = v * H - 0.5
    x0 = floor(x)
    y0 = floor(y)
    fx = x - x0
    fy = y - y0
    i0 = <int>x0
    j0 = <int>y0
    i1 = i0 + 1
    j1 = j0 + 1
    if m.repeat:
        i0 = i0 + W if i0 < 0 else i0
        j0 = j0 + H if j0 < 0 else j0
        i1 = i1 - W if i1 >= W else i1
        j1 = j1 - H if j1 >= H else j1
    else:
        i0 = 0 if i0 < 0 else (W - 1 if i0 >= W else i0)
        i1 = 0 if i1 < 0 else (W - 1 if i1 >= W else i1)
        j0 = 0 if j0 < 0 else (H - 1 if j0 >= H else j0)
        j1 = 0 if j1 < 0 else (H - 1 if j1 >= H else j1)
    cdef const float* row0 = m.texels + <Py_ssize_t>j0 * W
    cdef const float* row1 = m.texels + <Py_ssize_t>j1 * W
    cdef double h00 = row0[i0]
    cdef double h10 = row0[i1]
    cdef double h01 = row1[i0]
    cdef double h11 = row1[i1]
    return (h00 * (1.0 - fx) + h10 * fx) * (1.0 - fy) + (h01 * (1.0 - fx) + h11 * fx) * fy
