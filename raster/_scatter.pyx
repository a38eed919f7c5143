# cython: language_level=3
"""Scatter-add of per-fragment counts into per-pixel counter arrays (the hot part of counting)."""

cimport cython

ctypedef fused count_t:
    int
    long long
    unsigned char


@cython.boundscheck(False)
@cython.wraparound(False)
def scatter_add(const int[::1] pixel, const count_t[::1] values, long long[::1] out):
    """``out[pixel[n]] += values[n]`` for every n, duplicates included (serial: exact for any input).

    Raises IndexError naming the first pixel index outside ``out``.
    """
    cdef Py_ssize_t N = pixel.shape[0], n, P = out.shape[0]
    if values.shape[0] != N:
        raise ValueError(f"scatter_add: {values.shape[0]} values for {N} pixels")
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
