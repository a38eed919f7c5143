"""The scanline rasterizer against independent references: analytic ray casts and a brute-force
edge-function rasterizer written here in NumPy."""

import math

import numpy as np
import pytest

import raster
from raster import Camera, Counters, Mesh, rasterize

W, H = 160, 96


def tilted_camera(width=W, height=H, tilt=55.0, distance=1.6, fov=40.0):
    t = math.radians(tilt)
    eye = (0.1, -distance * math.sin(t), distance * math.cos(t))
    return Camera(eye=eye, target=(0.05, 0.02, 0.0), up=(0, 0, 1), fov_y=fov, aspect=width / height)


def plane_hits(camera, width, height, size=1.0):
    """Analytic ray-plane intersection (z = 0) at every pixel centre: mask, uv, world point, ray."""
    d = camera.ray_directions(width, height)
    t = -camera.eye[2] / d[..., 2]
    p = camera.eye + t[..., None] * d
    inside = (t > 0) & (np.abs(p[..., 0]) < size / 2) & (np.abs(p[..., 1]) < size / 2)
    uv = np.stack([p[..., 0] / size + 0.5, 0.5 - p[..., 1] / size], axis=-1)
    return inside, uv, p, d


def screen_vertices(mesh, camera, width, height):
    clip = np.column_stack([mesh.positions, np.ones(mesh.vertex_count)]) @ camera.view_projection.T
    ndc = clip[:, :3] / clip[:, 3:4]
    sx = (ndc[:, 0] * 0.5 + 0.5) * width
    sy = (0.5 - ndc[:, 1] * 0.5) * height
    return sx, sy, clip


def brute_force_coverage(sx, sy, tri, width, height):
    """Top-left-rule coverage of one screen triangle at pixel centres, by edge functions."""
    xs, ys = np.meshgrid(np.arange(width) + 0.5, np.arange(height) + 0.5)
    a, b, c = tri
    area = (sx[b] - sx[a]) * (sy[c] - sy[a]) - (sx[c] - sx[a]) * (sy[b] - sy[a])
    if area == 0:
        return np.zeros((height, width), bool)
    if area > 0:  # make the winding consistent (clockwise on screen, y down)
        b, c = c, b
    inside = np.ones((height, width), bool)
    for p, q in ((a, b), (b, c), (c, a)):
        ex, ey = sx[q] - sx[p], sy[q] - sy[p]
        e = (xs - sx[p]) * ey - (ys - sy[p]) * ex  # > 0 inside for this winding
        # Top edge: horizontal with the interior below (ex > 0 going right along the top in this
        # winding); left edge: going up the screen (ey < 0).
        top_left = (ey == 0 and ex < 0) or ey > 0
        inside &= (e > 0) | ((e == 0) & top_left)
    return inside


def test_perspective_correct_uv_matches_ray_plane_intersection():
    cam = tilted_camera()
    fr = rasterize(Mesh.plane(size=1.0), cam, W, H, attributes=("uv",))
    inside, uv_exact, _, _ = plane_hits(cam, W, H)
    covered = fr.covered()
    # Coverage equals the analytic footprint (the plane's edges are exactly the triangles' edges).
    assert np.array_equal(covered, inside)
    err = np.abs(fr.uv - uv_exact.reshape(-1, 2)[fr.pixel]).max()
    assert err < 1e-4, err


def test_affine_interpolation_fails_the_same_test():
    """Screen-space (affine) interpolation of uv is visibly wrong on the same view: the test above
    discriminates."""
    cam = tilted_camera()
    mesh = Mesh.plane(size=1.0)
    fr = rasterize(mesh, cam, W, H, attributes=("uv", "triangle_id"))
    sx, sy, _ = screen_vertices(mesh, cam, W, H)
    px = (fr.x + 0.5).astype(float)
    py = (fr.y + 0.5).astype(float)
    tri = mesh.indices[fr.triangle_id]
    a, b, c = tri[:, 0], tri[:, 1], tri[:, 2]
    area = (sx[b] - sx[a]) * (sy[c] - sy[a]) - (sx[c] - sx[a]) * (sy[b] - sy[a])
    lb = ((sx[c] - px) * (sy[a] - py) - (sx[a] - px) * (sy[c] - py)) / area
    lc = ((sx[a] - px) * (sy[b] - py) - (sx[b] - px) * (sy[a] - py)) / area
    la = 1 - lb - lc
    affine = la[:, None] * mesh.uvs[a] + lb[:, None] * mesh.uvs[b] + lc[:, None] * mesh.uvs[c]
    _, uv_exact, _, _ = plane_hits(cam, W, H)
    err = np.abs(affine - uv_exact.reshape(-1, 2)[fr.pixel]).max()
    assert err > 1e-2, err


def test_watertight_grid_covers_every_pixel_exactly_once():
    rng = np.random.default_rng(7)
    n = 23
    mesh = Mesh.plane(size=4.0, subdivisions=n)
    # Jitter interior vertices so that edges run at every angle; shared vertices stay shared.
    pos = mesh.positions.copy()
    grid = pos[:, :2].reshape(n + 1, n + 1, 2)
    grid[1:-1, 1:-1] += rng.uniform(-0.25, 0.25, size=(n - 1, n - 1, 2)) * (4.0 / n)
    pos[:, :2] = grid.reshape(-1, 2)
    mesh = Mesh(pos, mesh.normals, mesh.uvs, mesh.tangents, mesh.indices, "jittered grid")
    cam = Camera(eye=(0.013, -0.021, 2.0), target=(0.013, -0.021, 0.0), up=(0, 1, 0), fov_y=50, aspect=W / H)
    counters = Counters(W, H)
    fr = rasterize(mesh, cam, W, H, attributes=(), counters=counters)
    overdraw = counters["raster/fragments"]
    assert overdraw.min() == 1 and overdraw.max() == 1
    assert fr.count == W * H


def test_fill_rule_on_edges_through_pixel_centres():
    """A square split along its diagonal, with every edge passing exactly through pixel centres:
    each centre on the shared diagonal is covered once; the top and left edges are in, the bottom
    and right edges out; the result equals the brute-force top-left rule."""
    width = height = 16
    cam = Camera(eye=(0, 0, 1), target=(0, 0, 0), up=(0, 1, 0), fov_y=90, aspect=1.0)
    # At z = 0 the view spans [-1, 1]: pixel centre i is at x = (i + 0.5) / 8 - 1.
    c = lambda i: (i + 0.5) / 8 - 1  # noqa: E731
    pos = np.array([[c(2), -c(2), 0], [c(10), -c(2), 0], [c(10), -c(10), 0], [c(2), -c(10), 0]])
    mesh = Mesh.from_arrays(pos, [[0, 2, 1], [0, 3, 2]], name="square")
    counters = Counters(width, height)
    fr = rasterize(mesh, cam, width, height, attributes=("triangle_id",), counters=counters)
    assert counters["raster/fragments"].max() == 1
    cov = fr.covered()
    # Rows 2..9 and columns 2..9 (top/left inclusive, bottom/right exclusive).
    expected = np.zeros((height, width), bool)
    expected[2:10, 2:10] = True
    assert np.array_equal(cov, expected)
    sx, sy, _ = screen_vertices(mesh, cam, width, height)
    ids = fr.to_image(fr.triangle_id, background=-1)
    for t, tri in enumerate(mesh.indices):
        assert np.array_equal(ids == t, brute_force_coverage(sx, sy, tri, width, height))


def test_tangent_space_view_vector_is_analytic():
    cam = tilted_camera()
    fr = rasterize(Mesh.plane(size=1.0), cam, W, H, attributes=("view",))
    _, _, _, d = plane_hits(cam, W, H)
    d = d.reshape(-1, 3)[fr.pixel]
    # The plane's frame: T = +x, B = dP/dv = -y, N = +z.
    expected = np.column_stack([d[:, 0], -d[:, 1], d[:, 2]])
    assert np.abs(fr.view - expected).max() < 1e-5
    assert (fr.view[:, 2] < 0).all()


def test_tangent_space_view_on_a_rotated_plane():
    """Model transforms move the frame: a plane rotated and shifted still gets the analytic view."""
    m = raster.transform.compose(raster.transform.translate(0.2, 0.1, -0.3), raster.transform.rotate("x", 30))
    cam = Camera(eye=(0.3, -1.5, 1.2), target=(0.2, 0.1, -0.3), up=(0, 0, 1), fov_y=45, aspect=W / H)
    fr = rasterize([(Mesh.plane(size=1.0), m)], cam, W, H, attributes=("view", "position", "frame"))
    d = fr.position.astype(float) - cam.eye
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    T = m[:3, :3] @ [1, 0, 0]
    B = m[:3, :3] @ [0, -1, 0]
    N = m[:3, :3] @ [0, 0, 1]
    expected = np.column_stack([d @ T, d @ B, d @ N])
    assert np.abs(fr.view - expected).max() < 1e-5
    assert np.abs(fr.normal - N).max() < 1e-6
    assert np.abs(fr.tangent - T).max() < 1e-6


def test_uv_derivatives_match_finite_differences():
    cam = tilted_camera()
    fr = rasterize(Mesh.plane(size=1.0), cam, W, H, attributes=("uv", "uv_derivatives"))
    _, uv_exact, _, _ = plane_hits(cam, W, H)
    # Central differences of the analytic uv field at pixel centres (interior pixels only).
    dx = (np.roll(uv_exact, -1, axis=1) - np.roll(uv_exact, 1, axis=1)) / 2
    dy = (np.roll(uv_exact, -1, axis=0) - np.roll(uv_exact, 1, axis=0)) / 2
    img_dx = fr.to_image(fr.duv_dx, background=np.nan)
    img_dy = fr.to_image(fr.duv_dy, background=np.nan)
    interior = fr.covered()
    interior[[0, -1], :] = False
    interior[:, [0, -1]] = False
    inner = interior & np.roll(interior, 1, 0) & np.roll(interior, -1, 0) & np.roll(interior, 1, 1) & np.roll(interior, -1, 1)
    scale = np.abs(dx[inner]).max()
    assert np.abs(img_dx[inner] - dx[inner]).max() < 1e-2 * scale
    assert np.abs(img_dy[inner] - dy[inner]).max() < 1e-2 * np.abs(dy[inner]).max()


def test_near_plane_crossing_matches_ray_cast():
    """A large floor that passes under and behind the camera is clipped at the near plane; its
    coverage equals the ray cast, and nothing is NaN or infinite."""
    cam = Camera(eye=(0, 0, 0.3), target=(0, 3, 0.0), up=(0, 0, 1), fov_y=70, aspect=W / H, near=0.05, far=50)
    floor = Mesh.plane(size=40.0, tiles=10)
    fr = rasterize(floor, cam, W, H, attributes=("uv", "view", "position", "depth"))
    inside, uv, p, d = plane_hits(cam, W, H, size=40.0)
    # Beyond the far plane nothing is drawn: restrict the analytic footprint likewise.
    fwd = (cam.target - cam.eye) / np.linalg.norm(cam.target - cam.eye)
    depth_along = (p - cam.eye) @ fwd
    inside &= (depth_along > cam.near) & (depth_along < cam.far)
    assert np.array_equal(fr.covered(), inside)
    for a in (fr.uv, fr.view, fr.position, fr.depth):
        assert np.isfinite(a).all()
    assert np.abs(fr.uv - 10 * uv.reshape(-1, 2)[fr.pixel]).max() < 1e-3  # 10 tiles: uv scaled by 10


def test_triangles_behind_offscreen_degenerate_give_no_fragments():
    cam = Camera(eye=(0, 0, 0), target=(0, 0, -1), up=(0, 1, 0), fov_y=60, aspect=1.0)
    behind = [[-1, -1, 1], [1, -1, 1], [0, 1, 1]]
    offscreen = [[50, 50, -2], [51, 50, -2], [50, 51, -2]]
    zero_area = [[0, 0, -2], [0.5, 0.5, -2], [1, 1, -2]]  # collinear
    point = [[0.1, 0.1, -2]] * 3  # three identical vertices
    for name, tri in (("behind", behind), ("off-screen", offscreen), ("zero area", zero_area), ("point", point)):
        mesh = Mesh.from_arrays(np.array(tri, float), [[0, 1, 2]], name=name)
        fr = rasterize(mesh, cam, 64, 64, attributes=("uv", "view"))
        assert fr.count == 0, name


def test_sliver_triangles_match_brute_force_and_stay_finite():
    rng = np.random.default_rng(3)
    cam = Camera(eye=(0, 0, 2), target=(0, 0, 0), up=(0, 1, 0), fov_y=60, aspect=W / H)
    for k in range(20):
        a = rng.uniform(-1, 1, 2)
        direction = rng.normal(size=2)
        direction /= np.linalg.norm(direction)
        b = a + direction * rng.uniform(0.5, 1.5)
        c = (a + b) / 2 + np.array([-direction[1], direction[0]]) * rng.uniform(1e-6, 5e-3)
        pos = np.column_stack([np.array([a, b, c]), np.zeros(3)])
        mesh = Mesh.from_arrays(pos, [[0, 1, 2]], name=f"sliver {k}")
        fr = rasterize(mesh, cam, W, H, attributes=("uv", "view", "uv_derivatives", "frame", "position"))
        sx, sy, _ = screen_vertices(mesh, cam, W, H)
        assert np.array_equal(fr.covered(), brute_force_coverage(sx, sy, (0, 1, 2), W, H)), k
        for arr in (fr.uv, fr.view, fr.duv_dx, fr.duv_dy, fr.normal, fr.tangent, fr.bitangent, fr.position):
            assert np.isfinite(arr).all()


def test_duplicate_vertices_give_the_same_image():
    cam = tilted_camera()
    plane = Mesh.plane(size=1.0, subdivisions=4)
    # Every triangle gets its own copy of its three vertices.
    flat = plane.indices.reshape(-1)
    dup = Mesh(plane.positions[flat], plane.normals[flat], plane.uvs[flat], plane.tangents[flat],
               np.arange(flat.size, dtype=np.int32).reshape(-1, 3), "unshared")
    a = rasterize(plane, cam, W, H, attributes=("uv",))
    b = rasterize(dup, cam, W, H, attributes=("uv",))
    assert np.array_equal(a.pixel, b.pixel)
    assert np.abs(a.uv - b.uv).max() < 1e-6


def test_depth_test_resolves_interpenetrating_triangles():
    cam = Camera(eye=(0, 0, 3), target=(0, 0, 0), up=(0, 1, 0), fov_y=50, aspect=W / H)
    # Two large triangles that cross along the line x = 0 (one tilts up in x, the other down).
    t1 = np.array([[-2, -2, -0.5], [2, -2, 0.5], [0, 2, 0.0]])
    t2 = np.array([[-2, -2, 0.5], [2, -2, -0.5], [0, 2, 0.0]])
    mesh = Mesh.from_arrays(np.vstack([t1, t2]), [[0, 1, 2], [3, 4, 5]], name="crossing")
    fr = rasterize(mesh, cam, W, H, attributes=("triangle_id", "position"))
    # Analytic: along each pixel ray, intersect both planes; the nearer one must win.
    d = cam.ray_directions(W, H).reshape(-1, 3)[fr.pixel]

    def t_plane(tri):
        n = np.cross(tri[1] - tri[0], tri[2] - tri[0])
        return ((tri[0] - cam.eye) @ n) / (d @ n)

    ta, tb = t_plane(t1), t_plane(t2)
    nearer = np.where(ta < tb, 0, 1)
    clear = np.abs(ta - tb) > 1e-3  # away from the intersection line
    assert clear.mean() > 0.9
    assert np.array_equal(fr.triangle_id[clear], nearer[clear])


def test_one_and_two_threads_give_identical_fragments():
    cam = Camera(eye=(1.5, -2.0, 1.4), target=(0, 0, 0.2), up=(0, 0, 1), fov_y=50, aspect=W / H)
    scene = [Mesh.plane(size=3.0, tiles=3, subdivisions=8), (Mesh.uv_sphere(0.5, 24, 12), raster.transform.translate(0, 0, 0.4)),
             (Mesh.cube(0.6), raster.transform.compose(raster.transform.translate(0.8, 0.5, 0.3), raster.transform.rotate("z", 30)))]
    attrs = ("depth", "uv", "uv_derivatives", "view", "frame", "position", "object_id", "triangle_id")
    results = []
    for threads in (1, 2):
        c = Counters(W, H)
        results.append((rasterize(scene, cam, W, H, attributes=attrs, counters=c, num_threads=threads), c))
    (a, ca), (b, cb) = results
    for field in ("pixel", "depth", "uv", "duv_dx", "duv_dy", "view", "normal", "tangent", "bitangent", "position",
                  "object_id", "triangle_id"):
        assert np.array_equal(getattr(a, field), getattr(b, field)), field
    assert np.array_equal(ca["raster/fragments"], cb["raster/fragments"])
    assert set(np.unique(a.object_id)) == {0, 1, 2}


def test_only_requested_attributes_are_allocated():
    cam = tilted_camera()
    fr = rasterize(Mesh.plane(), cam, W, H, attributes=("uv",))
    assert fr.uv is not None
    for field in ("duv_dx", "duv_dy", "view", "normal", "tangent", "bitangent", "position", "object_id", "triangle_id"):
        assert getattr(fr, field) is None, field
    none = rasterize(Mesh.plane(), cam, W, H, attributes=())
    assert none.uv is None and none.count == fr.count


def test_backface_culling():
    cam = Camera(eye=(0, 0, -2), target=(0, 0, 0), up=(0, 1, 0), fov_y=50, aspect=1.0)  # looks at the back
    assert rasterize(Mesh.plane(), cam, 32, 32, cull_backfaces=True).count == 0
    assert rasterize(Mesh.plane(), cam, 32, 32, cull_backfaces=False).count > 0
    front = Camera(eye=(0, 0, 2), target=(0, 0, 0), up=(0, 1, 0), fov_y=50, aspect=1.0)
    assert rasterize(Mesh.plane(), front, 32, 32, cull_backfaces=True).count > 0


@pytest.mark.parametrize("width,height", [(0, 10), (10, 0), (-5, 10), (100000, 100000)])
def test_bad_viewports_are_rejected(width, height):
    with pytest.raises(ValueError, match="width|height|too large"):
        rasterize(Mesh.plane(), tilted_camera(), width, height)


def test_nan_in_a_mesh_is_rejected_with_its_name():
    plane = Mesh.plane(name="floor")
    plane.positions[1, 2] = np.nan
    with pytest.raises(raster.MeshError, match="floor"):
        rasterize(plane, tilted_camera(), W, H)
    with pytest.raises(raster.MeshError, match="walls.*not finite"):
        Mesh(plane.positions, plane.normals, plane.uvs, plane.tangents, plane.indices, name="walls")
    bad = Mesh.plane()
    with pytest.raises(raster.MeshError, match="indices"):
        Mesh(bad.positions, bad.normals, bad.uvs, bad.tangents, bad.indices + 10, name="x")


def test_huge_scene_coordinates_stay_finite():
    """Coordinates whose squares overflow single precision (1e20) still give unit frame and view vectors."""
    s = 1e20
    cam = Camera(eye=(0.1 * s, -1.5 * s, 1.2 * s), target=(0, 0, 0), up=(0, 0, 1), fov_y=45, aspect=W / H,
                 near=0.01 * s, far=10 * s)
    fr = rasterize([(Mesh.plane(size=1.0), raster.transform.scale(s))], cam, W, H, attributes=("view", "frame"))
    assert fr.count > 0
    for arr in (fr.view, fr.normal, fr.tangent, fr.bitangent):
        assert np.isfinite(arr).all()
        assert np.allclose(np.linalg.norm(arr, axis=1), 1.0, atol=1e-5)
    small = rasterize(Mesh.plane(size=1.0), Camera(eye=(0.1, -1.5, 1.2), target=(0, 0, 0), up=(0, 0, 1), fov_y=45,
                                                   aspect=W / H), W, H, attributes=("view",))
    assert np.array_equal(small.pixel, fr.pixel)
    assert np.abs(small.view - fr.view).max() < 1e-5


def test_camera_matrices_are_computed_once_and_frozen():
    cam = Camera(eye=(1.0, -2.0, 3.0), target=(0.0, 0.5, 0.0), up=(0.0, 0.0, 1.0), fov_y=40.0, aspect=1.5)
    # The cached product is the product of the cached factors, and look-at maps the eye to the origin.
    np.testing.assert_allclose(cam.view_projection, cam.projection_matrix @ cam.view_matrix, rtol=0, atol=1e-15)
    np.testing.assert_allclose(cam.view_matrix @ np.array([1.0, -2.0, 3.0, 1.0]), [0, 0, 0, 1], atol=1e-12)
    with pytest.raises(AttributeError, match="immutable"):
        cam.eye = np.zeros(3)
    with pytest.raises(ValueError):
        cam.view_projection[0, 0] = 2.0  # read-only: a frame can never see a half-edited camera


def test_a_tangent_parallel_to_its_normal_is_named_only_when_the_frame_is_needed():
    good = Mesh.plane(size=1.0)
    bad = Mesh.plane(size=1.0, name="bent")
    bad.tangents[2, :3] = bad.normals[2] * 2.0  # no tangent plane left at vertex 2
    cam = Camera(eye=(0.0, 0.0, 2.0), target=(0.0, 0.0, 0.0), fov_y=60.0, aspect=1.0)
    # The second mesh's vertex is reported by its own index, under its own name.
    with pytest.raises(raster.MeshError, match=r"mesh 'bent': a tangent is parallel to its normal \(vertex 2\)"):
        rasterize([good, bad], cam, 16, 16, attributes=("uv", "view"))
    # uv alone needs no frame: that stage is not run, and the image is what the good plane gives.
    both = rasterize([bad], cam, 16, 16, attributes=("uv",))
    ref = rasterize([good], cam, 16, 16, attributes=("uv",))
    np.testing.assert_array_equal(both.uv, ref.uv)


def test_the_uncleared_z_buffer_never_leaks_between_frames():
    """The z-buffer is not cleared between frames (a pixel without a triangle ignores its depth):
    a far surface drawn after a near one, or over NaN garbage, is drawn exactly as on its own."""
    from raster import rasterizer

    cam = Camera(eye=(0.0, 0.0, 3.0), target=(0.0, 0.0, 0.0), fov_y=60.0, aspect=W / H, near=0.1, far=10.0)
    far_plane = Mesh.plane(size=3.0)  # depth ~0.97 in the window
    near_plane = (Mesh.plane(size=3.0), raster.transform.translate(0.0, 0.0, 2.8))  # depth ~0.0
    reference = rasterize(far_plane, cam, W, H, attributes=("uv", "depth"))
    assert reference.count > 0 and reference.depth.min() > 0.9
    rasterize(near_plane, cam, W, H, attributes=("uv", "depth"))  # leaves small depths behind
    again = rasterize(far_plane, cam, W, H, attributes=("uv", "depth"))
    zbuf, _ = rasterizer._visibility_buffers(W * H)
    zbuf[:] = np.nan
    over_nan = rasterize(far_plane, cam, W, H, attributes=("uv", "depth"))
    for result in (again, over_nan):
        for field in ("pixel", "uv", "depth"):
            assert np.array_equal(getattr(result, field), getattr(reference, field)), field


def test_covered_mask_marks_exactly_the_fragment_pixels():
    fr = raster.Fragments(width=4, height=3, pixel=np.array([0, 5, 6, 11], dtype=np.int32))
    expected = np.zeros((3, 4), dtype=bool)
    expected[0, 0] = expected[1, 1] = expected[1, 2] = expected[2, 3] = True
    assert np.array_equal(fr.covered(), expected)
    with pytest.raises(IndexError, match="pixel index 12 outside a frame of 12 pixels"):
        raster.Fragments(width=4, height=3, pixel=np.array([1, 12], dtype=np.int32)).covered()
