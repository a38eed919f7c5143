"""``rasterize``: meshes and a camera in, a :class:`~raster.Fragments` buffer out.

The vertex stage runs in NumPy (it is per vertex, cheap); clipping, scan conversion, the fragment
list and interpolation run in the Cython kernels of :mod:`raster._raster`, without the GIL and in
parallel.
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


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise cross product of (N, 3) arrays (np.cross costs ~50 us a call in axis handling)."""
    out = np.empty(np.broadcast_shapes(a.shape, b.shape))
    out[..., 0] = a[..., 1] * b[..., 2] - a[..., 2] * b[..., 1]
    out[..., 1] = a[..., 2] * b[..., 0] - a[..., 0] * b[..., 2]
    out[..., 2] = a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]
    return out


def _vertex_stage(items, camera):
    """World-space vertex data, clip positions and per-triangle tables for all meshes at once."""
    vp = camera.view_projection
    pos, nrm, tan, bit, uvs, view, tris, tri_obj, tri_local = [], [], [], [], [], [], [], [], []
    offset = 0
    for obj, (mesh, matrix) in enumerate(items):
        mesh.validate()  # arrays may have been edited since construction: NaN must never reach C
        m = mesh if matrix is None else mesh.transformed(matrix)
        n = m.normals / np.linalg.norm(m.normals, axis=1, keepdims=True).clip(1e-300)
        t = m.tangents[:, :3] - n * np.sum(m.tangents[:, :3] * n, axis=1, keepdims=True)
        tn = np.linalg.norm(t, axis=1, keepdims=True)
        if (tn < 1e-12).any():
            raise MeshError(f"mesh {m.name!r}: a tangent is parallel to its normal (vertex {int(np.argmin(tn))})")
        t = t / tn
        b = m.tangents[:, 3:4] * _cross(n, t)
        # Eye-to-vertex vector in the vertex's tangent frame; linear across a planar triangle
        # with a constant frame, so its perspective-correct interpolation is exact there.
        d = m.positions - camera.eye
        view.append(np.column_stack([np.sum(d * t, 1), np.sum(d * b, 1), np.sum(d * n, 1)]))
        pos.append(m.positions)
        nrm.append(n)
        tan.append(t)
        bit.append(b)
        uvs.append(m.uvs)
        tris.append(m.indices + offset)
        tri_obj.append(np.full(m.triangle_count, obj, dtype=np.int32))
        tri_local.append(np.arange(m.triangle_count, dtype=np.int32))
        offset += m.vertex_count
    cat = lambda arrays, cols: np.ascontiguousarray(np.concatenate(arrays) if arrays else np.zeros((0, cols)))  # noqa: E731
    positions = cat(pos, 3)
    clip = np.ascontiguousarray(np.column_stack([positions, np.ones(len(positions))]) @ vp.T)
    tris = np.ascontiguousarray(np.concatenate(tris) if tris else np.zeros((0, 3)), dtype=np.int32)
    if not np.isfinite(clip).all():
        raise ValueError("rasterize: the camera transform produced non-finite clip coordinates")
    return {
        "position": positions, "normal": cat(nrm, 3), "tangent": cat(tan, 3), "bitangent": cat(bit, 3),
        "uv": cat(uvs, 2), "view": cat(view, 3), "clip": clip, "tris": tris,
        "tri_object": np.ascontiguousarray(np.concatenate(tri_obj) if tri_obj else np.zeros(0), dtype=np.int32),
        "tri_local": np.ascontiguousarray(np.concatenate(tri_local) if tri_local else np.zeros(0), dtype=np.int32),
    }


def _edge_table(clip, tris):
    """Per triangle, the adjugate of [[x0 x1 x2], [y0 y1 y2], [w0 w1 w2]] (clip space), row-major."""
    c = clip[tris]  # (T, 3 vertices, 4)
    x, y, w = c[..., 0], c[..., 1], c[..., 3]
    # Rows of adj(M) for M with columns (x_i, y_i, w_i): row i = cross(column j, column k).
    cols = np.stack([x, y, w], axis=-1)  # (T, 3, 3): cols[:, i] = (x_i, y_i, w_i)
    r0 = _cross(cols[:, 1], cols[:, 2])
    r1 = _cross(cols[:, 2], cols[:, 0])
    r2 = _cross(cols[:, 0], cols[:, 1])
    return np.ascontiguousarray(np.concatenate([r0, r1, r2], axis=1))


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
        Which attribute groups to interpolate (see :data:`raster.ATTRIBUTES`); ``pixel`` and
        ``depth`` are always filled.  Nothing else is computed or allocated.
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
    vs = _vertex_stage(items, camera)

    zbuf, tid = _visibility_buffers(width * height)
    if counters is not None:
        if (counters.width, counters.height) != (width, height):
            raise ValueError(f"rasterize: counters are {counters.width}x{counters.height}, frame is {width}x{height}")
        overdraw = counters.array(FRAGMENTS).reshape(-1)
    else:
        overdraw = np.zeros(0, dtype=np.int64)
    row_start = np.zeros(height + 1, dtype=np.int64)
    _raster.visibility(vs["clip"], vs["tris"], bool(cull_backfaces), width, height, zbuf, tid, overdraw,
                       row_start[1:], threads)
    np.cumsum(row_start, out=row_start)  # row counts -> where each row's fragments start
    n = int(row_start[-1])
    pixel = np.empty(n, dtype=np.int32)

    want = set(attributes)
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
    depth = np.empty(n, np.float32)
    # Vertex inputs the requested outputs read.
    need = {k for k in ("uv", "view", "normal", "tangent", "position") if out[k] is not None}
    if out["duv_dx"] is not None:
        need.add("uv")
    if out["tangent"] is not None:
        need.add("bitangent")
    edge = _edge_table(vs["clip"], vs["tris"]) if vs["tris"].shape[0] else np.zeros((0, 9))
    flat = lambda a, dtype: np.zeros(0, dtype) if a is None else a.reshape(-1)  # noqa: E731
    _raster.interpolate(
        pixel, row_start, tid, zbuf, width, height, edge.reshape(-1), vs["tris"].reshape(-1),
        vs["tri_object"], vs["tri_local"],
        *(vs[k].reshape(-1) if (k in need) else np.zeros(0) for k in ("uv", "view", "normal", "tangent", "bitangent", "position")),
        depth, *(flat(out[k], np.float32) for k in ("uv", "duv_dx", "duv_dy", "view", "normal", "tangent", "bitangent", "position")),
        flat(out["object_id"], np.int32), flat(out["triangle_id"], np.int32), threads,
    )
    if counters is not None:
        # Accumulate, so that a frame rasterized in several passes (one per object) covers them all.
        if counters.covered is None:
            counters.covered = np.zeros((height, width), dtype=bool)
        counters.covered.reshape(-1)[pixel] = True
    return Fragments(width=width, height=height, pixel=pixel, depth=depth, attributes=attributes, **out)
