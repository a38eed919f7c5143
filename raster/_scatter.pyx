# cython: language_level=3
"""Scatter-add of per-fragment counts into per-pixel counter arrays (the hot part of counting), and
the finiteness test of fragment buffers."""

cimport cython
from cython.parallel cimport prange

ctypedef fused count_t:
    int
    long long
    unsigned char

ctypedef fused float_t:
    float
    double


DEF CHUNK = 65536


@cython.boundscheck(False)
@cython.wraparound(False)
def scatter_add(const int[::1] pixel, const count_t[::1] values, long long[::1] out, int num_threads=1):
    """``out[pixel[n]] += values[n]`` for every n, duplicates included.

    When ``pixel`` is strictly increasing (one fragment per pixel in screen order, as
    ``rasterize`` makes them) no two fragments share a pixel, and the adds run in parallel; any
    other order is added serially, so the result is exact and the same for every thread count.
    Raises IndexError naming the first pixel index outside ``out``.
    """
    cdef Py_ssize_t N = pixel.shape[0], n, P = out.shape[0], chunks, c, lo, hi
    cdef Py_ssize_t unsorted = 0
    if values.shape[0] != N:
        raise ValueError(f"scatter_add: {values.shape[0]} values for {N} pixels")
    if N == 0:
        return
    chunks = (N + CHUNK - 1) // CHUNK
    with nogil:
        # Strictly increasing?  Each chunk checks its own pairs and the pair across its start.
        if num_threads > 1 and N > CHUNK:
            for c in prange(chunks, num_threads=num_threads, schedule="static"):
                lo = c * CHUNK
                hi = lo + CHUNK if lo + CHUNK < N else N
                for n in range(lo if lo > 0 else 1, hi):
                    if pixel[n] <= pixel[n - 1]:
                        unsorted += 1  # a reduction over the chunks
                        break
        else:
            unsorted = 1
    if not unsorted and 0 <= pixel[0] and pixel[N - 1] < P:
        with nogil:
            for c in prange(chunks, num_threads=num_threads, schedule="static"):
                lo = c * CHUNK
                hi = lo + CHUNK if lo + CHUNK < N else N
                for n in range(lo, hi):
                    out[pixel[n]] += values[n]
        return
    with nogil:
        for n in range(N):
            if pixel[n] < 0 or pixel[n] >= P:
                break
            out[pixel[n]] += values[n]
        else:
            n = N
    if n < N:
        raise IndexError(f"scatter_add: pixel index {pixel[n]} outside a frame of {P} pixels")


@cython.boundscheck(False)
@cython.wraparound(False)
def mark(const int[::1] pixel, unsigned char[::1] mask):
    """``mask[pixel[n]] = 1`` for every n (a boolean mask viewed as bytes): NumPy's fancy-index
    assignment of the same takes ~2 ms for a 1280x720 frame, this loop a tenth of that.

    Raises IndexError naming the first pixel index outside ``mask``.
    """
    cdef Py_ssize_t N = pixel.shape[0], n, P = mask.shape[0]
    with nogil:
        for n in range(N):
            if pixel[n] < 0 or pixel[n] >= P:
                break
            mask[pixel[n]] = 1
        else:
            n = N
    if n < N:
        raise IndexError(f"mark: pixel index {pixel[n]} outside a frame of {P} pixels")


DEF FINITE_CHUNK = 65536


@cython.boundscheck(False)
@cython.wraparound(False)
def count_nonfinite(const float_t[::1] values, int num_threads=1):
    """How many of ``values`` are NaN or infinite: the exponent field is all ones exactly for those.

    One parallel pass over the bits (integer compares, which vectorise; NumPy's float64 sum of a
    float32 buffer converts it first and runs on one thread: 1.5 ms for a frame's uv and view
    against about 0.2 ms here).  The count is exact, so it is the same for every thread count.
    """
    cdef Py_ssize_t N = values.shape[0], chunks = (N + FINITE_CHUNK - 1) // FINITE_CHUNK, c, n, lo, hi
    cdef Py_ssize_t bad = 0, chunk_bad
    cdef const unsigned int* bits32
    cdef const unsigned long long* bits64
    if N == 0:
        return 0
    if float_t is float:
        bits32 = <const unsigned int*>&values[0]
    else:
        bits64 = <const unsigned long long*>&values[0]
    for c in prange(chunks, nogil=True, num_threads=num_threads, schedule="static"):
        lo = c * FINITE_CHUNK
        hi = lo + FINITE_CHUNK if lo + FINITE_CHUNK < N else N
        chunk_bad = 0
        if float_t is float:
            for n in range(lo, hi):
                chunk_bad = chunk_bad + ((bits32[n] & 0x7f800000u) == 0x7f800000u)
        else:
            for n in range(lo, hi):
                chunk_bad = chunk_bad + ((bits64[n] & 0x7ff0000000000000ull) == 0x7ff0000000000000ull)
        bad += chunk_bad
    return bad
