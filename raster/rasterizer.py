"""``rasterize``: meshes and a camera in, a :class:`~raster.Fragments` buffer out.

The vertex stage (clip positions, tangent frames, the per-triangle edge table) and clipping, scan
conversion, the fragment list and interpolation all run in the Cython kernels of
:mod:`raster._raster`, without the GIL, the per-pixel ones in parallel; Python only checks the
inputs and allocates the outputs.
"""

from __future__ import annotations

import threading

import numpy as np

from . import _raster
from .camera import Camera
from .counters import Counters, declare_counter
from .fragments import ATTRIBUTES, Fragments
from .mesh import Mesh, MeshError
from .threads import resolve_threads

__all__ = ["rasterize", "MAX_PIXELS"]

#: Largest frame (width * height) accepted: beyond it the buffers alone would need several GiB.
MAX_PIXELS = 1 << 27

FRAGMENTS = declare_counter(
    "raster/fragments", "fragments scan-converted at the pixel, hidden ones included (overdraw)", __name__
)


_scratch = threading.local()


def _visibility_buffers(pixels: int):
    """The z-buffer and triangle-id buffer (cleared by the kernel itself, band by band); kept per
    thread between frames of one size, since fresh multi-megabyte allocations cost a page fault per
    4 KiB on every frame."""
    cached = getattr(_scratch, "buffers", None)
    if cached is None or cached[0].shape[0] != pixels:
        cached = (np.empty(pixels, dtype=np.float32), np.empty(pixels, dtype=np.int32))
        _scratch.buffers = cached
    return cached


def _check_size(width, height):
    for name, value in (("width", width), ("height", height)):
        if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
            raise TypeError(f"rasterize: {name} must be an integer, got {value!r}")
        if value <= 0:
            raise ValueError(f"rasterize: {name} must be positive, got {value}")
    if int(width) * int(height) > MAX_PIXELS:
        gib = int(width) * int(height) * 64 / 2**30
        raise ValueError(
            f"rasterize: {width}x{height} is too large ({int(width) * int(height)} pixels > {MAX_PIXELS}; "
            f"the buffers would need about {gib:.0f} GiB)"
        )
    return int(width), int(height)


def _as_items(meshes):
    if isinstance(meshes, Mesh) or (isinstance(meshes, tuple) and len(meshes) == 2 and isinstance(meshes[0], Mesh)):
        meshes = [meshes]
    items = []
    for k, item in enumerate(meshes):
        if isinstance(item, Mesh):
            items.append((item, None))
        elif isinstance(item, tuple) and len(item) == 2 and isinstance(item[0], Mesh):
            items.append(item)
        else:
            raise TypeError(f"rasterize: item {k} must be a Mesh or a (Mesh, 4x4 matrix) pair, got {type(item).__name__}")
    return items


def _vertex_stage(items, camera, need):
    """All meshes' vertex data in one set of arrays, clip positions, and the per-vertex frame inputs
    that the requested attributes read (``need``: a subset of uv, view, normal, tangent, bitangent,
    position, object_id, triangle_id); per-triangle tables as well (the id tables only when read)."""
    meshes, tri_obj, tri_local = [], [], []
    for obj, (mesh, matrix) in enumerate(items):
        mesh.validate()  # arrays may have been edited since construction: NaN must never reach C
        meshes.append(mesh if matrix is None else mesh.transformed(matrix))
        if "object_id" in need:
            tri_obj.append(np.full(mesh.triangle_count, obj, dtype=np.int32))
        if "triangle_id" in need:
            tri_local.append(np.arange(mesh.triangle_count, dtype=np.int32))
    if len(meshes) == 1:  # the common case: no copies
        m = meshes[0]
        positions, normals, tangents, uvs, tris = m.positions, m.normals, m.tangents, m.uvs, m.indices
    else:
        offsets = np.cumsum([0] + [m.vertex_count for m in meshes[:-1]])
        cat = lambda name, cols: (np.concatenate([getattr(m, name) for m in meshes]) if meshes  # noqa: E731
                                  else np.zeros((0, cols)))
        positions, normals, tangents, uvs = cat("positions", 3), cat("normals", 3), cat("tangents", 4), cat("uvs", 2)
        tris = np.ascontiguousarray(np.concatenate([m.indices + o for m, o in zip(meshes, offsets)]) if meshes
                                    else np.zeros((0, 3)), dtype=np.int32)
    V = positions.shape[0]
    clip = np.empty((V, 4))
    frame = {k: np.empty((V, 3)) if k in need else np.zeros((0, 3)) for k in ("normal", "tangent", "bitangent", "view")}
    status = _raster.vertex_stage(positions, normals, tangents, camera.view_projection, camera.eye, clip,
                                  frame["normal"], frame["tangent"], frame["bitangent"], frame["view"])
    if status == -2:
        raise ValueError("rasterize: the camera transform produced non-finite clip coordinates")
    if status >= 0:
        owner = int(np.searchsorted(np.cumsum([m.vertex_count for m in meshes]), status, side="right"))
        raise MeshError(f"mesh {meshes[owner].name!r}: a tangent is parallel to its normal "
                        f"(vertex {status - sum(m.vertex_count for m in meshes[:owner])})")
    edge = np.empty((tris.shape[0], 9))
    _raster.edge_table(clip, tris, edge)
    return {
        "position": positions, "uv": uvs, "clip": clip, "tris": tris, "edge": edge, **frame,
        "tri_object": np.concatenate(tri_obj) if len(tri_obj) > 1 else (tri_obj[0] if tri_obj else np.zeros(0, np.int32)),
        "tri_local": np.concatenate(tri_local) if len(tri_local) > 1 else (tri_local[0] if tri_local else np.zeros(0, np.int32)),
    }


def _interpolate(vs, need, want, row_start, tid, zbuf, width, height, threads):
    """``(pixel, depth, attribute buffers, finite)`` of the visible fragments, in screen order: one
    allocation per requested attribute, filled by one parallel pass over the visibility buffer;
    ``finite`` the fields among uv and view that hold no NaN or infinity (``Fragments.finite``)."""
    n = int(row_start[-1])
    pixel = np.empty(n, dtype=np.int32)

    out = {
        "uv": np.empty((n, 2), np.float32) if "uv" in want else None,
        "duv_dx": np.empty((n, 2), np.float32) if "uv_derivatives" in want else None,
        "duv_dy": np.empty((n, 2), np.float32) if "uv_derivatives" in want else None,
        "view": np.empty((n, 3), np.float32) if "view" in want else None,
        "normal": np.empty((n, 3), np.float32) if ("normal" in want or "frame" in want) else None,
        "tangent": np.empty((n, 3), np.float32) if "frame" in want else None,
        "bitangent": np.empty((n, 3), np.float32) if "frame" in want else None,
        "position": np.empty((n, 3), np.float32) if "position" in want else None,
        "object_id": np.empty(n, np.int32) if "object_id" in want else None,
        "triangle_id": np.empty(n, np.int32) if "triangle_id" in want else None,
    }
    depth = np.empty(n, np.float32) if "depth" in want else None
    flat = lambda a, dtype: np.zeros(0, dtype) if a is None else a.reshape(-1)  # noqa: E731
    nonfinite = _raster.interpolate(
        pixel, row_start, tid, zbuf, width, height, vs["edge"].reshape(-1), vs["tris"].reshape(-1),
        vs["tri_object"], vs["tri_local"],
        *(vs[k].reshape(-1) if (k in need) else np.zeros(0) for k in ("uv", "view", "normal", "tangent", "bitangent", "position")),
        flat(depth, np.float32), *(flat(out[k], np.float32) for k in ("uv", "duv_dx", "duv_dy", "view", "normal", "tangent", "bitangent", "position")),
        flat(out["object_id"], np.int32), flat(out["triangle_id"], np.int32), threads,
    )
    # The kernel counted the non-finite uv and view values it wrote (while they were in cache).
    finite = frozenset(k for k in ("uv", "view") if out[k] is not None) if nonfinite == 0 else frozenset()
    return pixel, depth, out, finite


def rasterize(meshes, camera: Camera, width: int, height: int, attributes=("uv",), cull_backfaces: bool = False,
              counters: Counters | None = None, num_threads: int | None = None) -> Fragments:
    """Rasterize ``meshes`` seen by ``camera`` into a ``width`` x ``height`` frame.

    Parameters
    ----------
    meshes : Mesh, (Mesh, 4x4 model matrix), or a list of them
        The scene's geometry; the list index is the fragments' ``object_id``.
    camera : Camera
        Its ``aspect`` is used as given (pass ``width / height`` for square pixels).
    width, height : int
        Frame size in pixels.
    attributes : iterable of str
        Which attribute groups to interpolate (see :data:`raster.ATTRIBUTES`); ``pixel`` is always
        filled.  Nothing else is computed or allocated (even ``depth`` is a choice: writing it is a
        tenth of a frame's memory traffic).
    cull_backfaces : bool
        Drop triangles that face away from the camera.
    counters : Counters, optional
        When given, ``raster/fragments`` (per-pixel overdraw) is counted into it.
    num_threads : int, optional
        Threads for the kernels (results are identical for any count).
    """
    width, height = _check_size(width, height)
    if not isinstance(camera, Camera):
        raise TypeError(f"rasterize: camera must be a raster.Camera, got {type(camera).__name__}")
    attributes = tuple(attributes)
    for a in attributes:
        if a not in ATTRIBUTES:
            raise ValueError(f"rasterize: unknown attribute {a!r}; known: {', '.join(ATTRIBUTES)}")
    threads = resolve_threads(num_threads)
    items = _as_items(meshes)
    want = set(attributes)
    # Vertex inputs the requested outputs read.
    need = {k for k in ("uv", "view", "normal", "position", "object_id", "triangle_id") if k in want}
    if "uv_derivatives" in want:
        need.add("uv")
    if "frame" in want:
        need |= {"normal", "tangent", "bitangent"}
    vs = _vertex_stage(items, camera, need)

    zbuf, tid = _visibility_buffers(width * height)
    if counters is not None:
        if (counters.width, counters.height) != (width, height):
            raise ValueError(f"rasterize: counters are {counters.width}x{counters.height}, frame is {width}x{height}")
        overdraw = counters.array(FRAGMENTS).reshape(-1)
    else:
        overdraw = np.zeros(0, dtype=np.int64)
    row_start = np.zeros(height + 1, dtype=np.int64)  # where each row's fragments start
    _raster.visibility(vs["clip"], vs["tris"], bool(cull_backfaces), width, height, zbuf, tid, overdraw,
                       row_start, threads)
    pixel, depth, out, finite = _interpolate(vs, need, want, row_start, tid, zbuf, width, height, threads)
    if counters is not None:
        # Accumulates, so that a frame rasterized in several passes (one per object) covers them all.
        counters.mark_covered(pixel)
    return Fragments(width=width, height=height, pixel=pixel, depth=depth, attributes=attributes, finite=finite,
                     **out)
