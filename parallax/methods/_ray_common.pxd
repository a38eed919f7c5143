# cython: language_level=3
"""Inline helpers shared by the ray-marching kernels of ``parallax.methods`` (C only, nogil).

``real`` is the one fused float type of the ray arrays (``RayBuffers``: float32 from ``resolve``,
float64 from ``trace``); every kernel computes in double internally.
"""

from libc.math cimport sqrt

ctypedef fused real:
    float
    double


cdef inline bint unit_view(double vx, double vy, double vz, double* out) noexcept nogil:
    """Normalise (vx, vy, vz) into ``out[0..2]``; False (and ``out`` = 0) for a zero vector."""
    cdef double n2 = vx * vx + vy * vy + vz * vz
    cdef double inv
    if not (n2 > 0.0):
        out[0] = 0.0
        out[1] = 0.0
        out[2] = 0.0
        return False
    inv = 1.0 / sqrt(n2)
    out[0] = vx * inv
    out[1] = vy * inv
    out[2] = vz * inv
    return True


cdef inline void record_point(double* path, int capacity, int* k, double u, double v, double w) noexcept nogil:
    """Append (u, v, w) to one ray's path row (``path`` points at ``capacity`` x 3 doubles)."""
    if path != NULL and k[0] < capacity:
        path[3 * k[0]] = u
        path[3 * k[0] + 1] = v
        path[3 * k[0] + 2] = w
    k[0] += 1
