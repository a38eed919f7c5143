"""What every registered method must do (iterates ``parallax.methods()``, so new methods join).

Expected values are closed forms of the ray model in ``docs/conventions.md``; the one documented
exception is ``offset`` (an estimate, not a hit), whose own closed form is asserted instead.
"""

import numpy as np
import pytest

import parallax
from parallax import HeightField
from raster import Counters, Fragments

METHODS = parallax.methods()

#: Bake-size knobs, by parameter name: methods that bake a map (distance-map methods) get one at the
#: height map's own resolution and few directions, so each bake of the small maps below takes well
#: under a second.  Tracing parameters stay at their defaults.
SMALL_BAKE = {"map_size": "match", "directions": 16}

#: Methods that by design stop short of a flat surface, with how far (texels) and why.  Any other
#: method must hit a flat surface exactly (to 1/100 texel).
STOPS_SHORT = {
    # The safe map is shrunk by one voxel diagonal (trilinear reads never overstate a distance) and
    # 16 fixed steps end above the surface: at map_size = "match" a voxel is a texel wide.
    "donnelly": 2.0,
    "refined": 2.0,
}


def make(name):
    """The method ``name`` with default tracing parameters and small bakes (see SMALL_BAKE)."""
    valid = parallax.method_class(name).parameter_names()
    return parallax.get(name, **{k: v for k, v in SMALL_BAKE.items() if k in valid})


def unit_rows(v):
    v = np.asarray(v, dtype=np.float64)
    return v / np.linalg.norm(v, axis=1, keepdims=True)


def flat_views():
    # Views up to ~45 degrees from the normal: every method converges there (distance-stepping
    # methods contract by (1 - cos) per step on a plane).
    return unit_rows([[0.0, 0.0, -1.0], [0.3, 0.1, -0.9], [-0.4, 0.5, -0.8], [0.6, -0.2, -0.75]])


@pytest.fixture(scope="module")
def rough():
    rng = np.random.default_rng(7)
    return HeightField(rng.random((16, 16)) * 0.9 + 0.05, 0.1)


def test_builtins_are_registered():
    assert {"offset", "layered", "exact"} <= set(METHODS)


# -- flat surfaces: the exact hit (offset: its closed form) ---------------------------------------
@pytest.mark.parametrize("name", METHODS)
@pytest.mark.parametrize("height", [0.0, 0.625])
def test_flat_surface(name, height):
    depth = 0.08
    size = 16
    hf = HeightField(np.full((size, size), height), depth)
    views = flat_views()
    uv0 = np.array([[0.21, 0.34], [0.5, 0.5], [0.93, 0.07], [0.6, 0.8]])
    r = make(name).trace(hf, uv0, views)
    assert r.hit.all()
    if name == "offset":
        # limit = true: t = (1 - h) * depth, no division by -V.z; w is the height read.
        t = np.full(len(uv0), (1.0 - height) * depth)
        np.testing.assert_allclose(r.t, t, atol=1e-12)
        np.testing.assert_allclose(r.uv, uv0 + views[:, :2] * t[:, None], atol=1e-12)
        np.testing.assert_allclose(r.w, height, atol=1e-7)
        return
    t_exact = (1.0 - height) * depth / -views[:, 2]
    # The answer is a point of the ray ...
    np.testing.assert_allclose(r.uv, uv0 + views[:, :2] * r.t[:, None], atol=1e-9)
    np.testing.assert_allclose(r.w, 1.0 + views[:, 2] * r.t / depth, atol=1e-9)
    # ... never past the plane, and at the exact hit (or as short of it as documented).
    texels = (t_exact - r.t) * size  # along the ray, in texels
    assert texels.min() > -0.01
    assert texels.max() <= STOPS_SHORT.get(name, 0.01)


@pytest.mark.parametrize("name", METHODS)
def test_depth_zero_is_the_identity(name, rough):
    hf = rough.with_depth(0.0)
    uv0 = np.array([[0.1, 0.2], [5.5, -3.25]])
    r = make(name).trace(hf, uv0, unit_rows([[0.3, 0.2, -0.5], [0.0, 0.0, -1.0]]))
    np.testing.assert_array_equal(r.uv, uv0)
    assert r.hit.all() and (r.t == 0).all() and (r.w == 1).all()
    assert (r.fetches == 0).all() and (r.iterations == 0).all()


# -- hard cases: finite, terminating, and the shared conventions -----------------------------------
HARD_VIEWS = np.array(
    [
        [0.7, 0.3, -1e-9],   # grazing
        [0.7, 0.3, 0.0],     # horizontal
        [0.2, -0.1, 0.5],    # going up
        [0.0, 0.0, 0.0],     # no direction at all
        [3.0, -4.0, -12.0],  # unnormalised
        [0.0, 0.0, -1e-7],   # tiny and straight down
        [1e-9, 0.0, -1e-9],  # tiny, 45 degrees
    ]
)
HARD_UV = np.array([[0.3, 0.6], [1e4 + 0.3, -2e4 + 0.6], [-7.25, 3.5]])


def hard_maps():
    rng = np.random.default_rng(11)
    yield "zeros", np.zeros((8, 8))
    yield "ones", np.ones((8, 8))
    yield "1x1", np.array([[0.4]])
    yield "1xN", rng.random((1, 9))
    yield "Nx1", rng.random((7, 1))
    yield "random", rng.random((12, 10))


def hard_fields():
    for label, heights in hard_maps():
        for addressing in ("repeat", "clamp"):
            yield label, HeightField(heights, 0.05, addressing)
    _, heights = list(hard_maps())[-1]
    for depth in (1e-6, 1.0):  # a sliver and the deepest relief the conventions allow
        yield f"random, depth {depth}", HeightField(heights, depth)


@pytest.mark.parametrize("name", METHODS)
def test_hard_cases_stay_finite(name):
    method = make(name)
    for label, hf in hard_fields():
        uv0 = np.repeat(HARD_UV, len(HARD_VIEWS), axis=0)
        view = np.tile(HARD_VIEWS, (len(HARD_UV), 1))
        r = method.trace(hf, uv0, view)
        where = f"{name} on {label} ({hf.addressing})"
        for field in ("uv", "w", "t"):
            assert np.isfinite(getattr(r, field)).all(), f"{where}: non-finite {field}"
        assert (r.iterations >= 0).all() and (r.fetches >= 0).all(), where
        assert ((r.w >= 0) & (r.w <= 1)).all(), f"{where}: w outside [0, 1]"
        # A ray that does not descend hits at t = 0 iff h(uv0) = 1, else it misses.
        flat = view[:, 2] >= 0
        h0 = hf.sample(uv0)
        np.testing.assert_array_equal(r.hit[flat], h0[flat] >= 1.0, err_msg=where)
        np.testing.assert_array_equal(r.uv[flat], uv0[flat], err_msg=where)
        assert (r.t[flat] == 0).all() and (r.w[flat] == 1).all(), where
        # Misses follow the convention too.
        miss = ~r.hit
        np.testing.assert_array_equal(r.uv[miss], uv0[miss], err_msg=where)
        assert (r.t[miss] == 0).all() and (r.w[miss] == 1).all(), where
        if label == "ones":
            # The entry point is solid: t = 0 for every ray (offset's shift is (1 - 1) = 0 too).
            assert r.hit.all() and np.allclose(r.t, 0.0), where


# -- float32 fragments (resolve) against float64 rays (trace) --------------------------------------
def make_fragments(uv0, view, width=64):
    n = len(uv0)
    height = (n + width - 1) // width
    return Fragments(
        width=width,
        height=height,
        pixel=np.arange(n, dtype=np.int32),
        depth=np.full(n, 0.5, dtype=np.float32),
        uv=np.asarray(uv0, dtype=np.float32).copy(),
        view=np.asarray(view, dtype=np.float32).copy(),
    )


def random_rays(n, seed, max_tilt=1.2):
    rng = np.random.default_rng(seed)
    uv0 = rng.random((n, 2))
    phi = rng.uniform(0, 2 * np.pi, n)
    tilt = rng.uniform(0, max_tilt, n)
    view = np.column_stack([np.sin(tilt) * np.cos(phi), np.sin(tilt) * np.sin(phi), -np.cos(tilt)])
    return uv0, view


@pytest.mark.parametrize("name", METHODS)
def test_float32_fragments_match_float64_rays(name):
    rng = np.random.default_rng(5)
    from scipy.ndimage import gaussian_filter

    heights = gaussian_filter(rng.random((24, 24)), 2.0, mode="wrap")
    heights = (heights - heights.min()) / (heights.max() - heights.min())
    hf = HeightField(heights, 0.1)
    uv0, view = random_rays(2000, 1)
    uv0 = uv0.astype(np.float32).astype(np.float64)  # the same rays in both precisions
    view = view.astype(np.float32).astype(np.float64)
    method = make(name)
    ref = method.trace(hf, uv0, view)
    frags = make_fragments(uv0, view)
    counters = Counters(frags.width, frags.height)
    w, hit = method.resolve(frags, hf, counters=counters)
    assert frags.uv.dtype == np.float32 and w.dtype == np.float32
    np.testing.assert_array_equal(hit, ref.hit)
    texels = np.abs(frags.uv - ref.uv).max(axis=1) * 24
    # float32 rounding may flip a near-tie comparison for a few rays; the rest agree closely.
    assert np.median(texels) < 1e-3
    assert np.mean(texels < 0.01) > 0.98
    flat = counters.array("parallax/iterations").reshape(-1)[: len(uv0)]
    assert flat.sum() > 0
    assert counters.array("parallax/height_fetches").reshape(-1)[: len(uv0)].sum() + (
        counters.array("parallax/map_fetches").reshape(-1)[: len(uv0)].sum()
    ) > 0


# -- record mode, thread counts ------------------------------------------------------------------
@pytest.mark.parametrize("name", METHODS)
def test_record_is_consistent_with_the_results(name, rough):
    method = make(name)
    uv0, view = random_rays(300, 2)
    plain = method.trace(rough, uv0, view)
    rec = method.trace(rough, uv0, view, record=True)
    for field in ("uv", "w", "t", "hit", "iterations", "height_fetches", "map_fetches"):
        np.testing.assert_array_equal(getattr(rec, field), getattr(plain, field), err_msg=field)
    capacity = method.record_capacity(rough)
    assert len(rec.path) == len(uv0)
    for i, p in enumerate(rec.path):
        assert 1 <= len(p) <= capacity
        assert np.isfinite(p).all()
        if rec.hit[i] and len(p) < capacity:
            np.testing.assert_allclose(p[-1], [*rec.uv[i], rec.w[i]], atol=1e-12, err_msg=f"ray {i}")


@pytest.mark.parametrize("name", METHODS)
def test_results_do_not_depend_on_the_thread_count(name, rough):
    method = make(name)
    uv0, view = random_rays(5000, 3)
    one = method.trace(rough, uv0, view, num_threads=1)
    two = method.trace(rough, uv0, view, num_threads=2)
    for field in ("uv", "w", "t", "hit", "iterations", "height_fetches", "map_fetches"):
        np.testing.assert_array_equal(getattr(one, field), getattr(two, field), err_msg=field)
