"""``offset``: the closed forms of offset-limited, classic and scale-and-bias parallax."""

import numpy as np
import pytest

import parallax
from parallax import HeightField


def unit(v):
    v = np.asarray(v, dtype=np.float64)
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


@pytest.fixture(scope="module")
def slope():
    # A map whose bilinear heights vary: h(uv0) comes from HeightField.sample (the NumPy reference).
    x = np.arange(8) / 7.0
    return HeightField(np.outer(np.linspace(0.2, 0.9, 6), x * 0.5 + 0.5), 0.07, "clamp")


@pytest.mark.parametrize("limit", [True, False])
@pytest.mark.parametrize("scale_bias", [False, True])
def test_closed_forms(slope, limit, scale_bias):
    rng = np.random.default_rng(2)
    uv0 = rng.uniform(-0.2, 1.2, (50, 2))
    view = unit(np.column_stack([rng.normal(size=(50, 2)), -rng.uniform(0.05, 1, 50)]))
    r = parallax.get("offset", limit=limit, scale_bias=scale_bias).trace(slope, uv0, view)
    h0 = slope.sample(uv0)
    c = 0.5 if scale_bias else 1.0
    t = (c - h0) * slope.depth
    if not limit:
        t = t / -view[:, 2]
    np.testing.assert_allclose(r.t, t, atol=1e-14)
    np.testing.assert_allclose(r.uv, uv0 + t[:, None] * view[:, :2], atol=1e-14)
    np.testing.assert_allclose(r.w, h0, atol=1e-7)  # the height read at uv0
    assert r.hit.all()
    assert (r.iterations == 1).all() and (r.height_fetches == 1).all() and (r.map_fetches == 0).all()


def test_classic_formula_is_exact_on_a_flat_surface():
    hf = HeightField(np.full((4, 4), 0.25), 0.1)
    view = unit([[0.6, 0.0, -0.8]])
    classic = parallax.get("offset", limit=False).trace(hf, [[0.3, 0.4]], view)
    exact = parallax.get("exact").trace(hf, [[0.3, 0.4]], view)
    np.testing.assert_allclose(classic.uv, exact.uv, atol=1e-15)
    limited = parallax.get("offset").trace(hf, [[0.3, 0.4]], view)
    # The limited shift is the classic one times -V.z.
    np.testing.assert_allclose(limited.uv - [0.3, 0.4], (exact.uv - [0.3, 0.4]) * 0.8, atol=1e-15)


def test_grazing_clamp():
    hf = HeightField(np.full((2, 2), 0.5), 0.1)
    r = parallax.get("offset", limit=False).trace(hf, [[0.5, 0.5]], [[1.0, 0.0, -1e-9]])
    # -V.z is clamped to 1e-3: t = (1 - 0.5) * 0.1 / 1e-3
    assert r.t[0] == pytest.approx(50.0, rel=1e-9)
    assert r.uv[0, 0] == pytest.approx(50.5, rel=1e-9)
    limited = parallax.get("offset").trace(hf, [[0.5, 0.5]], [[1.0, 0.0, -1e-9]])
    assert limited.t[0] == pytest.approx(0.05)


def test_scale_bias_shifts_backwards_above_mid_depth():
    hf = HeightField(np.full((2, 2), 0.75), 0.2)
    r = parallax.get("offset", scale_bias=True).trace(hf, [[0.5, 0.5]], [[1.0, 0.0, -1.0]])
    assert r.t[0] == pytest.approx(-0.25 * 0.2)
    assert r.uv[0, 0] < 0.5


def test_rays_that_do_not_descend():
    hf = HeightField(np.array([[1.0, 0.0], [0.0, 0.0]]), 0.1, "clamp")
    uv0 = [[0.1, 0.1], [0.9, 0.9]]  # h = 1 (clamped corner), h = 0
    r = parallax.get("offset").trace(hf, uv0, [[0.5, 0.0, 0.2], [0.0, 0.0, 0.0]])
    assert list(r.hit) == [True, False]
    np.testing.assert_array_equal(r.uv, uv0)
    assert (r.t == 0).all() and (r.w == 1).all()


def test_record():
    hf = HeightField(np.full((2, 2), 0.5), 0.1)
    m = parallax.get("offset")
    assert m.record_capacity(hf) == 2
    r = m.trace(hf, [[0.5, 0.5]], [[0.6, 0.0, -0.8]], record=True)
    np.testing.assert_allclose(r.path[0], [[0.5, 0.5, 1.0], [0.5 + 0.05 * 0.6, 0.5, 0.5]], atol=1e-15)
