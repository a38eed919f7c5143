"""Meshes: builders, OBJ loading, tangent generation and transforms against hand-worked values."""

import numpy as np
import pytest

from raster import Mesh, MeshError, transform


def face_normals(mesh):
    p = mesh.positions[mesh.indices]
    n = np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])
    return n, np.linalg.norm(n, axis=1)


@pytest.mark.parametrize("mesh", [Mesh.plane(), Mesh.cube(), Mesh.uv_sphere(), Mesh.cylinder()], ids=lambda m: m.name)
def test_builders_wind_counter_clockwise_seen_from_outside(mesh):
    n, area = face_normals(mesh)
    ok = area > 1e-12  # the sphere's pole triangles are degenerate
    vertex_side = mesh.normals[mesh.indices].sum(axis=1)
    assert (np.sum(n[ok] * vertex_side[ok], axis=1) > 0).all()


@pytest.mark.parametrize("mesh", [Mesh.plane(), Mesh.cube(), Mesh.cylinder()], ids=lambda m: m.name)
def test_builder_tangents_are_dP_du_and_generated_ones_agree(mesh):
    g = mesh.with_generated_tangents()
    assert np.allclose(g.tangents, mesh.tangents, atol=1e-9)
    # B = sign * cross(N, T) points along dP/dv: check on every triangle with its own uv gradient.
    p, t = mesh.positions[mesh.indices], mesh.uvs[mesh.indices]
    e1, e2 = p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]
    d1, d2 = t[:, 1] - t[:, 0], t[:, 2] - t[:, 0]
    det = d1[:, 0] * d2[:, 1] - d2[:, 0] * d1[:, 1]
    dPdv = (e2 * d1[:, :1] - e1 * d2[:, :1]) / det[:, None]
    v0 = mesh.indices[:, 0]
    B = mesh.tangents[v0, 3:4] * np.cross(mesh.normals[v0], mesh.tangents[v0, :3])
    assert (np.sum(B * dPdv, axis=1) > 0).all()


def test_plane_layout():
    m = Mesh.plane(size=2.0, tiles=(3, 2))
    corner = np.argmin(np.linalg.norm(m.positions - [-1, 1, 0], axis=1))
    assert np.allclose(m.uvs[corner], [0, 0])
    far = np.argmin(np.linalg.norm(m.positions - [1, -1, 0], axis=1))
    assert np.allclose(m.uvs[far], [3, 2])
    assert np.allclose(m.normals, [0, 0, 1])


def test_obj_quads_negative_indices_and_vt_flip(tmp_path):
    path = tmp_path / "quad.obj"
    path.write_text(
        "# a unit quad\nv 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\n"
        "vt 0 0\nvt 1 0\nvt 1 1\nvt 0 1\nvn 0 0 1\n"
        "f -4/-4/1 -3/-3/1 -2/-2/1 -1/-1/1\n"
    )
    m = Mesh.from_obj(path)
    assert m.triangle_count == 2 and m.vertex_count == 4
    # OBJ's v = 0 is the bottom row of the image: ours is 1 - v.
    assert np.allclose(m.uvs[0], [0, 1]) and np.allclose(m.uvs[2], [1, 0])
    assert np.allclose(m.normals, [0, 0, 1])
    # T = dP/du = +x; dP/dv = -y (v grows downwards in the image): B = sign * cross(N, T) = -y.
    assert np.allclose(m.tangents[:, :3], [1, 0, 0])
    assert np.allclose(m.tangents[:, 3], -1)


def test_obj_without_normals_gets_face_normals(tmp_path):
    path = tmp_path / "tri.obj"
    path.write_text("v 0 0 0\nv 0 1 0\nv 0 0 1\nf 1 2 3\n")
    m = Mesh.from_obj(path)
    assert np.allclose(m.normals, [1, 0, 0])


@pytest.mark.parametrize("text,match", [
    ("v 0 0 0\nv 1 0 0\nf 1 2 5\n", r"bad.obj:3: vertex index 5 out of range"),
    ("v 0 0\n", r"bad.obj:1: bad 'v'"),
    ("v 0 0 0\nv 1 0 0\nf 1 2\n", r"bad.obj:3: .*at least 3"),
    ("v a b c\n", r"bad.obj:1"),
    ("v 0 0 0\n", r"no faces"),
])
def test_bad_obj_files_name_file_and_line(tmp_path, text, match):
    path = tmp_path / "bad.obj"
    path.write_text(text)
    with pytest.raises(MeshError, match=match):
        Mesh.from_obj(path)


def test_missing_obj_file(tmp_path):
    with pytest.raises(MeshError, match="nothere.obj"):
        Mesh.from_obj(tmp_path / "nothere.obj")


def test_transforms_move_normals_by_the_inverse_transpose():
    m = Mesh.plane()
    # Non-uniform scale then rotation: the plane's normal stays perpendicular to the plane.
    mat = transform.compose(transform.rotate("y", 40), transform.scale(2.0, 1.0, 0.5))
    t = m.transformed(mat)
    n, _ = face_normals(t)
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    assert np.allclose(t.normals, n[0], atol=1e-12)
    # A mirror keeps faces pointing outwards by flipping the winding and the handedness.
    mirrored = m.transformed(transform.scale(-1.0, 1.0, 1.0))
    nm, _ = face_normals(mirrored)
    assert (np.sum(nm * mirrored.normals[mirrored.indices[:, 0]], axis=1) > 0).all()
    assert np.allclose(mirrored.tangents[:, 3], -m.tangents[:, 3])


def test_builders_reject_bad_parameters():
    with pytest.raises(MeshError, match="size"):
        Mesh.plane(size=-1)
    with pytest.raises(MeshError, match="segments"):
        Mesh.uv_sphere(segments=2)
    with pytest.raises(MeshError, match="singular"):
        Mesh.plane().transformed(np.zeros((4, 4)))


@pytest.mark.parametrize("dtype", [np.int32, np.int64, np.uint16])
def test_out_of_range_indices_are_named_for_any_integer_type(dtype):
    plane = Mesh.plane()
    idx = plane.indices.astype(dtype)
    idx[1, 2] = 4  # the plane has vertices 0..3
    with pytest.raises(MeshError, match=r"mesh 'plane': indices must lie in \[0, 3\], got \[0, 4\]"):
        Mesh(plane.positions, plane.normals, plane.uvs, plane.tangents, idx, name="plane")
    plane.indices[0, 0] = -1  # edited in place after construction: caught before the next frame
    with pytest.raises(MeshError, match=r"got \[-1, 3\]"):
        plane.validate()
    with pytest.raises(MeshError, match="integer"):
        Mesh(plane.positions, plane.normals, plane.uvs, plane.tangents, plane.indices.astype(np.float64))
