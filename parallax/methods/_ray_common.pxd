# cython: language_level=3
"""The entry contract of the ray kernels of ``parallax.methods``, and the inline helpers they share.

Entry contract.  Every kernel is called the same way, by its method's ``run``::

    offset_kernel(rays, heightfield, limit=p.limit, scale_bias=p.scale_bias, num_threads=num_threads)

``rays`` is the call's ``RayBuffers`` (``parallax/method.py``), ``heightfield`` its height field
(anything with ``heights``, ``addressing`` and ``depth``: a ``HeightField``); the method's options
follow, keyword-only and without defaults (``run`` states each one, and no two can be swapped).
The kernel's first line hands both to ``kernel_rays`` (``_ray_common.pyx``), the one function that
reads, checks and unpacks them:

* ``uv0``, ``view``, ``uv``, ``w``, ``t`` all float32 (``resolve``) or all float64 (``trace``),
  ``hit`` uint8, ``iterations``, ``height_fetches``, ``map_fetches`` and ``path_len`` int32,
  ``path`` float64, the heights float32: NumPy arrays, C-contiguous, aligned, native byte order,
  the outputs writable;
* ``uv0`` and ``uv`` (N, 2), ``view`` (N, 3), the others (N,); ``path`` (N, K, 3) with
  ``path_len`` (N,), or both ``None`` (no recording);
* 1 to 2^31 - 1 texels, ``repeat`` or ``clamp`` addressing, a depth the ray slopes
  ``V.z / depth`` survive (``0 < depth <= 1e300``), ``num_threads >= 1``.

A broken rule is a ``ValueError`` (a ``TypeError`` for what is not an array or not a
``RayBuffers``) that names the kernel and the array.  ``kernel_rays`` returns a ``KernelRays``:
a ``RayView`` of C pointers to all of it (and references to the arrays, kept while it lives).  The
kernel checks its own options and data (a pyramid, maps), then calls its loop function once, with
the float arrays of the call's type::

    cdef KernelRays k = kernel_rays("offset_kernel", rays, heightfield, num_threads)
    if k.view.f64:
        offset_rays(&k.view, &k.view.r64, limit, reference)
    else:
        offset_rays(&k.view, &k.view.r32, limit, reference)

``offset_rays(const RayView* v, const Reals* x, ...)`` is fused over ``Reals``: ``x.uv0``,
``x.view``, ``x.uv``, ``x.w``, ``x.t`` have the call's float type (a tile function fused over
``real`` and called with them is specialised to it), ``v`` holds the rest.  It runs the kernel's
``prange`` on ``v.num_threads`` threads; nothing below it touches a Python object.

``real`` is the one fused float type of the ray arrays; every kernel computes in double internally.
"""

from parallax._sampling cimport HeightMap

from libc.math cimport sqrt, fabs, NAN

ctypedef fused real:
    float
    double


cdef struct Vec3:
    double x, y, z


cdef inline Vec3 plain_unit_view(double vx, double vy, double vz) noexcept nogil:
    """``unit_view``'s unscaled path alone, for a loop that vectorises (the full function's scaled
    branch, if-converted, would cost every lane three divisions: the offset kernel's set-up loop ran
    25 % slower): the same bits wherever that path applies (squared norm in [1e-280, 1e280]: every
    float32 view and every ordinary float64 one) and ``z = NaN`` elsewhere, the mark for the caller
    to redo that view with ``unit_view`` in a loop of its own."""
    cdef Vec3 d
    cdef double n2 = vx * vx + vy * vy + vz * vz
    cdef double inv
    if not (n2 >= 1e-280 and n2 <= 1e280):
        d.x = 0.0
        d.y = 0.0
        d.z = NAN
        return d
    inv = 1.0 / sqrt(n2)
    d.x = vx * inv
    d.y = vy * inv
    d.z = vz * inv
    return d


cdef inline Vec3 unit_view(double vx, double vy, double vz) noexcept nogil:
    """(vx, vy, vz) / |(vx, vy, vz)|; the zero vector for a zero or non-finite input (NaN, inf).

    A finite view whose squared norm would under- or overflow (``[1e-200, 0, -1e-200]``,
    ``[1e200, 0, -1e200]``) is first divided by its largest component, so it gives the same
    direction as the unit view.  Every view whose squared norm lies in [1e-280, 1e280] (all of
    float32's, and every ordinary float64 one) takes the unscaled path, bit for bit the
    arithmetic this function always had.  Returned by value so that, assigned inside ``prange``,
    it is private to each thread.
    """
    cdef Vec3 d
    cdef double n2 = vx * vx + vy * vy + vz * vz
    cdef double inv, m
    if not (n2 >= 1e-280 and n2 <= 1e280):  # also NaN: a non-finite component
        m = fabs(vx)
        if fabs(vy) > m:
            m = fabs(vy)
        if fabs(vz) > m:
            m = fabs(vz)
        if m > 0.0 and m <= 1.7976931348623157e308:
            vx = vx / m
            vy = vy / m
            vz = vz / m
            n2 = vx * vx + vy * vy + vz * vz  # in [1, 3] unless a component is NaN
        if not (n2 >= 1.0 and n2 <= 3.0):  # zero, NaN or infinite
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


cdef inline void answer_hit(Py_ssize_t i, double u, double v, double w, double t, int iterations,
                            int height_fetches, int map_fetches, real* uv_out, real* w_out, real* t_out,
                            unsigned char* hit_out, int* iterations_out, int* height_fetches_out,
                            int* map_fetches_out) noexcept nogil:
    """The answer of ray ``i`` that descends and ends at ``(u, v, w)``, ray parameter ``t``: a hit
    (the relief has a floor), with its counts; ``w`` is held at 0 from below (rounding at the
    floor: it stays in [0, 1]).  ``w_out``, ``t_out``, ``hit_out`` and the counts may be NULL
    (outputs the caller does not read, ``RayBuffers.unread``; the three counts together)."""
    uv_out[2 * i] = <real>u
    uv_out[2 * i + 1] = <real>v
    if w_out != NULL:
        w_out[i] = <real>(w if w > 0.0 else 0.0)
    if t_out != NULL:
        t_out[i] = <real>t
    if hit_out != NULL:
        hit_out[i] = 1
    if iterations_out != NULL:
        iterations_out[i] = iterations
        height_fetches_out[i] = height_fetches
        map_fetches_out[i] = map_fetches


cdef inline void answer_level_ray(Py_ssize_t i, double u, double v, double h, real* uv_out, real* w_out,
                                  real* t_out, unsigned char* hit_out, int* iterations_out,
                                  int* height_fetches_out, int* map_fetches_out) noexcept nogil:
    """The answer of ray ``i`` that does not descend (the ray model's convention): it stays at its
    entry point ``(u, v)``, ``w = 1``, ``t = 0``, and hits iff the height there, ``h`` (one height
    fetch), is 1.  ``map_fetches_out`` may be NULL (a method without a map), and ``w_out``,
    ``t_out``, ``hit_out`` and the counts may be NULL (outputs the caller does not read,
    ``RayBuffers.unread``)."""
    uv_out[2 * i] = <real>u
    uv_out[2 * i + 1] = <real>v
    if w_out != NULL:
        w_out[i] = 1.0
    if t_out != NULL:
        t_out[i] = 0.0
    if hit_out != NULL:
        hit_out[i] = 1 if h >= 1.0 else 0
    if iterations_out != NULL:
        iterations_out[i] = 1
    if height_fetches_out != NULL:
        height_fetches_out[i] = 1
    if map_fetches_out != NULL:
        map_fetches_out[i] = 0


cdef struct Reals32:
    # The float arrays of the rays, float32 (``resolve``): in (N, 2), (N, 3); out (N, 2), (N,), (N,).
    const float* uv0
    const float* view
    float* uv
    float* w
    float* t


cdef struct Reals64:
    # The same, float64 (``trace``).
    const double* uv0
    const double* view
    double* uv
    double* w
    double* t


ctypedef fused Reals:
    Reals32
    Reals64


cdef struct RayView:
    # One kernel call's rays and height field as C pointers (built by ``kernel_rays``; valid while
    # its ``KernelRays`` lives).  Ray i's uv is ``uv[2 * i]``, ``uv[2 * i + 1]``, its view
    # ``view[3 * i] ..``, its recorded path ``path + 3 * capacity * i``.
    Py_ssize_t n            # rays
    bint f64                # the float arrays are ``r64`` (float64) or ``r32`` (float32)
    Reals32 r32
    Reals64 r64
    unsigned char* hit
    int* iterations
    int* height_fetches
    int* map_fetches
    double* path            # (n, capacity, 3); NULL without recording (or without rays)
    int capacity
    int* path_len           # (n,); NULL exactly when ``path`` is
    HeightMap hm            # the height field's texels and addressing
    double depth            # > 0 and <= 1e300
    int num_threads         # >= 1


cdef class KernelRays:
    cdef RayView view
    cdef tuple held         # the arrays behind ``view``'s pointers


cdef KernelRays kernel_rays(str kernel, object rays, object heightfield, int num_threads)
cdef void leave_unread(KernelRays k, object rays, bint answers=*)
