# cython: language_level=3
"""Scatter-add of per-fragment counts into per-pixel counter arrays (the hot part of counting)."""

cimport cython
from cython.parallel cimport prange

ctypedef fused count_t:
    int
    long long
    unsigned char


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
