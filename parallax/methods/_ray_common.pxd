# cython: language_level=3
"""Inline helpers shared by the ray-marching kernels of ``parallax.methods`` (C only, nogil).

``real`` is the one fused float type of the ray arrays (``RayBuffers``: float32 from ``resolve``,
float64 from ``trace``); every kernel computes in double internally.
"""

from libc.math cimport sqrt

ctypedef fused real:
    float
    double


cdef struct Vec3:
    double x, y, z


cdef inline Vec3 unit_view(double vx, double vy, double vz) noexcept nogil:
    """(vx, vy, vz) / |(vx, vy, vz)|; the zero vector for a zero (or non-finite-norm) input.

    Returned by value so that, assigned inside ``prange``, it is private to each thread.
    """
    cdef Vec3 d
    cdef double n2 = vx * vx + vy * vy + vz * vz
    cdef double inv
    if not (n2 > 0.0):
        d.x = 0.0
        d.y = 0.0
        d.z = 0.0
        return d
    inv = 1.0 / sqrt(n2)
    d.x = vx * inv
    d.y = vy * inv
    d.z = vz * inv
    return d


cdef inline void record_point(double* path, int capacity, int* k, double u, double v, double w) noexcept nogil:
    """Append (u, v, w) to one ray's path row (``path`` points at ``capacity`` x 3 doubles)."""
    if path != NULL and k[0] < capacity:
        path[3 * k[0]] = u
        path[3 * k[0] + 1] = v
        path[3 * k[0] + 2] = w
    k[0] += 1
