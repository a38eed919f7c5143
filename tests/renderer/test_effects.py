"""Effects against independently computed expectations."""

import math

import numpy as np
import pytest

import parallax
from raster import Texture
from renderer.effects import lighting, self_shadow
from renderer.pipeline import Pipeline
from renderer.scene import parse_scene

W, H = 240, 240
EYE = (0.0, -1.5, 1.0)
R, DEPTH, HEIGHT = 0.25, 0.2, 128 / 255


def _sunken_scene(height_png, on: bool) -> str:
    return f"""format = 1
[output]
width = {W}
height = {H}
[camera]
eye = [{EYE[0]}, {EYE[1]}, {EYE[2]}]
fov_y = 40.0
[materials.floor]
albedo = [0.5, 0.5, 0.5]
height = "{height_png}"
depth = {DEPTH}
method = "exact"
[materials.ball]
albedo = [1.0, 0.0, 0.0]
[[objects]]
shape = "plane"
size = 1.0
material = "floor"
[[objects]]
shape = "sphere"
radius = {R}
segments = 96
rings = 48
material = "ball"
[effects]
depth_offset = {str(on).lower()}
"""


def _boundary_row(result, column):
    """Lowest image row (largest y) of the centre column that shows the ball, scanning up from the floor."""
    ids = np.full(H * W, -1)
    ids[result.fragments.pixel] = result.fragments.object_id
    col = ids.reshape(H, W)[:, column]
    ball_rows = np.flatnonzero(col == 1)
    return ball_rows.max()


def _project_row(pipe, point):
    p = pipe.camera.view_projection @ np.array([*point, 1.0])
    return (1.0 - p[1] / p[3]) / 2.0 * H  # continuous row coordinate (row centres at k + 0.5)


@pytest.mark.parametrize("on", [False, True])
def test_depth_offset_moves_the_intersection_to_the_relief(grey_png, on):
    """A flat relief at height h, depth d lies at z = -(1 - h) d (plane size 1: one texture unit per
    scene unit).  A sphere of radius r at the origin meets it on the circle of radius
    rho = sqrt(r^2 - z^2); seen from (0, -1.5, 1), the centre column's boundary between floor and
    ball is the circle's nearest point (0, -rho, z).  Without depth_offset the cut is the polygon's:
    (0, -r, 0)."""
    png = grey_png(np.full((8, 8), HEIGHT))
    scene = parse_scene(_sunken_scene(png, on), file="sunken_test.toml")
    pipe = Pipeline(scene)
    result = pipe.render()
    z = -(1.0 - HEIGHT) * DEPTH
    rho = math.sqrt(R * R - z * z)
    on_relief = _project_row(pipe, (0.0, -rho, z))
    on_polygon = _project_row(pipe, (0.0, -R, 0.0))
    assert abs(on_relief - on_polygon) > 8  # the two cuts are far apart on screen
    row = _boundary_row(result, W // 2) + 0.5  # the boundary lies within half a pixel of this centre
    expected = on_relief if on else on_polygon
    assert abs(row - expected) <= 1.0, (row, on_relief, on_polygon)
    if on:
        assert result.counters["depth_offset/candidates"].max() == 2
    else:
        assert "depth_offset/candidates" not in result.counters


def test_height_normals_of_a_ramp():
    """h(u) = u on a repeat-free clamp ramp: n = (-d, 0, 1)/sqrt(1 + d^2) away from the edges."""
    Wt = 64
    heights = np.tile((np.arange(Wt) + 0.5) / Wt, (16, 1))
    tex = Texture(heights.astype(np.float32), addressing="clamp")
    uv = np.column_stack([np.linspace(0.2, 0.8, 50), np.full(50, 0.5)]).astype(np.float32)
    d = 0.3
    n = lighting.normals_from_height(tex, d, uv)
    expected = np.array([-d, 0.0, 1.0]) / math.sqrt(1 + d * d)
    assert np.allclose(n, expected, atol=1e-5)


def test_lambert_and_blinn_phong_closed_form():
    from renderer.scene import Light

    light = Light("directional", (0.0, 0.0, -1.0), None, (1.0, 1.0, 1.0), 2.0)
    normal = np.array([[0.0, 0.0, 1.0], [math.sin(0.5), 0.0, math.cos(0.5)]], dtype=np.float32)
    position = np.zeros((2, 3), dtype=np.float32)
    albedo = np.full((2, 3), 0.5, dtype=np.float32)
    c = lighting.shade(albedo, normal, position, (0.0, 0.0, 5.0), [light], specular=0.25, shininess=8.0, ambient=0.1)
    # eye straight above: H = L = +z
    assert np.allclose(c[0], 0.5 * 0.1 + 2.0 * (0.5 * 1.0 + 0.25), atol=1e-5)
    ndl = math.cos(0.5)
    assert np.allclose(c[1], 0.5 * 0.1 + 2.0 * (0.5 * ndl + 0.25 * ndl ** 8), atol=1e-5)


def test_self_shadow_of_a_wall():
    """A wall (h = 1 on texels 32..39 of 64) on a floor (h = 0), depth 0.1, lit from +u at 30 degrees
    elevation: floor points within depth / tan(30 deg) = 0.173 texture units before the wall's foot
    are shadowed, points farther away are lit (the exact method traces the shadow rays)."""
    Wt = 64
    h = np.zeros((8, Wt))
    h[:, 32:40] = 1.0
    hf = parallax.HeightField(h, depth=0.1, addressing="repeat")
    method = parallax.get("exact")
    elev = math.radians(30.0)
    L = np.array([[math.cos(elev), 0.0, math.sin(elev)]])  # toward the light, at +u: shadow falls at u < wall
    shadow_len = 0.1 / math.tan(elev)  # 0.173 texture units
    wall_start = 32 / Wt + 0.5 / Wt  # bilinear ramp between texel centres 31.5/64 and 32.5/64
    us = np.array([wall_start - 0.05, wall_start - 0.12, wall_start - shadow_len - 0.05, 0.1])
    uv = np.column_stack([us, np.full(4, 0.5)])
    vis = self_shadow.visibility(method, hf, uv, np.zeros(4), np.repeat(L, 4, 0), self_shadow.Params())
    assert vis.tolist() == [0.0, 0.0, 1.0, 1.0]
    soft = self_shadow.visibility(method, hf, uv, np.zeros(4), np.repeat(L, 4, 0),
                                  self_shadow.Params(penumbra=10.0, samples=8))
    again = self_shadow.visibility(method, hf, uv, np.zeros(4), np.repeat(L, 4, 0),
                                   self_shadow.Params(penumbra=10.0, samples=8))
    assert np.array_equal(soft, again)  # fixed seed: deterministic
    assert soft[0] == 0.0 and soft[3] == 1.0


def test_flat_relief_casts_no_shadow():
    hf = parallax.HeightField(np.full((8, 8), 0.5), depth=0.1)
    rng = np.random.default_rng(1)
    uv = rng.random((200, 2))
    L = np.column_stack([rng.normal(size=(200, 2)) * 0.5, np.ones(200)])
    L /= np.linalg.norm(L, axis=1, keepdims=True)
    for name in ("layered", "exact"):
        vis = self_shadow.visibility(parallax.get(name), hf, uv, np.full(200, 0.5), L, self_shadow.Params())
        assert (vis == 1.0).all(), name


def test_silhouette_discards_rays_leaving_a_clamped_cube(grey_png):
    png = grey_png(np.full((8, 8), 0.0))  # a box of depth 0.1 below every face
    text = f"""format = 1
[output]
width = 96
height = 96
[camera]
eye = [1.2, -1.6, 1.1]
fov_y = 40.0
[materials.box]
albedo = [0.8, 0.8, 0.8]
height = "{png}"
depth = 0.1
addressing = "clamp"
method = "exact"
[[objects]]
shape = "cube"
size = 1.0
material = "box"
[effects]
silhouette = {{}}
"""
    on = Pipeline(parse_scene(text, file="s.toml")).render()
    off = Pipeline(parse_scene(text.replace("silhouette = {}", ""), file="s.toml")).render()
    dropped = int(on.counters["silhouette/discarded"].sum())
    assert dropped > 0 and "silhouette/discarded" not in off.counters
    assert on.fragments.count == off.fragments.count - dropped
    u, v = on.fragments.uv[:, 0], on.fragments.uv[:, 1]
    assert ((u >= 0) & (u <= 1) & (v >= 0) & (v <= 1)).all()
