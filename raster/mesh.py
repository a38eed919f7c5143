"""Triangle meshes: positions, normals, uvs, tangents with handedness, and indices.

Conventions (``docs/conventions.md``): ``v`` grows with the image row (row 0 = top of the image), so
a Wavefront ``vt`` (OpenGL convention, ``v = 0`` at the bottom) is read as ``1 - vt``.  The tangent
frame of a vertex is ``T = dP/du``, ``B = dP/dv``, ``N`` outward; tangents are stored as
``(T.x, T.y, T.z, sign)`` with ``B = sign * cross(N, T)`` after orthonormalisation.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from . import _raster, limits
from .io import read_regular_file
from .text import one_line

__all__ = ["Mesh", "MeshError"]


class MeshError(ValueError):
    """A mesh (or the file it came from) is malformed; the message names it."""


@dataclass
class Mesh:
    """A triangle mesh.

    ``positions`` (V, 3) float64 scene units; ``normals`` (V, 3) unit; ``uvs`` (V, 2) texture
    coordinates; ``tangents`` (V, 4): unit tangent ``T = dP/du`` and handedness ``sign`` (+1 or -1)
    with ``B = sign * cross(N, T)``; ``indices`` (T, 3) int32, counter-clockwise seen from the
    front.  ``name`` is used in error messages.
    """

    positions: np.ndarray
    normals: np.ndarray
    uvs: np.ndarray
    tangents: np.ndarray
    indices: np.ndarray
    name: str = "mesh"

    def __post_init__(self):
        self.validate()

    # -- checks -------------------------------------------------------------------------------
    def validate(self) -> "Mesh":
        """Check shapes, dtypes, finiteness and index range; raise :class:`MeshError` naming the mesh."""
        n = self.name
        try:
            self.positions = np.ascontiguousarray(self.positions, dtype=np.float64)
            self.normals = np.ascontiguousarray(self.normals, dtype=np.float64)
            self.uvs = np.ascontiguousarray(self.uvs, dtype=np.float64)
            self.tangents = np.ascontiguousarray(self.tangents, dtype=np.float64)
            idx = np.asarray(self.indices)
        except (TypeError, ValueError) as exc:
            raise MeshError(f"mesh {n!r}: arrays must be numeric ({exc})") from None
        V = self.positions.shape[0] if self.positions.ndim == 2 else -1
        for field, arr, cols in (("positions", self.positions, 3), ("normals", self.normals, 3),
                                 ("uvs", self.uvs, 2), ("tangents", self.tangents, 4)):
            if arr.ndim != 2 or arr.shape[1] != cols or arr.shape[0] != V:
                raise MeshError(f"mesh {n!r}: {field} must have shape ({max(V, 0)}, {cols}), got {arr.shape}")
            row = _raster.first_nonfinite(arr)  # one pass in C: this runs before every frame
            if row >= 0:
                raise MeshError(f"mesh {n!r}: {field} of vertex {row} is not finite ({arr[row].tolist()})")
        if idx.size == 0:
            idx = idx.reshape(0, 3)
        if idx.ndim != 2 or idx.shape[1] != 3 or idx.dtype.kind not in "iu":
            raise MeshError(f"mesh {n!r}: indices must be an integer (T, 3) array, got {idx.dtype} {idx.shape}")
        if idx.size:
            # int32 (every validated mesh) takes one pass in C; other integer types NumPy's two.
            lo, hi = (_raster.index_bounds(idx) if idx.dtype == np.int32 and idx.flags.c_contiguous
                      else (idx.min(), idx.max()))
            if lo < 0 or hi >= V:
                raise MeshError(f"mesh {n!r}: indices must lie in [0, {V - 1}], got [{lo}, {hi}]")
        if V > 2**31 - 1 or idx.shape[0] > 2**31 - 1:
            raise MeshError(f"mesh {n!r}: too large ({V} vertices, {idx.shape[0]} triangles)")
        self.indices = np.ascontiguousarray(idx, dtype=np.int32)
        return self

    @property
    def vertex_count(self) -> int:
        return int(self.positions.shape[0])

    @property
    def triangle_count(self) -> int:
        return int(self.indices.shape[0])

    def __repr__(self) -> str:
        return f"Mesh({self.name!r}, {self.vertex_count} vertices, {self.triangle_count} triangles)"

    # -- transforms ---------------------------------------------------------------------------
    def transformed(self, matrix) -> "Mesh":
        """This mesh moved by the 4x4 affine ``matrix``: positions by M, normals by M^-T, tangents by M."""
        m = np.asarray(matrix, dtype=np.float64)
        if m.shape != (4, 4) or not np.isfinite(m).all():
            raise MeshError(f"mesh {self.name!r}: transform must be a finite 4x4 matrix")
        lin = m[:3, :3]
        det = np.linalg.det(lin)
        if abs(det) < 1e-300:
            raise MeshError(f"mesh {self.name!r}: transform is singular (determinant {det:g})")
        pos = self.positions @ lin.T + m[:3, 3]
        nrm = _normalize(self.normals @ np.linalg.inv(lin))
        tan = _normalize(self.tangents[:, :3] @ lin.T)
        sign = self.tangents[:, 3] * (1.0 if det > 0 else -1.0)
        idx = self.indices if det > 0 else self.indices[:, ::-1].copy()  # a mirror flips the winding
        return Mesh(pos, nrm, self.uvs.copy(), np.column_stack([tan, sign]), idx, self.name)

    # -- builders -----------------------------------------------------------------------------
    @classmethod
    def plane(cls, size: float = 1.0, tiles=1.0, subdivisions: int = 1, name: str = "plane") -> "Mesh":
        """A square in the z = 0 plane facing +z, centred at the origin.

        ``size`` edge length (scene units); ``tiles`` how many times uv repeats across it (a number
        or ``(u_tiles, v_tiles)``): uv spans ``[0, tiles]``, with ``(0, 0)`` at the corner
        ``(-size/2, +size/2)``, ``u`` along +x and ``v`` along -y (so the image appears upright when
        seen from +z with +y up).  ``subdivisions`` quads per edge.
        """
        size = _positive(size, "size", name)
        tu, tv = (tiles, tiles) if np.isscalar(tiles) else tuple(tiles)
        tu, tv = _positive(tu, "tiles", name), _positive(tv, "tiles", name)
        n = _count(subdivisions, "subdivisions", name, 1, limits.MAX_SUBDIVISIONS)
        s = np.linspace(0.0, 1.0, n + 1)
        U, Vv = np.meshgrid(s, s)  # rows: v
        pos = np.column_stack([(U.ravel() - 0.5) * size, (0.5 - Vv.ravel()) * size, np.zeros(U.size)])
        uvs = np.column_stack([U.ravel() * tu, Vv.ravel() * tv])
        normals = np.tile([0.0, 0.0, 1.0], (U.size, 1))
        tangents = np.tile([1.0, 0.0, 0.0, -1.0], (U.size, 1))  # B = -y = -cross(+z, +x)
        idx = _grid_indices(n, n, n + 1)
        return cls(pos, normals, uvs, tangents, idx, name)

    @classmethod
    def cube(cls, size: float = 1.0, name: str = "cube") -> "Mesh":
        """An axis-aligned cube of edge ``size`` centred at the origin; each face has uv [0, 1]."""
        size = _positive(size, "size", name)
        h = size / 2
        faces = [  # (normal, u axis, v axis): v axis points down the face image
            ((1, 0, 0), (0, -1, 0), (0, 0, -1)), ((-1, 0, 0), (0, 1, 0), (0, 0, -1)),
            ((0, 1, 0), (1, 0, 0), (0, 0, -1)), ((0, -1, 0), (-1, 0, 0), (0, 0, -1)),
            ((0, 0, 1), (1, 0, 0), (0, -1, 0)), ((0, 0, -1), (-1, 0, 0), (0, -1, 0)),
        ]
        pos, nrm, uvs, tan, idx = [], [], [], [], []
        for f, (nv, uv_axis, vv_axis) in enumerate(faces):
            nv, ua, va = (np.asarray(a, dtype=np.float64) for a in (nv, uv_axis, vv_axis))
            sign = float(np.sign(np.dot(np.cross(nv, ua), va)))
            for (a, b) in ((0, 0), (1, 0), (1, 1), (0, 1)):
                pos.append(nv * h + (a - 0.5) * size * ua + (b - 0.5) * size * va)
                nrm.append(nv)
                uvs.append((a, b))
                tan.append((*ua, sign))
            base = 4 * f
            # Counter-clockwise seen from outside: (u, v) grid with v down is clockwise in (u, -v).
            quad = [base, base + 1, base + 2, base, base + 2, base + 3]
            if sign < 0:
                quad = [base, base + 2, base + 1, base, base + 3, base + 2]
            idx += [quad[:3], quad[3:]]
        return cls(np.array(pos), np.array(nrm), np.array(uvs, dtype=np.float64), np.array(tan),
                   np.array(idx, dtype=np.int32), name)

    @classmethod
    def uv_sphere(cls, radius: float = 0.5, segments: int = 32, rings: int = 16, name: str = "sphere") -> "Mesh":
        """A uv sphere centred at the origin: ``u`` around +z (longitude), ``v`` from the north pole (+z)
        at 0 to the south pole at 1.  ``segments`` around, ``rings`` pole to pole."""
        radius = _positive(radius, "radius", name)
        seg, rin = _count(segments, "segments", name, 3, 2048), _count(rings, "rings", name, 2, 1024)
        u = np.linspace(0.0, 1.0, seg + 1)
        v = np.linspace(0.0, 1.0, rin + 1)
        U, Vv = np.meshgrid(u, v)
        phi, theta = 2 * np.pi * U.ravel(), np.pi * Vv.ravel()
        n = np.column_stack([np.sin(theta) * np.cos(phi), np.sin(theta) * np.sin(phi), np.cos(theta)])
        t = np.column_stack([-np.sin(phi), np.cos(phi), np.zeros_like(phi)])  # dP/du direction
        # dP/dv points south: B = -cross(N, T)?  cross(N, T) points north along the meridian.
        tangents = np.column_stack([t, -np.ones(len(phi))])
        idx = _grid_indices(seg, rin, seg + 1)
        return cls(n * radius, n, np.column_stack([U.ravel(), Vv.ravel()]), tangents, idx, name)

    @classmethod
    def cylinder(cls, radius: float = 0.5, height: float = 1.0, segments: int = 32, name: str = "cylinder") -> "Mesh":
        """An open cylinder around +z, centred at the origin: ``u`` around, ``v`` from top (0) to bottom (1)."""
        radius = _positive(radius, "radius", name)
        height = _positive(height, "height", name)
        seg = _count(segments, "segments", name, 3, 2048)
        u = np.linspace(0.0, 1.0, seg + 1)
        v = np.array([0.0, 1.0])
        U, Vv = np.meshgrid(u, v)
        phi = 2 * np.pi * U.ravel()
        n = np.column_stack([np.cos(phi), np.sin(phi), np.zeros_like(phi)])
        pos = np.column_stack([radius * n[:, 0], radius * n[:, 1], (0.5 - Vv.ravel()) * height])
        t = np.column_stack([-np.sin(phi), np.cos(phi), np.zeros_like(phi)])
        tangents = np.column_stack([t, -np.ones(len(phi))])  # B = dP/dv = -z = -cross(N, T)
        idx = _grid_indices(seg, 1, seg + 1)
        return cls(pos, n, np.column_stack([U.ravel(), Vv.ravel()]), tangents, idx, name)

    @classmethod
    def from_arrays(cls, positions, indices, uvs=None, normals=None, name: str = "mesh") -> "Mesh":
        """A mesh from positions and indices; missing normals are area-weighted face normals and
        missing tangents are generated from the uvs (zeros when there are none)."""
        positions = np.asarray(positions, dtype=np.float64)
        indices = np.asarray(indices)
        if positions.ndim != 2 or positions.shape[1] != 3:
            raise MeshError(f"mesh {name!r}: positions must have shape (V, 3), got {positions.shape}")
        V = positions.shape[0]
        uvs = np.zeros((V, 2)) if uvs is None else np.asarray(uvs, dtype=np.float64)
        tmp = cls(positions, np.tile([0.0, 0.0, 1.0], (V, 1)), uvs, np.tile([1.0, 0.0, 0.0, 1.0], (V, 1)),
                  indices, name)
        if normals is None:
            normals = vertex_normals(tmp.positions, tmp.indices)
        tmp.normals = _normalize(np.asarray(normals, dtype=np.float64), fallback=(0.0, 0.0, 1.0))
        tmp.tangents = generate_tangents(tmp.positions, tmp.normals, tmp.uvs, tmp.indices)
        return tmp.validate()

    @classmethod
    def from_obj(cls, path, name: str | None = None) -> "Mesh":
        """Load a Wavefront OBJ: ``v``, ``vt``, ``vn``, ``f`` (polygons fan-triangulated, negative
        indices allowed); other statements are ignored.  Tangents are generated from the uvs."""
        return load_obj(path, name)

    def with_generated_tangents(self) -> "Mesh":
        """A copy whose tangents are regenerated from the uvs (MikkTSpace-like per-vertex average)."""
        return Mesh(self.positions.copy(), self.normals.copy(), self.uvs.copy(),
                    generate_tangents(self.positions, self.normals, self.uvs, self.indices),
                    self.indices.copy(), self.name)


# -- helpers ------------------------------------------------------------------------------------
def _positive(value, what, name):
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise MeshError(f"mesh {name!r}: {what} must be a number, got {value!r}") from None
    if not math.isfinite(v) or v <= 0:
        raise MeshError(f"mesh {name!r}: {what} must be positive and finite, got {value!r}")
    return v


def _count(value, what, name, minimum=1, maximum=4096):
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < minimum or value > maximum:
        raise MeshError(f"mesh {name!r}: {what} must be an integer in [{minimum}, {maximum}], got {value!r}")
    return int(value)


def _grid_indices(nu, nv, stride, flip=False):
    """Two triangles per grid quad; counter-clockwise for a grid laid out with u along +x, v along -y."""
    j, i = np.meshgrid(np.arange(nv), np.arange(nu), indexing="ij")
    a = (j * stride + i).ravel()
    b, c, d = a + 1, a + stride + 1, a + stride
    tri = np.concatenate([np.column_stack([a, d, c]), np.column_stack([a, c, b])])
    if flip:
        tri = tri[:, ::-1]
    return np.ascontiguousarray(tri, dtype=np.int32)


def _normalize(v, fallback=(1.0, 0.0, 0.0)):
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    out = np.where(n > 1e-300, v / np.where(n > 1e-300, n, 1.0), np.asarray(fallback, dtype=np.float64))
    return out


def vertex_normals(positions, indices):
    """Area-weighted vertex normals (cross products of triangle edges summed per vertex)."""
    p = positions[indices]
    face = np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])
    acc = np.zeros_like(positions)
    for k in range(3):
        np.add.at(acc, indices[:, k], face)
    return _normalize(acc, fallback=(0.0, 0.0, 1.0))


def generate_tangents(positions, normals, uvs, indices):
    """Per-vertex tangents with handedness from uv gradients (area-weighted average per vertex).

    For each triangle, ``T = dP/du`` and ``B = dP/dv`` solve ``E = [du dv] [T B]^T``; they are summed
    per vertex, Gram-Schmidt orthogonalised against the normal, and the handedness is the sign of
    ``dot(cross(N, T), B)``.  Vertices whose triangles have degenerate uvs get any unit vector
    perpendicular to the normal.
    """
    p = positions[indices]
    t = uvs[indices]
    e1, e2 = p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]
    d1, d2 = t[:, 1] - t[:, 0], t[:, 2] - t[:, 0]
    det = d1[:, 0] * d2[:, 1] - d2[:, 0] * d1[:, 1]
    ok = np.abs(det) > 1e-20
    r = np.where(ok, 1.0 / np.where(ok, det, 1.0), 0.0)[:, None]
    T = (e1 * d2[:, 1:2] - e2 * d1[:, 1:2]) * r
    B = (e2 * d1[:, 0:1] - e1 * d2[:, 0:1]) * r
    # Weight by area so tiny triangles do not dominate; det's sign is folded into T and B already.
    area = np.linalg.norm(np.cross(e1, e2), axis=1)[:, None] * np.abs(det)[:, None]
    accT = np.zeros_like(positions)
    accB = np.zeros_like(positions)
    for k in range(3):
        np.add.at(accT, indices[:, k], T * area)
        np.add.at(accB, indices[:, k], B * area)
    n = normals
    tang = accT - n * np.sum(accT * n, axis=1, keepdims=True)
    # Fallback: any vector perpendicular to n.
    helper = np.where(np.abs(n[:, :1]) < 0.9, [[1.0, 0.0, 0.0]], [[0.0, 1.0, 0.0]])
    perp = np.cross(n, helper)
    tiny = np.linalg.norm(tang, axis=1) < 1e-12
    tang[tiny] = perp[tiny]
    tang = _normalize(tang)
    sign = np.where(np.sum(np.cross(n, tang) * accB, axis=1) < 0.0, -1.0, 1.0)
    return np.column_stack([tang, sign])


def _obj_index(path, token, lineno, count, kind) -> int:
    """The 0-based index of an OBJ reference (1-based, or negative: counted back from the last)."""
    i = int(token)
    if i == 0 or abs(i) > count:
        raise MeshError(f"{path}:{lineno}: {kind} index {i} out of range (1..{count})")
    return i - 1 if i > 0 else count + i


def load_obj(path, name=None) -> Mesh:
    path = Path(path)
    label = name or path.name
    try:
        text = read_regular_file(path, "OBJ file", limits.MAX_OBJ_BYTES, "MAX_OBJ_BYTES").decode("utf-8", "replace")
    except (OSError, ValueError) as exc:
        raise MeshError(one_line(exc)) from None
    verts, texs, norms = [], [], []
    corner_keys: dict = {}
    out_pos, out_uv, out_n, have_n, tris = [], [], [], [], []

    for lineno, line in enumerate(text.splitlines(), 1):
        parts = line.split("#", 1)[0].split()
        if not parts:
            continue
        tag, args = parts[0], parts[1:]
        try:
            if tag == "v":
                verts.append([float(a) for a in args[:3]])
                if len(verts[-1]) != 3:
                    raise ValueError("needs 3 coordinates")
            elif tag == "vt":
                vals = [float(a) for a in args[:2]] + [0.0] * (2 - len(args[:2]))
                texs.append(vals)
            elif tag == "vn":
                norms.append([float(a) for a in args[:3]])
                if len(norms[-1]) != 3:
                    raise ValueError("needs 3 components")
            elif tag == "f":
                if len(args) < 3:
                    raise ValueError("a face needs at least 3 vertices")
                corners = []
                for a in args:
                    fields = a.split("/")
                    vi = _obj_index(path, fields[0], lineno, len(verts), "vertex")
                    ti = _obj_index(path, fields[1], lineno, len(texs), "texture") if len(fields) > 1 and fields[1] else -1
                    ni = _obj_index(path, fields[2], lineno, len(norms), "normal") if len(fields) > 2 and fields[2] else -1
                    key = (vi, ti, ni)
                    if key not in corner_keys:
                        corner_keys[key] = len(out_pos)
                        out_pos.append(verts[vi])
                        # OBJ's v = 0 is the bottom of the image; ours is the top row.
                        out_uv.append([texs[ti][0], 1.0 - texs[ti][1]] if ti >= 0 else [0.0, 0.0])
                        out_n.append(norms[ni] if ni >= 0 else [0.0, 0.0, 0.0])
                        have_n.append(ni >= 0)
                    corners.append(corner_keys[key])
                for k in range(1, len(corners) - 1):
                    tris.append([corners[0], corners[k], corners[k + 1]])
                if len(tris) > limits.MAX_MESH_TRIANGLES:
                    raise MeshError(f"{path}:{lineno}: " + limits.limit_error(
                        "the mesh's triangle count", f"over {limits.MAX_MESH_TRIANGLES}", "MAX_MESH_TRIANGLES",
                        limits.MAX_MESH_TRIANGLES))
        except MeshError:
            raise
        except (ValueError, IndexError) as exc:
            raise MeshError(f"{path}:{lineno}: bad '{tag}' statement ({exc})") from None
    if not tris:
        raise MeshError(f"{path}: OBJ file has no faces")
    return _obj_mesh(path, out_pos, tris, out_uv, out_n, have_n, label)


def _obj_mesh(path, positions, triangles, uvs, normals, have_normal, name) -> Mesh:
    """The mesh of a parsed OBJ file; vertices without a ``vn`` get area-weighted normals."""
    pos = np.array(positions, dtype=np.float64)
    idx = np.array(triangles, dtype=np.int32)
    if not np.isfinite(pos).all():
        raise MeshError(f"{path}: OBJ file has non-finite vertex coordinates")
    normals = np.array(normals, dtype=np.float64)
    missing = ~np.array(have_normal)
    if missing.any():
        computed = vertex_normals(pos, idx)
        normals[missing] = computed[missing]
    return Mesh.from_arrays(pos, idx, uvs=np.array(uvs), normals=normals, name=name)
