"""Cone-map bakes (``parallax/bakers/cone_step.py``): the bounded search equals the exhaustive one,
hand-worked ratios, the cone property checked by brute force on the bilinear surface, the cache."""

from __future__ import annotations

import math

import numpy as np
import pytest

from parallax import HeightField
from parallax.bakers.cone_step import CAP, _Problem, _search, bake_cone_step, cone_step_map, naive_search

from _distance_helpers import bundled


@pytest.fixture(autouse=True)
def _cache(tmp_path, monkeypatch):
    monkeypatch.setenv("RASTER_CACHE_DIR", str(tmp_path))


def fast(h, addressing, construction, s=1):
    return _search(_Problem(h, addressing, construction, s), 2)


SMALL = [(8, 8), (5, 7), (1, 1), (1, 6), (6, 1), (12, 12)]


@pytest.mark.parametrize("construction", ["conservative", "relaxed", "dummer"])
@pytest.mark.parametrize("addressing", ["repeat", "clamp"])
def test_the_bounded_search_equals_the_naive_one_on_small_maps(construction, addressing):
    rng = np.random.default_rng(3)
    for shape in SMALL:
        h = rng.random(shape)
        for s in ((1, 2, 3) if construction != "dummer" else (1,)):
            np.testing.assert_array_equal(fast(h, addressing, construction, s),
                                          naive_search(h, addressing, construction, s), err_msg=f"{shape}, {s}")


@pytest.mark.slow
@pytest.mark.parametrize("construction,addressing,n", [("conservative", "repeat", 64), ("relaxed", "repeat", 64),
                                                       ("dummer", "repeat", 48), ("conservative", "clamp", 40),
                                                       ("relaxed", "clamp", 40)])
def test_the_bounded_search_equals_the_naive_one_on_a_real_map(construction, addressing, n):
    h = bundled("rock_ambientcg", n).heights
    np.testing.assert_array_equal(fast(h, addressing, construction), naive_search(h, addressing, construction))


def test_dummer_ratios_by_hand():
    """One row [0, 0.5, 1, 0.5], repeating: texel 0 sees 0.5 one texel away (ratio 1 / 0.5 = 2) and 1
    two texels away (2 / 1 = 2); texel 1 sees 1 one texel away (2); texel 2 is the top (CAP)."""
    r = fast(np.array([[0.0, 0.5, 1.0, 0.5]]), "repeat", "dummer")
    np.testing.assert_array_equal(r, [[2.0, 2.0, CAP, 2.0]])


def test_conservative_ratio_by_hand():
    """A one-texel spike at texel (0, 0) of a 4 x 4 zero map, repeating.  Cell (2, 2) (between texel
    centres 2 and 3) lies at the floor; its near ring holds cell (3, 3), which has the spike as a
    corner: slopes up to 1 per texel along x and y, so L = sqrt(2) and the near bound is 1 / sqrt(2).
    The far spike cells are one texel away, one unit higher: ratio 1.  So 1 / sqrt(2)."""
    h = np.zeros((4, 4))
    h[0, 0] = 1.0
    r = fast(h, "repeat", "conservative")
    assert r[2, 2] == 1.0 / math.sqrt(2.0)
    # The spike's own cells have a corner at 1 and one at 0: their base is 0 and they are near
    # themselves, so the same slope bound; nothing is higher than 1, so a cell whose base is 1 gets CAP.
    assert r[0, 0] == 1.0 / math.sqrt(2.0)
    assert fast(np.ones((3, 3)), "repeat", "conservative").min() == CAP


def _cone_holds_no_relief(hf, ratios, s, rng, n_apex=4000, n_q=4000):
    """Brute force on the bilinear surface: apexes p uniform in the tile, their region's ratio c, and
    points q anywhere in a band around: h(q) <= h(p) + |q - p| / c (texel metric, w units)."""
    H, W = hf.shape
    T = max(W, H)
    p = rng.random((n_apex, 2))
    q = p[:, None, :] + rng.normal(scale=rng.choice([2.0, 8.0, 32.0], size=(n_apex, 1, 1)) / T, size=(n_apex, n_q // 40, 2))
    x = np.mod(p[:, 0] * W - 0.5, W).astype(int) % W
    y = np.mod(p[:, 1] * H - 0.5, H).astype(int) % H
    c = ratios[y // s, x // s].astype(np.float64)
    hp = hf.sample(p)
    hq = hf.sample(q.reshape(-1, 2)).reshape(q.shape[:2])
    dist = np.linalg.norm((q - p[:, None, :]) * np.array([T, T]), axis=2)
    return float(np.max(hq - hp[:, None] - dist / c[:, None]))


@pytest.mark.parametrize("s", [1, 2])
def test_conservative_cones_hold_no_relief_anywhere_in_their_region(s):
    rng = np.random.default_rng(8)
    hf = bundled("rock_ambientcg", 32)
    ratios = bake_cone_step(hf, "conservative", s).values[0]
    assert _cone_holds_no_relief(hf, ratios, s, rng) <= 1e-12


def test_dummer_cones_do_hold_relief_between_texel_centres():
    """The textbook cones from texel-centre heights: some apex between centres sees the surface
    inside its (bilinearly read, here nearest-cell) cone."""
    rng = np.random.default_rng(9)
    hf = bundled("rock_ambientcg", 32)
    ratios = bake_cone_step(hf, "dummer").values[0]
    assert _cone_holds_no_relief(hf, ratios, 1, rng) > 1e-3


def test_the_map_is_cached_and_does_not_depend_on_the_depth():
    hf = bundled("bricks_ambientcg", 32, depth=0.05)
    a = cone_step_map(hf, "relaxed")
    b = cone_step_map(hf.with_depth(0.2), "relaxed")  # a cache hit: the same stored map
    assert a.bake_seconds == b.bake_seconds
    np.testing.assert_array_equal(a.values, b.values)
    assert a.values.dtype == np.float32 and a.values.shape == (1, 32, 32)
    assert a.kind == "cone_step" and "map" not in a.params  # its own kind, apart from the direction bins' "cone"
    exact = fast(hf.heights, "repeat", "relaxed")
    assert (a.values[0] <= exact).all() and (a.values[0] >= np.nextafter(exact.astype(np.float32), 0)).all()


def test_clamp_maps_have_the_border_cells():
    hf = HeightField(np.random.default_rng(1).random((6, 9)), 0.1, addressing="clamp")
    assert bake_cone_step(hf, "conservative").values.shape == (1, 7, 10)
    assert bake_cone_step(hf, "conservative", 4).values.shape == (1, 2, 3)
    assert bake_cone_step(hf, "dummer").values.shape == (1, 6, 9)
