"""``steep``, the NumPy template method, against ``layered``'s kernel with the same march."""

import numpy as np
import pytest

import parallax
from parallax import HeightField


@pytest.fixture(scope="module")
def bricks(textures_dir):
    return HeightField.from_image(textures_dir / "bricks_ambientcg" / "Bricks076C_height.png", 0.08)


def _rays(n, seed, max_angle=80.0):
    rng = np.random.default_rng(seed)
    theta = np.radians(rng.uniform(0.0, max_angle, n))
    phi = rng.uniform(0.0, 2 * np.pi, n)
    view = np.column_stack([np.sin(theta) * np.cos(phi), np.sin(theta) * np.sin(phi), -np.cos(theta)])
    return rng.random((n, 2)), view


@pytest.mark.parametrize("layers", [1, 8, 32])
def test_steep_stops_at_the_same_sample_as_layered_without_refinement(bricks, layers):
    uv0, view = _rays(20000, layers)
    steep = parallax.get("steep", layers=layers).trace(bricks, uv0, view)
    kernel = parallax.get("layered", min_layers=layers, max_layers=layers, refine="none").trace(bricks, uv0, view)
    # The same sample of the same march: the counts agree exactly, the points to rounding.
    np.testing.assert_array_equal(steep.iterations, kernel.iterations)
    np.testing.assert_array_equal(steep.height_fetches, kernel.height_fetches)
    np.testing.assert_array_equal(steep.hit, kernel.hit)
    np.testing.assert_allclose(steep.w, kernel.w, atol=1e-12)
    np.testing.assert_allclose(steep.uv, kernel.uv, atol=1e-9)
    np.testing.assert_allclose(steep.t, kernel.t, atol=1e-9)


def test_steep_on_a_flat_surface_and_for_rays_that_do_not_descend():
    hf = HeightField(np.full((8, 8), 0.25), 0.1)
    view = np.array([[0.6, 0.0, -0.8], [0.0, 0.0, -1.0], [1.0, 0.0, 0.0], [0.0, 0.0, 0.0]])
    uv0 = np.full((4, 2), 0.5)
    r = parallax.get("steep", layers=4).trace(hf, uv0, view, record=True)
    # Samples at w = 1, 0.75, 0.5, 0.25: the fourth is the first inside (w <= 0.25).
    assert list(r.iterations) == [4, 4, 1, 1] and list(r.hit) == [True, True, False, False]
    np.testing.assert_allclose(r.w, [0.25, 0.25, 1.0, 1.0])
    np.testing.assert_allclose(r.t[:2], [0.75 * 0.1 / 0.8, 0.75 * 0.1])
    np.testing.assert_allclose(r.uv[0], [0.5 + 0.75 * 0.1 * 0.6 / 0.8, 0.5])
    np.testing.assert_allclose(r.uv[2:], uv0[2:])
    assert r.path[0].shape == (4, 3) and r.path[2].shape == (1, 3)


def test_steep_refuses_layers_beyond_the_limit():
    with pytest.raises(parallax.ParameterError, match="MAX_LAYERS"):
        parallax.get("steep", layers=10**6)
