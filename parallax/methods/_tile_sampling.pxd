# cython: language_level=3
"""The block sampler of the tiled ray kernels (``_tile_sampling.h``): ``bilinear_height`` of
``parallax/_sampling.pxd``, operation for operation, over a block of points, vectorised; the
header says why it is C."""

cdef extern from "parallax/methods/_tile_sampling.h" nogil:
    void sample_tile "parallax_sample_tile"(int count, const double* u, const double* v, double* height,
                                            const float* texels, int W, int H, int repeat)
