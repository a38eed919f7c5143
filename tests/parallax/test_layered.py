"""``layered``: the march, the layer count, the refinements, and the feature it steps through."""

import math
from pathlib import Path

import numpy as np
import pytest

import parallax
from parallax import HeightField, ParameterError

BRICKS = Path(__file__).resolve().parents[2] / "scenes" / "textures" / "bricks_ambientcg" / "Bricks076C_height.png"


def unit(v):
    v = np.asarray(v, dtype=np.float64)
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def test_parameters():
    m = parallax.get("layered")
    assert (m.params.min_layers, m.params.max_layers, m.params.refine, m.params.binary_steps) == (8, 32, "linear", 5)
    with pytest.raises(ParameterError, match="min_layers .*must not exceed max_layers"):
        parallax.get("layered", min_layers=40, max_layers=32)
    with pytest.raises(ParameterError, match="did you mean 'binary'"):
        parallax.get("layered", refine="binari")
    with pytest.raises(ParameterError, match="must be >= 1"):
        parallax.get("layered", min_layers=0)
    with pytest.raises(ParameterError, match="integer"):
        parallax.get("layered", max_layers=32.5)
    assert "refine='binary'" in repr(parallax.get("layered", refine="binary"))


@pytest.mark.parametrize("vz", [-1.0, -0.8, -0.5, -0.3, -0.05])
@pytest.mark.parametrize("height", [0.0, 0.3, 0.625, 1.0])
def test_layer_count_and_cost_on_a_flat_surface(vz, height):
    # n = round(32 + (8 - 32) |V.z|); the march samples w_k = 1 - k/n and stops at the first
    # k with w_k <= c, i.e. k = ceil(n (1 - c)); linear refinement adds one (fetch-free) step.
    hf = HeightField(np.full((4, 4), height), 0.1)
    vx = math.sqrt(1 - vz * vz)
    c = float(np.float32(height))
    n = int(math.floor(32 - 24 * abs(vz) + 0.5))
    k = math.ceil(n * (1 - c) - 1e-12)
    for refine, extra_iter, extra_fetch in [("none", 0, 0), ("linear", 1, 0), ("binary", 5, 5)]:
        r = parallax.get("layered", refine=refine).trace(hf, [[0.2, 0.3]], [[vx, 0.0, vz]])
        refined = k > 0
        assert r.height_fetches[0] == k + 1 + (extra_fetch if refined else 0), refine
        assert r.iterations[0] == k + 1 + (extra_iter if refined else 0), refine
        t_sample = (k / n) * 0.1 / -vz
        if refine == "linear":
            # POM is exact on a plane
            assert r.t[0] == pytest.approx((1 - c) * 0.1 / -vz, abs=1e-12)
        elif refine == "none":
            assert r.t[0] == pytest.approx(t_sample, abs=1e-12)
        assert r.hit[0]


def test_a_feature_thinner_than_a_layer_is_stepped_through():
    # One row of 64 texels, all 0 but texel 20 at 1: a tent 2 texels wide (h = 1 - |x - 20| in
    # texel-centre space x = 64 u - 0.5).  With 8 layers, V = (1, 0, -1)/sqrt(2) and depth 0.5, the
    # ray advances 64 * 0.5 / 8 = 4 texels per layer: from x0 = 2 the samples sit at x = 2, 6, ...,
    # 34, all on the floor (h = 0, the tent lies between the samples at 18 and 22), so the march
    # stops at the last one, x = 34, w = 0, whatever the refinement (the bracket [w = 1/8, 0] holds
    # only floor).  The true first hit is on the tent's rising side, h = x - 19:
    # 1 - (x - 2)/32 = x - 19  =>  x = 642/33, w = 15/33.
    heights = np.zeros((1, 64))
    heights[0, 20] = 1.0
    hf = HeightField(heights, 0.5)
    uv0 = [[2.5 / 64, 0.5]]
    view = [[1.0, 0.0, -1.0]]
    exact = parallax.get("exact").trace(hf, uv0, view)
    assert exact.uv[0, 0] == pytest.approx((642 / 33 + 0.5) / 64, abs=1e-12)
    assert exact.w[0] == pytest.approx(15 / 33, abs=1e-12)
    for refine in ("none", "linear", "binary"):
        r = parallax.get("layered", min_layers=8, max_layers=8, refine=refine).trace(hf, uv0, view)
        assert r.uv[0, 0] == pytest.approx((34 + 0.5) / 64, abs=1e-12), refine
        assert r.w[0] == pytest.approx(0.0, abs=1e-12), refine
        # It went through the feature: the overshoot is (34 - 642/33) texels along u.
        assert (r.uv[0, 0] - exact.uv[0, 0]) * 64 == pytest.approx(34 - 642 / 33, abs=1e-9)
    # Twice the layers put a sample at x = 20, the tent's peak, and the march stops there.
    r = parallax.get("layered", min_layers=16, max_layers=16, refine="none").trace(hf, uv0, view)
    assert r.uv[0, 0] == pytest.approx(20.5 / 64, abs=1e-12) and r.w[0] == pytest.approx(0.4375)


def test_binary_steps_zero_is_no_refinement():
    rng = np.random.default_rng(0)
    hf = HeightField(rng.random((16, 16)), 0.1)
    uv0 = rng.random((500, 2))
    view = unit(np.column_stack([rng.normal(size=(500, 2)), -rng.uniform(0.1, 1, 500)]))
    a = parallax.get("layered", refine="none").trace(hf, uv0, view)
    b = parallax.get("layered", refine="binary", binary_steps=0).trace(hf, uv0, view)
    np.testing.assert_array_equal(a.uv, b.uv)
    np.testing.assert_array_equal(a.height_fetches, b.height_fetches)


def test_refinements_are_ordered_in_accuracy_on_a_real_map():
    import imageio.v3 as iio

    img = iio.imread(BRICKS).astype(np.float64) / 255.0
    heights = img.reshape(256, 4, 256, 4).mean(axis=(1, 3))  # 256^2, for speed
    depth = 0.08
    hf = HeightField(heights, depth)
    rng = np.random.default_rng(4)
    n = 5000
    tilt = np.radians(rng.uniform(30, 70, n))
    phi = rng.uniform(0, 2 * np.pi, n)
    view = np.column_stack([np.sin(tilt) * np.cos(phi), np.sin(tilt) * np.sin(phi), -np.cos(tilt)])
    uv0 = rng.random((n, 2))
    exact = parallax.get("exact").trace(hf, uv0, view)
    s = hf.texel_scale

    def error(**params):
        r = parallax.get("layered", **params).trace(hf, uv0, view)
        e = np.sqrt((((r.uv - exact.uv) * s) ** 2).sum(axis=1) + ((r.w - exact.w) * depth * s) ** 2)
        return np.median(e), e.mean()

    none, linear, binary = error(refine="none"), error(refine="linear"), error(refine="binary")
    binary8 = error(refine="binary", binary_steps=8)
    more_layers = error(refine="linear", min_layers=16, max_layers=64)
    for stat in (0, 1):  # median and mean
        assert none[stat] > linear[stat] > binary[stat] > binary8[stat]
        assert more_layers[stat] < linear[stat]


def test_grazing_views_stay_finite():
    rng = np.random.default_rng(1)
    for addressing in ("repeat", "clamp"):
        hf = HeightField(rng.random((8, 8)), 0.05, addressing)
        r = parallax.get("layered", refine="binary").trace(hf, [[0.5, 0.5]] * 2, [[1.0, 0.5, -1e-9], [0.0, 1.0, -1e-12]])
        assert r.hit.all()
        assert np.isfinite(r.uv).all() and np.isfinite(r.t).all()
        assert r.t.min() > 1e6  # the samples really are far away
        assert r.iterations.max() <= 33 + 6


def test_record_holds_the_samples():
    hf = HeightField(np.full((4, 4), 0.5), 0.1)
    m = parallax.get("layered", min_layers=4, max_layers=4, refine="none")
    r = m.trace(hf, [[0.1, 0.1]], [[0.6, 0.0, -0.8]], record=True)
    # 4 layers: samples at w = 1, 0.75, 0.5 (solid: stop); t = (1 - w) * 0.1 / 0.8
    w = np.array([1.0, 0.75, 0.5])
    t = (1 - w) * 0.1 / 0.8
    np.testing.assert_allclose(r.path[0], np.column_stack([0.1 + 0.6 * t, np.full(3, 0.1), w]), atol=1e-15)
