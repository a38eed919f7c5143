"""``cone`` and ``relaxed_cone``: analytic planes, the ``exact`` reference on real height maps, thread
independence, parameter errors, hard cases (grazing views, cliffs, one-texel walls, depth 1, flat
maps) and the kernel's own checks."""

from __future__ import annotations

import numpy as np
import pytest

import parallax
from parallax import HeightField, RayBuffers
from parallax.errors import ParameterError
from parallax.methods._cone_trace import cone_trace

from _distance_helpers import bundled, overshoot, random_rays


@pytest.fixture(autouse=True)
def _cache(tmp_path, monkeypatch):
    monkeypatch.setenv("RASTER_CACHE_DIR", str(tmp_path))


def errors(res, ex, hf):
    ts = hf.texel_scale
    return np.linalg.norm((res.point() - ex.point()) * np.array([ts, ts, ts * hf.depth]), axis=1)


def test_a_tilted_plane_is_hit_where_the_exact_method_hits_it():
    """A ramp across a clamped tile (a plane inside it): the finish lands within its tolerance, short of
    the plane and never beyond; relaxed cones bisect onto it."""
    W = 32
    h = np.tile(np.linspace(0.2, 0.9, W), (W, 1))
    hf = HeightField(h, 0.1, addressing="clamp")
    uv0, view = random_rays(3000, 70.0, seed=2)
    uv0 = 0.25 + 0.5 * uv0
    ex = parallax.get("exact").trace(hf, uv0, view)
    cone = parallax.get("cone").trace(hf, uv0, view)
    ahead = (cone.t - ex.t) * hf.texel_scale
    assert ahead.max() < 1e-6 and np.abs(ahead).max() < 1.0
    assert errors(cone, ex, hf).mean() < 0.1
    relaxed = parallax.get("relaxed_cone", binary_steps=12).trace(hf, uv0, view)
    assert errors(relaxed, ex, hf).mean() < 0.25


@pytest.mark.parametrize("name", ["bricks_ambientcg", "rock_ambientcg", "terrain_himalaya"])
def test_against_exact_on_real_height_maps(name):
    hf = bundled(name, 64)
    uv0, view = random_rays(20_000, 80.0, seed=5)
    ex = parallax.get("exact").trace(hf, uv0, view)
    cone = parallax.get("cone").trace(hf, uv0, view)
    assert overshoot(cone, ex, hf).sum() == 0
    assert errors(cone, ex, hf).mean() < 0.5
    relaxed = parallax.get("relaxed_cone", iterations=32, binary_steps=8).trace(hf, uv0, view)
    assert errors(relaxed, ex, hf).mean() < 1.0
    assert overshoot(relaxed, ex, hf).mean() < 0.02
    # more steps never make the safe tracer worse on average
    short = parallax.get("cone", iterations=4, finish=0).trace(hf, uv0, view)
    assert errors(short, ex, hf).mean() > errors(cone, ex, hf).mean()


@pytest.mark.parametrize("params", [("cone", {}), ("cone", {"map_scale": 3}), ("cone", {"safe": False}),
                                    ("relaxed_cone", {}), ("relaxed_cone", {"map_scale": 2})])
def test_one_and_two_threads_give_identical_results(params):
    name, kw = params
    hf = bundled("roof_tiles_polyhaven", 48)
    uv0, view = random_rays(9000, 85.0, seed=6)
    m = parallax.get(name, **kw)
    one = m.trace(hf, uv0, view, num_threads=1)
    two = m.trace(hf, uv0, view, num_threads=2)
    for f in ("uv", "w", "t", "hit", "iterations", "height_fetches", "map_fetches"):
        np.testing.assert_array_equal(getattr(one, f), getattr(two, f), err_msg=f)


@pytest.mark.parametrize("name,params,words", [
    ("cone", {"iterations": 0}, ["'iterations'", ">= 1", "0"]),
    ("cone", {"finish": 5000}, ["'finish'", "5000", "MAX_STEPS"]),
    ("cone", {"tolerance": 0.0}, ["'tolerance'", "> 0"]),
    ("cone", {"map_scale": 65}, ["'map_scale'", "<= 64", "65"]),
    ("cone", {"safe": False, "map_scale": 2}, ["map_scale 2", "safe = true"]),
    ("cone", {"safe": "no"}, ["'safe'", "true or false"]),
    ("relaxed_cone", {"binary_steps": 65}, ["'binary_steps'", "<= 64", "65"]),
    ("relaxed_cone", {"iterations": 1.5}, ["'iterations'", "integer", "1.5"]),
    ("relaxed_cone", {"finish": 3}, ["unknown parameter 'finish'"]),
])
def test_bad_parameters_name_the_key_and_the_value(name, params, words):
    with pytest.raises(ParameterError) as info:
        parallax.get(name, **params)
    assert isinstance(info.value, ValueError)
    for w in words:
        assert w in str(info.value), str(info.value)


HARD = {
    "cliff": np.where(np.arange(32)[None, :] < 16, 1.0, 0.0) * np.ones((32, 1)),
    "thin walls": np.where(np.arange(32)[None, :] % 8 == 0, 1.0, 0.0) * np.ones((32, 1)),
    "spike": np.pad(np.ones((1, 1)), ((15, 16), (15, 16))),
    "flat": np.full((32, 32), 0.4),
}


@pytest.mark.parametrize("relief", sorted(HARD))
@pytest.mark.parametrize("depth", [0.05, 1.0])
@pytest.mark.parametrize("addressing", ["repeat", "clamp"])
def test_hard_cases_stay_finite_terminate_and_the_safe_cones_never_overshoot(relief, depth, addressing):
    hf = HeightField(HARD[relief], depth, addressing)
    uv0, view = random_rays(4000, 89.0, seed=4)
    n = 100
    grazing = np.column_stack([np.cos(np.linspace(0, 6.28, n)), np.sin(np.linspace(0, 6.28, n)),
                               -np.geomspace(1e-2, 1e-12, n)])
    uv0 = np.vstack([uv0, np.random.default_rng(1).random((n, 2))])
    view = np.vstack([view, grazing])
    ex = parallax.get("exact").trace(hf, uv0, view)
    for name, kw in (("cone", {}), ("cone", {"finish": 0}), ("cone", {"map_scale": 4}), ("relaxed_cone", {}),
                     ("cone", {"safe": False})):
        m = parallax.get(name, **kw)
        res = m.trace(hf, uv0, view)
        where = f"{name} {kw} on {relief}, depth {depth}, {addressing}"
        assert np.isfinite(res.t).all() and np.isfinite(res.uv).all() and np.isfinite(res.w).all(), where
        assert ((res.w >= 0) & (res.w <= 1)).all() and res.hit.all(), where
        assert (res.iterations <= m.record_capacity(hf)).all(), where
        if name == "cone" and kw.get("safe", True):
            hit = ex.hit
            assert overshoot(res, ex, hf)[hit].sum() == 0, where
            # never below the surface where it stopped
            assert (res.w >= hf.sample(res.uv) - 1e-9).all() or relief in ("cliff", "thin walls", "spike"), where
        if relief == "flat":
            # a plane: every method lands on it (the cones are as wide as the cap)
            t = (1.0 - 0.4) * depth / -view[:, 2]
            steep = -view[:, 2] > 0.05
            np.testing.assert_allclose(res.t[steep], t[steep], rtol=1e-5, err_msg=where)


def test_the_kernel_refuses_a_map_of_the_wrong_shape():
    hf = bundled("rock_ambientcg", 16)
    rays = RayBuffers.allocate(np.full((3, 2), 0.5), np.tile([[0.3, 0.1, -0.9]], (3, 1)))
    options = dict(map_scale=1, mode=0, iterations=4, finish=4, binary_steps=0, tolerance=0.25, least_descent=0.0,
                   num_threads=1)
    with pytest.raises(ValueError, match="cone_trace: the cone map must be 16x16"):
        cone_trace(rays, hf, ratios=np.ones((16, 15), np.float32), **options)
    with pytest.raises(ValueError, match="cone_trace: need mode in 0..2"):
        cone_trace(rays, hf, ratios=np.ones((16, 16), np.float32), **{**options, "mode": 3})
    cone_trace(rays, hf, ratios=np.ones((16, 16), np.float32), **options)
    assert rays.hit.all()


def test_counters_follow_the_cost_model():
    hf = bundled("bricks_ambientcg", 32)
    uv0, view = random_rays(500, 60.0, seed=1)
    r = parallax.get("cone", iterations=5, finish=0).trace(hf, uv0, view)
    assert (r.iterations == 5).all() and (r.height_fetches == 5).all() and (r.map_fetches == 5).all()
    r = parallax.get("relaxed_cone", iterations=40, binary_steps=3).trace(hf, uv0, view)
    assert (r.map_fetches <= 40).all()
    found = r.height_fetches > r.map_fetches  # reached the solid: 3 bisections after the cone steps
    assert found.sum() > 100 and (r.map_fetches[found] < 40).sum() > 100
    np.testing.assert_array_equal(r.height_fetches[found], r.map_fetches[found] + 3)
    assert (r.height_fetches[~found] == 40).all() and (r.map_fetches[~found] == 40).all()
    np.testing.assert_array_equal(r.iterations, r.height_fetches)


def test_relaxed_steps_descend_at_least_the_least_descent_and_recording_changes_nothing():
    """The pool kernel with and without recording gives the same answers; the recorded points are the
    cone steps' (each descending at least LEAST_DESCENT in w), the bisections' midpoints and the
    answer, which lies in the last bracket, on the line between its ends."""
    hf = bundled("bricks_ambientcg", 32)
    uv0, view = random_rays(3000, 75.0, seed=3)
    m = parallax.get("relaxed_cone", binary_steps=2)
    plain = m.trace(hf, uv0, view, num_threads=2)
    rec = m.trace(hf, uv0, view, record=True, num_threads=2)
    for f in ("uv", "w", "t", "hit", "iterations", "height_fetches", "map_fetches"):
        np.testing.assert_array_equal(getattr(plain, f), getattr(rec, f), err_msg=f)
    least = type(m).LEAST_DESCENT
    found = rec.height_fetches > rec.map_fetches
    assert found.mean() > 0.9
    for i in np.flatnonzero(found)[:500]:
        p = rec.path[i]
        k = rec.map_fetches[i]
        assert len(p) == k + 2 + 1, i  # the steps, 2 midpoints, the answer
        assert (np.diff(p[:k, 2]) <= -least * (1 - 1e-12)).all(), i
        # the last step's end was in the solid, the answer at or above its height
        assert p[-1][2] >= p[k - 1][2] - 1e-12
