"""``exact``: the ground truth, checked against hand-solved rays (closed forms, no other method)."""

import math

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

import parallax
from parallax import HeightField


def unit(v):
    v = np.asarray(v, dtype=np.float64)
    return v / np.linalg.norm(v)


def trace1(hf, uv0, view, **params):
    return parallax.get("exact", **params).trace(hf, [uv0], [view])


# -- flat surfaces -------------------------------------------------------------------------
@pytest.mark.parametrize("height", [0.0, 0.25, 0.5, 0.8, 1.0])
@pytest.mark.parametrize("addressing", ["repeat", "clamp"])
@pytest.mark.parametrize("view", [(0.3, -0.2, -0.9), (0.0, 0.0, -1.0), (-0.9, 0.1, -0.2)])
def test_flat(height, addressing, view):
    depth = 0.1
    hf = HeightField(np.full((8, 16), height), depth, addressing)
    uv0 = np.array([0.3, 0.7])
    v = unit(view)
    r = trace1(hf, uv0, view)
    height = float(np.float32(height))  # the map stores float32 (0.8 is not exact)
    t = (1.0 - height) * depth / (-v[2])
    assert r.hit[0]
    assert r.t[0] == pytest.approx(t, abs=1e-12)
    np.testing.assert_allclose(r.uv[0], uv0 + t * v[:2], atol=1e-12)
    assert r.w[0] == pytest.approx(height, abs=1e-12)


# -- a constant slope ----------------------------------------------------------------------
def test_constant_slope():
    # Texel i of an 8-wide clamp map holds 0.125 * i, so between texel centres h = 0.125 * x with
    # x = u * 8 - 0.5 (texel-centre space): a plane.  The ray: u = u0 + Vx t, w = 1 + Vz t / depth.
    W, depth = 8, 0.25
    heights = np.tile(0.125 * np.arange(W), (3, 1))
    hf = HeightField(heights, depth, "clamp")
    v = unit([1.0, 0.0, -0.5])
    u0 = 0.1875  # x0 = 1
    # 1 + Vz t / depth = 0.125 * ((u0 + Vx t) * 8 - 0.5)  =>  t = (1 - 0.125 x0) / (Vx - Vz / depth)
    t = (1.0 - 0.125 * 1.0) / (0.125 * 8 * v[0] - v[2] / depth)
    r = trace1(hf, [u0, 0.5], v)
    assert r.t[0] == pytest.approx(t, rel=1e-12)
    assert r.uv[0, 0] == pytest.approx(u0 + v[0] * t, rel=1e-12)
    x = (u0 + v[0] * t) * W - 0.5
    assert 1.0 < x < W - 1  # the hit is inside the plane part, as designed
    assert r.w[0] == pytest.approx(0.125 * x, rel=1e-12)


# -- one bilinear cell, hand-solved quadratics ---------------------------------------------
def test_bilinear_cell_quadratic():
    # 2x2 clamp map: cell 0 spans u, v in [0.25, 0.75]; in it h = h00 + B fx + C fy + D fx fy with
    # h00 = 0.25, B = 0.25, C = 0.5, D = -1.  Along fx = fy = s (V.x = V.y), h = 0.25 + 0.75 s - s^2.
    # With V = (1, 1, -1)/sqrt(3) and depth 0.5: fx = 2 V.x t, w = 1 - s, so the hit solves
    # s^2 - 1.75 s + 0.75 = 0  =>  s = 0.75 (the other root is 1.0).
    hf = HeightField(np.array([[0.25, 0.5], [0.75, 0.0]]), 0.5, "clamp")
    v = unit([1.0, 1.0, -1.0])
    r = trace1(hf, [0.25, 0.25], v)
    s = 0.75
    assert r.hit[0]
    np.testing.assert_allclose(r.uv[0], [0.25 + s / 2, 0.25 + s / 2], atol=1e-12)
    assert r.w[0] == pytest.approx(1.0 - s, abs=1e-12)
    assert r.t[0] == pytest.approx(s / (2 * v[0]), abs=1e-12)


def test_tangent_root():
    # h00 = 0.75, h10 = 0.75, h01 = 1, h11 = 0: along fx = fy = s, h = 0.75 + 0.25 s - s^2.
    # With V = (1, 1, -0.75) (normalised) and depth 0.5, w = 1 - 0.75 s, so the ray's height above
    # the patch is (s - 0.5)^2: it touches the surface at s = 0.5 and would rise again.  Touching
    # is a hit (solid is w <= h).
    hf = HeightField(np.array([[0.75, 0.75], [1.0, 0.0]]), 0.5, "clamp")
    r = trace1(hf, [0.25, 0.25], [1.0, 1.0, -0.75])
    assert r.hit[0]
    np.testing.assert_allclose(r.uv[0], [0.5, 0.5], atol=1e-6)
    assert r.w[0] == pytest.approx(0.625, abs=1e-6)


def test_start_in_solid():
    # h(uv0) = 1: the entry point is already solid, the hit is at t = 0.
    heights = np.zeros((4, 4))
    heights[1, 1] = 1.0
    hf = HeightField(heights, 0.2)
    uv0 = [1.5 / 4, 1.5 / 4]  # the centre of texel (1, 1)
    r = trace1(hf, uv0, [0.6, 0.0, -0.8])
    assert r.hit[0] and r.t[0] == 0.0 and r.w[0] == 1.0
    np.testing.assert_array_equal(r.uv[0], uv0)


# -- a step edge ---------------------------------------------------------------------------
def test_step_edge():
    # Texels 0..3 at 0, 4..7 at 1: between the centres of texels 3 and 4 (x in [3, 4]) h = x - 3.
    # V = (1, 0, -1)/sqrt(2), depth 0.5, W = 8: from x0 = 1, w = 1 - (x - 1) / 4, so the ray meets
    # the ramp at 1 - (x - 1)/4 = x - 3  =>  x = 3.4, w = 0.4.
    heights = np.repeat([[0.0, 0.0, 0.0, 0.0, 1.0, 1.0, 1.0, 1.0]], 2, axis=0)
    hf = HeightField(heights, 0.5, "clamp")
    r = trace1(hf, [1.5 / 8, 0.5], [1.0, 0.0, -1.0])
    assert r.hit[0]
    assert r.uv[0, 0] == pytest.approx((3.4 + 0.5) / 8, abs=1e-12)
    assert r.w[0] == pytest.approx(0.4, abs=1e-12)
    assert r.t[0] == pytest.approx(2.4 / 8 * math.sqrt(2), abs=1e-12)


# -- wrap-around and clamp at the tile border ----------------------------------------------
def test_repeat_wraps_across_the_border():
    # One row [1, 0, 0, 0], repeat: cell 3 (x in [3, 4]) joins texel 3 (h = 0) to texel 0 of the next
    # tile (h = 1), so h = x - 3 there.  V = (1, 0, -0.5), depth 0.5: from x0 = 2, w = 1 - (x - 2)/4,
    # hit at x = 3.6 (u = 1.025, past the border), w = 0.6.
    hf = HeightField(np.array([[1.0, 0.0, 0.0, 0.0]]), 0.5, "repeat")
    v = unit([1.0, 0.0, -0.5])
    for shift in [(0, 0), (7, -3), (-1000, 2000)]:
        uv0 = np.array([0.625, 0.3]) + shift
        r = trace1(hf, uv0, v)
        assert r.hit[0]
        assert r.uv[0, 0] - shift[0] == pytest.approx(1.025, abs=1e-9)
        assert r.w[0] == pytest.approx(0.6, abs=1e-12)
        assert r.t[0] == pytest.approx(1.6 / (4 * v[0]), abs=1e-9)


def test_clamp_extends_the_edge():
    # The same row with clamp: past texel 3's centre the surface stays at 0, so the ray reaches the
    # bottom: w = 1 - (x - 2)/4 = 0 at x = 6 (u = 1.625).
    hf = HeightField(np.array([[1.0, 0.0, 0.0, 0.0]]), 0.5, "clamp")
    r = trace1(hf, [0.625, 0.3], [1.0, 0.0, -0.5])
    assert r.hit[0]
    assert r.uv[0, 0] == pytest.approx(1.625, abs=1e-12)
    assert r.w[0] == pytest.approx(0.0, abs=1e-12)
    # Far outside on the left the clamped extension is texel 0, at height 1: a ray entering at
    # u = -50 starts in the solid (t = 0).
    r = trace1(hf, [-50.0, 0.3], [1.0, 0.0, -0.5])
    assert r.hit[0] and r.t[0] == 0.0


def test_one_by_one_and_one_by_n_maps():
    hf = HeightField(np.array([[0.5]]), 0.2)
    r = trace1(hf, [3.3, -7.1], [0.1, 0.2, -0.5])
    v = unit([0.1, 0.2, -0.5])
    assert r.t[0] == pytest.approx(0.5 * 0.2 / -v[2], abs=1e-12)
    # A 1xN map varies along u only: compare with the same ramp as an N-row map transposed.
    row = np.array([[0.0, 0.5, 1.0, 0.25, 0.75]])
    a = HeightField(row, 0.3)
    b = HeightField(row.T, 0.3)
    ra = parallax.get("exact").trace(a, [[0.13, 0.4]], [[0.7, 0.05, -0.4]])
    rb = parallax.get("exact").trace(b, [[0.4, 0.13]], [[0.05, 0.7, -0.4]])
    assert ra.t[0] == pytest.approx(rb.t[0], abs=1e-12)
    np.testing.assert_allclose(ra.uv[0], rb.uv[0][::-1], atol=1e-12)


def test_max_cells_gives_up_as_documented():
    rng = np.random.default_rng(3)
    hf = HeightField(rng.random((16, 16)), 0.05)
    r = parallax.get("exact", max_cells=50).trace(hf, [[0.5, 0.5]], [[1.0, 0.3, -1e-9]])
    assert not r.hit[0]
    assert r.iterations[0] == 50
    assert r.t[0] == 0.0 and r.w[0] == 1.0
    np.testing.assert_array_equal(r.uv[0], [0.5, 0.5])


# -- any ray ends on the surface, and nothing before it is solid ---------------------------
@settings(max_examples=60, deadline=None)
@given(
    seed=st.integers(0, 2**31 - 1),
    addressing=st.sampled_from(["repeat", "clamp"]),
    shape=st.sampled_from([(1, 1), (1, 5), (4, 4), (6, 3), (16, 16)]),
    u0=st.floats(-3, 3),
    v0=st.floats(-3, 3),
    angle=st.floats(0, 2 * math.pi),
    tilt=st.floats(0.05, 1.4),
)
def test_hit_is_the_first_solid_point(seed, addressing, shape, u0, v0, angle, tilt):
    rng = np.random.default_rng(seed)
    depth = 0.2
    hf = HeightField(rng.random(shape), depth, addressing)
    v = np.array([math.sin(tilt) * math.cos(angle), math.sin(tilt) * math.sin(angle), -math.cos(tilt)])
    r = trace1(hf, [u0, v0], v)
    assert r.hit[0]
    # On the surface ...
    assert hf.sample(r.uv)[0] == pytest.approx(r.w[0], abs=1e-9)
    # ... on the ray ...
    assert r.w[0] == pytest.approx(1.0 + v[2] * r.t[0] / depth, abs=1e-12)
    # ... and the first: a dense sampling of the ray before it finds no solid point.
    ts = np.linspace(0.0, r.t[0], 4001)[:-1]
    w = 1.0 + v[2] * ts / depth
    h = hf.sample(np.column_stack([u0 + v[0] * ts, v0 + v[1] * ts]))
    assert np.all(w - h > -1e-9)


# -- the pyramid's skipping changes nothing --------------------------------------------------
@pytest.mark.parametrize("rows, cols", [(256, 256), (96, 160)])
def test_pyramid_walk_matches_the_plain_cell_walk_on_a_real_map(rows, cols):
    # repeat addressing walks the max pyramid; clamp addressing visits every cell.  Inside the map
    # (rays that start and end away from the borders) both trace the same surface.  96 x 160: the
    # levels hold 3 x 5 to 96 x 160 blocks, which the walk wraps by division, not by a mask.
    import imageio.v3 as iio
    from pathlib import Path

    path = Path(__file__).resolve().parents[2] / "scenes" / "textures" / "rock_ambientcg" / "Rock20_height.png"
    heights = iio.imread(path).astype(np.float64)[::4, ::4][:rows, :cols] / 255.0
    rep = HeightField(heights, 0.08, "repeat")
    cla = HeightField(heights, 0.08, "clamp")
    rng = np.random.default_rng(8)
    n = 4000
    uv0 = rng.uniform(0.2, 0.8, (n, 2))
    tilt = np.radians(rng.uniform(0, 80, n))
    phi = rng.uniform(0, 2 * np.pi, n)
    view = np.column_stack([np.sin(tilt) * np.cos(phi), np.sin(tilt) * np.sin(phi), -np.cos(tilt)])
    exact = parallax.get("exact")
    a = exact.trace(rep, uv0, view)
    b = exact.trace(cla, uv0, view)
    inside = ((a.uv > 0.05) & (a.uv < 0.95)).all(axis=1)
    assert inside.mean() > 0.9
    np.testing.assert_allclose(a.t[inside], b.t[inside], atol=1e-12)
    np.testing.assert_allclose(a.uv[inside], b.uv[inside], atol=1e-12)
    # and the pyramid saves work: fewer cells solved than the plain walk visits
    assert a.height_fetches[inside].mean() < 0.5 * b.height_fetches[inside].mean()
