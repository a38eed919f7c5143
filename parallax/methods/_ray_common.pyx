# cython: language_level=3
"""``kernel_rays``: the one entry of every ray kernel (the contract: ``_ray_common.pxd``).

It reads a ``RayBuffers`` and a height field, checks every array once (dtype, shape, contiguity,
alignment, byte order, writability) and hands the kernel a ``RayView`` of C pointers, so no
kernel unpacks or checks ray buffers itself.  Called with the GIL, once per kernel call.
"""

cimport numpy as cnp

cnp.import_array()

#: The float arrays, in and out: one dtype, float32 (``resolve``) or float64 (``trace``).
_REALS = ("uv0", "view", "uv", "w", "t")
#: The int32 outputs.
_COUNTS = ("iterations", "height_fetches", "map_fetches")


cdef class KernelRays:
    """A ``RayView`` and the arrays its pointers point into (built by :func:`kernel_rays`)."""
    pass


cdef cnp.ndarray _array(str kernel, str name, object a, int typenum, str dtype, int ndim, bint writable):
    """``a`` checked: a NumPy array of ``typenum`` in native byte order with ``ndim`` dimensions,
    C-contiguous, aligned and, for an output, writable."""
    if not isinstance(a, cnp.ndarray):
        raise TypeError(f"{kernel}: {name} must be a NumPy array, got {type(a).__name__}")
    cdef cnp.ndarray arr = <cnp.ndarray>a
    if cnp.PyArray_TYPE(arr) != typenum or not cnp.PyArray_ISNOTSWAPPED(arr):
        raise ValueError(f"{kernel}: {name} must be {dtype} (native byte order), got {arr.dtype}")
    if cnp.PyArray_NDIM(arr) != ndim:
        raise ValueError(f"{kernel}: {name} must have {ndim} dimension{'s' if ndim > 1 else ''}, got shape "
                         f"{(<object>arr).shape}")
    if not (cnp.PyArray_IS_C_CONTIGUOUS(arr) and cnp.PyArray_ISALIGNED(arr)):
        raise ValueError(f"{kernel}: {name} must be C-contiguous and aligned")
    if writable and not cnp.PyArray_ISWRITEABLE(arr):
        raise ValueError(f"{kernel}: {name} is an output and must be writable")
    return arr


cdef inline void _rows(str kernel, str name, cnp.ndarray arr, Py_ssize_t n, Py_ssize_t cols) except *:
    """``arr`` holds ``n`` rays: shape ``(n,)`` (``cols = 0``) or ``(n, cols)``."""
    cdef cnp.npy_intp* dims = cnp.PyArray_DIMS(arr)
    if dims[0] != n or (cols > 0 and dims[1] != cols):
        want = f"({n},)" if cols == 0 else f"({n}, {cols})"
        raise ValueError(f"{kernel}: {name} must have shape {want} (one row per ray of uv0), got {(<object>arr).shape}")


cdef KernelRays kernel_rays(str kernel, object rays, object heightfield, int num_threads):
    """Check ``rays`` (a ``RayBuffers``) and ``heightfield`` for ``kernel`` (its name, for the
    errors) and return their ``RayView``; see ``_ray_common.pxd`` for what is checked."""
    cdef KernelRays k = KernelRays.__new__(KernelRays)
    cdef RayView* v = &k.view
    cdef dict a = {}
    for name in _REALS + ("hit",) + _COUNTS + ("path", "path_len"):
        try:
            a[name] = getattr(rays, name)
        except AttributeError:
            raise TypeError(f"{kernel}: rays must be a RayBuffers, got a {type(rays).__name__} without "
                            f"{name!r}") from None
    uv0 = a["uv0"]
    if not isinstance(uv0, cnp.ndarray):
        raise TypeError(f"{kernel}: uv0 must be a NumPy array, got {type(uv0).__name__}")
    cdef int real_type = cnp.PyArray_TYPE(<cnp.ndarray>uv0)
    if real_type != cnp.NPY_FLOAT64 and real_type != cnp.NPY_FLOAT32:
        raise ValueError(f"{kernel}: uv0 must be float32 or float64, got {uv0.dtype}")
    v.f64 = real_type == cnp.NPY_FLOAT64
    cdef str real_name = "float64" if v.f64 else "float32 (the dtype of uv0)"
    cdef dict arr = {}
    for name in _REALS:
        arr[name] = _array(kernel, name, a[name], real_type, real_name, 2 if name in ("uv0", "view", "uv") else 1,
                           name not in ("uv0", "view"))
    arr["hit"] = _array(kernel, "hit", a["hit"], cnp.NPY_UINT8, "uint8", 1, True)
    for name in _COUNTS:
        arr[name] = _array(kernel, name, a[name], cnp.NPY_INT32, "int32", 1, True)
    v.n = cnp.PyArray_DIMS(<cnp.ndarray>arr["uv0"])[0]
    for name in _REALS + ("hit",) + _COUNTS:
        _rows(kernel, name, arr[name], v.n, 3 if name == "view" else (2 if name in ("uv0", "uv") else 0))

    # Recording: both buffers or neither.
    v.path = NULL
    v.path_len = NULL
    v.capacity = 0
    if (a["path"] is None) != (a["path_len"] is None):
        raise ValueError(f"{kernel}: path and path_len go together (recording), got only "
                         f"{'path' if a['path'] is not None else 'path_len'}")
    cdef cnp.ndarray path, path_len
    if a["path"] is not None:
        path = _array(kernel, "path", a["path"], cnp.NPY_FLOAT64, "float64", 3, True)
        path_len = _array(kernel, "path_len", a["path_len"], cnp.NPY_INT32, "int32", 1, True)
        if cnp.PyArray_DIMS(path)[0] != v.n or cnp.PyArray_DIMS(path)[2] != 3:
            raise ValueError(f"{kernel}: path must have shape ({v.n}, K, 3) for the {v.n} rays, got {(<object>path).shape}")
        _rows(kernel, "path_len", path_len, v.n, 0)
        if cnp.PyArray_DIMS(path)[1] > 2147483647:
            raise ValueError(f"{kernel}: path records at most 2^31 - 1 samples per ray, got {(<object>path).shape[1]}")
        arr["path"] = path
        arr["path_len"] = path_len
        if v.n > 0:
            v.path = <double*>cnp.PyArray_DATA(path)
            v.path_len = <int*>cnp.PyArray_DATA(path_len)
            v.capacity = <int>cnp.PyArray_DIMS(path)[1]

    # The height field.
    cdef cnp.ndarray heights = _array(kernel, "heightfield.heights", heightfield.heights, cnp.NPY_FLOAT32, "float32", 2, False)
    cdef cnp.npy_intp rows = cnp.PyArray_DIMS(heights)[0], cols = cnp.PyArray_DIMS(heights)[1]
    if rows < 1 or cols < 1 or rows * cols > 2147483647:
        raise ValueError(f"{kernel}: the height map must have 1 to 2^31 - 1 texels, got {cols}x{rows}")
    addressing = heightfield.addressing
    if addressing != "repeat" and addressing != "clamp":
        raise ValueError(f"{kernel}: addressing must be 'repeat' or 'clamp', got {addressing!r}")
    cdef double depth = float(heightfield.depth)
    if not (depth > 0.0 and depth <= 1e300):
        raise ValueError(f"{kernel}: depth must be positive and finite, got {depth!r} (a flat relief runs no kernel)")
    if num_threads < 1:
        raise ValueError(f"{kernel}: num_threads must be >= 1, got {num_threads}")
    arr["heights"] = heights
    v.hm.texels = <const float*>cnp.PyArray_DATA(heights)
    v.hm.width = <int>cols
    v.hm.height = <int>rows
    v.hm.repeat = addressing == "repeat"
    v.depth = depth
    v.num_threads = num_threads

    # The pointers (the arrays stay referenced by ``k.held`` while the kernel runs).
    if v.f64:
        v.r64.uv0 = <const double*>cnp.PyArray_DATA(arr["uv0"])
        v.r64.view = <const double*>cnp.PyArray_DATA(arr["view"])
        v.r64.uv = <double*>cnp.PyArray_DATA(arr["uv"])
        v.r64.w = <double*>cnp.PyArray_DATA(arr["w"])
        v.r64.t = <double*>cnp.PyArray_DATA(arr["t"])
    else:
        v.r32.uv0 = <const float*>cnp.PyArray_DATA(arr["uv0"])
        v.r32.view = <const float*>cnp.PyArray_DATA(arr["view"])
        v.r32.uv = <float*>cnp.PyArray_DATA(arr["uv"])
        v.r32.w = <float*>cnp.PyArray_DATA(arr["w"])
        v.r32.t = <float*>cnp.PyArray_DATA(arr["t"])
    v.hit = <unsigned char*>cnp.PyArray_DATA(arr["hit"])
    v.iterations = <int*>cnp.PyArray_DATA(arr["iterations"])
    v.height_fetches = <int*>cnp.PyArray_DATA(arr["height_fetches"])
    v.map_fetches = <int*>cnp.PyArray_DATA(arr["map_fetches"])
    k.held = tuple(arr.values())
    return k


cdef void leave_unread(KernelRays k, object rays, bint answers=False):
    """Set to NULL the output pointers of ``k.view`` that ``rays.unread`` names (``RayBuffers.unread``):
    ``t``, and the three counts when all three are unread; with ``answers`` (a kernel that can
    leave them), ``w`` and ``hit`` too.  The one place that reads ``unread``.  A kernel whose answer
    writes check for NULL (``answer_level_ray`` does), or that turns the pointers into flags (the
    offset kernel), then leaves those outputs as they were."""
    unread = getattr(rays, "unread", ())
    if "t" in unread:
        k.view.r32.t = NULL
        k.view.r64.t = NULL
    if {"iterations", "height_fetches", "map_fetches"} <= set(unread):
        k.view.iterations = NULL
        k.view.height_fetches = NULL
        k.view.map_fetches = NULL
    if answers and "w" in unread:
        k.view.r32.w = NULL
        k.view.r64.w = NULL
    if answers and "hit" in unread:
        k.view.hit = NULL
