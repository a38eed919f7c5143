"""``donnelly`` and ``refined``: parameters, the shared kernel's contract, and accuracy against ``exact``."""

from __future__ import annotations

import numpy as np
import pytest

import parallax
from parallax import HeightField, ParameterError, RayBuffers

from _distance_helpers import bundled, random_rays, overshoot


@pytest.fixture(autouse=True)
def _cache(tmp_path, monkeypatch):
    monkeypatch.setenv("RASTER_CACHE_DIR", str(tmp_path))


def height_above(hf, result):
    """The answer's height above the surface, texels (the adaptive stopping rule's measure)."""
    return (result.w - hf.sample(result.uv)) * hf.depth * hf.texel_scale


# -- parameters ------------------------------------------------------------------------------
@pytest.mark.parametrize("name", ["donnelly", "refined"])
def test_parameters(name):
    m = parallax.get(name)
    p = m.params
    assert (p.map_size, p.iterations, p.finish, p.stop, p.storage, p.safe) == ("auto", 16, 32, "fixed", "uint8", True)
    assert parallax.get(name, map_size=[32, 16, 8]).params.map_size == (32, 16, 8)  # a TOML list
    assert parallax.get(name, map_size="match").params.map_size == "match"
    for bad in ([32, 16], [32, 16, 0], [32, 16, 8.5], "big", 7, [True, 2, 2], [2**10, 2**10, 2**9]):
        with pytest.raises(ParameterError, match="map_size"):
            parallax.get(name, map_size=bad)
    for key, bad in (("stop", "early"), ("tolerance", 0.0), ("iterations", 0), ("finish", -1), ("storage", "float16"), ("safe", 1)):
        with pytest.raises(ParameterError, match=key):
            parallax.get(name, **{key: bad})
    with pytest.raises(ParameterError, match="unknown parameter"):
        parallax.get(name, iteration=3)
    assert name in repr(m)


def test_refined_parameters():
    p = parallax.get("refined").params
    assert (p.omega, p.bin_angle, p.max_bins, p.axis, p.directions, p.max_angle) == ("auto", 10.0, 32, (0.0, 0.0, -1.0), 64, 70.0)
    assert parallax.get("refined", axis=[1, 0, -1]).params.axis == (1.0, 0.0, -1.0)
    for key, bad in (("directions", 0), ("max_angle", 89.5), ("max_angle", -1.0), ("omega", "sphere"),
                     ("bin_angle", 0.0), ("bin_angle", 50.0), ("max_bins", 0), ("axis", [0, 0, 1]),
                     ("axis", [0, 0]), ("axis", "down"), ("axis", [0, float("nan"), -1])):
        with pytest.raises(ParameterError, match=key):
            parallax.get("refined", **{key: bad})
    with pytest.raises(ParameterError, match="hemisphere"):
        parallax.get("refined", safe=False)  # the textbook construction is the paper's map only
    with pytest.raises(ParameterError, match="directions"):
        parallax.get("donnelly", directions=64)


# -- accuracy at equal tolerance ---------------------------------------------------------------
@pytest.mark.parametrize("hmap", ["terrain_himalaya", "bricks_ambientcg"])
@pytest.mark.parametrize("omega", ["auto", "hemisphere"])
def test_refined_needs_no_more_iterations_on_average_and_both_land_within_tolerance(hmap, omega):
    """Random sweep, map-independent stop at a quarter texel: refined (bins, or the paper's map)
    takes no more iterations than donnelly on average, and no more on >= 90 % of rays (the maps are
    read nearest, a value that is piecewise constant along the ray, so a ray further along can meet a
    smaller value: the per-ray order of exact, 1-Lipschitz maps does not carry over); every answer is
    within the tolerance above the surface, never beyond the exact first hit (by more than half a
    texel), and where exact's hit is (to a texel) on most rays."""
    hf = bundled(hmap, 48, depth=0.1)
    uv0, view = random_rays(4000, 70.0, seed=2)
    kw = dict(stop="adaptive", iterations=2000, tolerance=0.25)
    d = parallax.get("donnelly", **kw).trace(hf, uv0, view)
    r = parallax.get("refined", omega=omega, **kw).trace(hf, uv0, view)
    ex = parallax.get("exact").trace(hf, uv0, view)
    assert r.iterations.mean() <= d.iterations.mean() * 1.005
    assert np.mean(r.iterations <= d.iterations) >= 0.9
    ts = hf.texel_scale
    for res in (d, r):
        assert res.hit.all() and (res.iterations < 2000).all()
        assert np.all(height_above(hf, res) <= 0.25 + 1e-6)
        assert not overshoot(res, ex, hf).any()
        err = np.linalg.norm((res.point() - ex.point()) * [ts, ts, ts * hf.depth], axis=1)
        assert np.mean(err <= 1.0) >= 0.9


# -- the kernel's contract ------------------------------------------------------------------------
@pytest.mark.parametrize("name", ["donnelly", "refined"])
def test_fixed_mode_counts_its_steps_and_records_its_path(name):
    """Without a finish: at most ``iterations`` map reads, a read of 0 ending them early (the ray
    would not move again: a longer budget gives the same answer), no height fetch.  With one: the
    finish steps are the height fetches, at most ``finish``, each with its map read.  The recorded
    path (the scalar loop) gives the vectorised loop's answers, starts at the entry point, only
    descends and ends on the answer."""
    hf = bundled("rock_ambientcg", 32)
    uv0, view = random_rays(300, 75.0, seed=3)
    m = parallax.get(name, map_size="match", iterations=7, finish=0)
    res = m.trace(hf, uv0, view, record=True)
    assert (res.iterations == res.map_fetches).all() and (res.height_fetches == 0).all()
    assert res.map_fetches.max() == 7 and res.map_fetches.min() >= 1
    longer = parallax.get(name, map_size="match", iterations=40, finish=0).trace(hf, uv0, view)
    stalled = res.map_fetches < 7
    assert stalled.any()
    np.testing.assert_array_equal(longer.t[stalled], res.t[stalled])
    plain = m.trace(hf, uv0, view)  # the vectorised tile loop; recording takes the scalar one
    np.testing.assert_allclose(plain.t, res.t, rtol=1e-12, atol=1e-15)
    for i, p in enumerate(res.path):
        assert p.shape == (res.map_fetches[i] + 1, 3)  # each map read and the answer
        np.testing.assert_allclose(p[0], [uv0[i, 0], uv0[i, 1], 1.0])
        np.testing.assert_allclose(p[-1], [res.uv[i, 0], res.uv[i, 1], res.w[i]])
        assert np.all(np.diff(p[:, 2]) <= 1e-12)  # the ray only descends
    f = parallax.get(name, map_size="match", iterations=7, finish=5)
    fin = f.trace(hf, uv0, view, record=True)
    np.testing.assert_allclose(f.trace(hf, uv0, view).t, fin.t, rtol=1e-12, atol=1e-15)
    assert (fin.height_fetches <= 5).all() and (fin.height_fetches >= 1).all()
    # a finish step reads the map, a height cell and the cell's block maximum (a map fetch)
    np.testing.assert_array_equal(fin.map_fetches, res.map_fetches + 2 * fin.height_fetches)
    np.testing.assert_array_equal(fin.iterations, res.map_fetches + fin.height_fetches)
    assert np.all(fin.t >= res.t - 1e-12)  # the finish only goes on from where the map left the ray
    for p, r in zip(fin.path, fin.point()):
        np.testing.assert_allclose(p[-1], r)
        assert np.all(np.diff(p[:, 2]) <= 1e-12)
    ad = parallax.get(name, map_size="match", iterations=40, stop="adaptive")
    res = ad.trace(hf, uv0, view, record=True)
    assert (res.height_fetches == res.iterations).all() and (res.map_fetches == 2 * res.iterations).all()
    assert all(len(p) in (k, k + 1) for p, k in zip(res.path, res.iterations))


@pytest.mark.parametrize("storage", ["float32", "uint8"])
def test_a_map_step_goes_to_the_box_exit_then_the_value_read(storage):
    """Hand-worked: a flat floor (one raised texel in the far corner, so the relief is not flat),
    a ray straight down through the tile's centre.  The top voxel's box, ``w`` in ``[3/4, 1]`` of a
    4-layer map, is ``3/4 depth`` above the floor; the first map step goes to the box's bottom
    (``depth / 4``) and then that value: ``t = depth`` (less the value's rounding down, and the
    tracer's single-precision margin, ``2^-20`` texture units at ``t = 0``), the floor, in one step.
    Stepping by the value alone would stop at ``3/4 depth``."""
    h = np.zeros((64, 64), dtype=np.float32)
    h[0, 0] = 1.0
    hf = HeightField(h, 0.05, addressing="clamp")
    m = parallax.get("donnelly", map_size=[64, 64, 4], storage=storage, iterations=1, finish=0)
    values = m.euclidean_map(hf).distances()
    top = float(values[3, 32, 32])
    assert top == pytest.approx(0.75 * 0.05, rel=1e-6 if storage == "float32" else 0.02) and top <= 0.75 * 0.05
    res = m.trace(hf, np.array([[0.5 + 1e-3, 0.5 + 1e-3]]), np.array([[0.0, 0.0, -1.0]]))
    assert res.map_fetches[0] == 1
    expected = 0.25 * 0.05 + top - 2.0 ** -20
    assert res.t[0] == pytest.approx(expected, rel=1e-6)  # single precision
    assert res.t[0] <= 0.05 and res.w[0] == pytest.approx(1.0 - expected / 0.05, abs=1e-5)


@pytest.mark.parametrize("name", ["donnelly", "refined"])
@pytest.mark.parametrize("stop", ["fixed", "adaptive"])
def test_identical_results_for_any_thread_count(name, stop):
    hf = bundled("roof_tiles_polyhaven", 32)
    uv0, view = random_rays(2000, 80.0, seed=4)
    m = parallax.get(name, map_size="match", stop=stop, iterations=64)
    a = m.trace(hf, uv0, view, num_threads=1)
    b = m.trace(hf, uv0, view, num_threads=2)
    for f in ("uv", "w", "t", "hit", "iterations", "height_fetches", "map_fetches"):
        np.testing.assert_array_equal(getattr(a, f), getattr(b, f))


@pytest.mark.parametrize("storage", ["float32", "uint8"])
def test_float32_rays_agree_with_float64_rays(storage):
    """``resolve`` hands the kernel float32 rays; the kernel computes in double either way."""
    hf = bundled("panel_bevy", 32)
    uv0, view = random_rays(1000, 60.0, seed=5)
    m = parallax.get("refined", map_size="match", stop="adaptive", iterations=200, storage=storage)
    ref = m.trace(hf, uv0, view)
    rays = RayBuffers.allocate(uv0.astype(np.float32), view.astype(np.float32))
    m.run(m.prepared(hf), hf, rays, 2)
    assert rays.uv.dtype == np.float32
    close = np.abs(rays.t - ref.t) < 1e-3
    assert close.mean() > 0.99


@pytest.mark.parametrize("name", ["donnelly", "refined"])
def test_the_finish_is_as_precise_far_from_the_first_tile(name):
    """The finish computes in single precision in coordinates local to where it began: rays entering
    a repeating map 3000 tiles away (uv ~ 3000, where a float's spacing is 2.4e-4, a quarter texel
    of this 1024-texel map) land where the same rays in the first tile land, to 1e-4 texel, and as
    close to the surface (the finish's stop: at most ``tolerance`` above it), with the same work;
    absolute coordinates in float would scatter them by a quarter texel."""
    hf = bundled("bricks_ambientcg", 1024, depth=0.05)
    uv0, view = random_rays(3000, 75.0, seed=11)
    m = parallax.get(name, map_size=[128, 128, 16], stop="adaptive", iterations=200)
    near = m.trace(hf, uv0, view)
    far = m.trace(hf, uv0 + 3000.0, view)
    moved = np.abs((far.uv - 3000.0) - near.uv).max() * hf.texel_scale
    assert moved < 1e-4
    assert np.all(height_above(hf, far) <= 0.25 + 1e-4)
    # the same work: a step count may differ by one or two where rounding, 1e-13 apart in the start
    # points, puts a box step's landing in the neighbouring voxel
    assert abs(far.height_fetches.mean() - near.height_fetches.mean()) < 0.02 * near.height_fetches.mean()


def test_a_map_too_wide_for_the_single_precision_finish_is_refused():
    """Past 2^22 texels a side the finish's local coordinates would no longer be exact: a clear error."""
    h = np.zeros((1, (1 << 22) + 1), dtype=np.float32)
    h[0, 0] = 1.0
    hf = HeightField(h, 0.05)
    with pytest.raises(ValueError, match="at most 4194304 a side"):
        parallax.get("donnelly", map_size=[8, 1, 4]).trace(hf, np.array([[0.5, 0.5]]), np.array([[0.3, 0.0, -1.0]]))


def test_rays_outside_omega_trace_the_euclidean_map():
    """With Omega = 30 degrees, rays at 40-80 degrees give exactly donnelly's answers."""
    hf = bundled("bricks_godot", 32)
    uv0, view = random_rays(1000, 80.0, seed=6, min_angle_deg=40.0)
    kw = dict(map_size="match", stop="adaptive", iterations=300)
    d = parallax.get("donnelly", **kw).trace(hf, uv0, view)
    r = parallax.get("refined", omega="hemisphere", max_angle=30.0, directions=16, **kw).trace(hf, uv0, view)
    np.testing.assert_array_equal(r.t, d.t)
    np.testing.assert_array_equal(r.iterations, d.iterations)
    # likewise rays outside a bin: a cone of 5 degrees around the normal
    r = parallax.get("refined", omega="cone", bin_angle=5.0, **kw).trace(hf, uv0, view)
    np.testing.assert_array_equal(r.t, d.t)
    np.testing.assert_array_equal(r.iterations, d.iterations)


@pytest.mark.parametrize("name", ["donnelly", "refined"])
def test_rays_that_do_not_descend(name):
    h = np.full((8, 8), 0.5)
    h[2, 3] = 1.0
    hf = HeightField(h, 0.1)
    uv0 = np.array([[3.5 / 8, 2.5 / 8], [0.1, 0.9], [0.3, 0.3]])
    view = np.array([[0.3, 0.0, 0.2], [0.0, 0.0, 1.0], [0.0, 0.0, 0.0]])
    res = parallax.get(name, map_size=(8, 8, 4)).trace(hf, uv0, view)
    np.testing.assert_array_equal(res.hit, [True, False, False])
    np.testing.assert_array_equal(res.t, 0.0)
    np.testing.assert_array_equal(res.uv, uv0)


def test_depth_zero_is_plain_texture_mapping():
    hf = bundled("rock_ambientcg", 16).with_depth(0.0)
    uv0, view = random_rays(50, 60.0)
    res = parallax.get("refined").trace(hf, uv0, view)  # no bake, no kernel
    np.testing.assert_array_equal(res.uv, uv0)
    assert (res.iterations == 0).all() and (res.map_fetches == 0).all()


def test_clamp_addressing_is_safe_outside_the_tile():
    """Grazing rays entering near the edges leave the tile; the clamped surface is traced there."""
    hf = bundled("terrain_jacksboro", 32, depth=0.15, addressing="clamp")
    uv0, view = random_rays(3000, 80.0, seed=9)
    ex = parallax.get("exact").trace(hf, uv0, view)
    for name in ("donnelly", "refined"):
        res = parallax.get(name, map_size="match", stop="adaptive", iterations=2000).trace(hf, uv0, view)
        outside = (np.abs(res.uv - 0.5) > 0.5).any(axis=1)
        assert outside.sum() > 50
        assert not overshoot(res, ex, hf).any()
        assert np.all(height_above(hf, res) <= 0.25 + 1e-6)
        fixed = parallax.get(name, map_size="match", iterations=24).trace(hf, uv0, view)
        assert not overshoot(fixed, ex, hf).any()


def test_refined_takes_fewer_iterations_in_deep_grooves():
    """The paper's case: deep grooves, views within 15 degrees of the normal.  The paper's own map
    (hemisphere up to 15 degrees) saves a little (its margins eat most of the gain); bins of
    +-10 degrees chosen for the rays save a sixth of the iterations (2.26 against 2.71; before the
    finish's block step, 2.50 against 3.52: the block step takes Donnelly's rays down to the flat
    floors as fast as the bins'); neither ever overshoots."""
    h = np.ones((64, 64))
    h[:, (np.arange(64) % 32) < 14] = 0.0
    hf = HeightField(h, 0.5)
    uv0, view = random_rays(5000, 15.0, seed=1)
    ex = parallax.get("exact").trace(hf, uv0, view)
    kw = dict(map_size=(64, 64, 32), stop="adaptive", iterations=4000)
    d = parallax.get("donnelly", **kw).trace(hf, uv0, view)
    paper = parallax.get("refined", omega="hemisphere", directions=128, max_angle=15.0, **kw).trace(hf, uv0, view)
    bins = parallax.get("refined", omega="auto", bin_angle=10.0, **kw).trace(hf, uv0, view)
    assert paper.iterations.mean() < d.iterations.mean()
    assert bins.iterations.mean() < 0.9 * d.iterations.mean()
    for r in (d, paper, bins):
        assert not overshoot(r, ex, hf).any()


@pytest.mark.parametrize("storage", ["float32", "uint8"])
@pytest.mark.parametrize("addressing", ["repeat", "clamp"])
def test_every_read_of_a_map_decodes_it_alike(storage, addressing):
    """The vectorised map steps, the scalar ones (recording, clamp) and the finish read the same
    distances, for the textbook map's trilinear reads as for the safe map's nearest ones, in either
    storage (uint8 holds q and means q^2): recorded and plain traces agree, and so do the safe
    fixed-mode answers of the two storages to a quantisation step."""
    hf = bundled("rock_ambientcg", 32, addressing=addressing)
    uv0, view = random_rays(500, 70.0, seed=11)
    for safe in (True, False):
        for kw in (dict(finish=0), dict(finish=8), dict(stop="adaptive", iterations=64)):
            m = parallax.get("donnelly", map_size="match", storage=storage, safe=safe, **kw)
            plain, rec = m.trace(hf, uv0, view), m.trace(hf, uv0, view, record=True)
            np.testing.assert_allclose(plain.t, rec.t, rtol=1e-12, atol=1e-15)
            np.testing.assert_array_equal(plain.iterations, rec.iterations)
    f = parallax.get("donnelly", map_size="match", storage="float32", safe=False, finish=0).trace(hf, uv0, view, record=True)
    b = parallax.get("donnelly", map_size="match", storage="uint8", safe=False, finish=0).trace(hf, uv0, view, record=True)
    assert np.median(np.abs(f.t - b.t)) * hf.texel_scale < 0.5  # the same map, in two storages


# -- the finish's block step -------------------------------------------------------------------
@pytest.mark.parametrize("repeat", [True, False])
@pytest.mark.parametrize("shape", [(7, 9), (8, 8), (5, 13), (1, 4)])
@pytest.mark.parametrize("shift", [0, 1, 2])
def test_block_maxima_are_the_largest_corner_of_each_block(repeat, shape, shift):
    """Each block's value is the largest texel at a corner of one of its cells, counted by hand: cells
    ``[i, i + 1]`` from 0, ``W`` a row with repeat (the last wraps to texel 0), ``W - 1`` with clamp."""
    from parallax.heightfield import block_maxima

    h = np.random.default_rng(sum(shape) + shift).random(shape).astype(np.float32)
    H, W = shape
    side = 1 << shift
    cells_x, cells_y = (W, H) if repeat else (W - 1, H - 1)
    bm = block_maxima(h, repeat, shift)
    assert bm.shape == (max(1, -(-cells_y // side)), max(1, -(-cells_x // side))) and bm.dtype == np.float32
    for by in range(bm.shape[0]):
        for bx in range(bm.shape[1]):
            xs = [x % W for x in range(bx * side, min(bx * side + side, max(cells_x, 0)) + 1)]
            ys = [y % H for y in range(by * side, min(by * side + side, max(cells_y, 0)) + 1)]
            assert bm[by, bx] == h[np.ix_(ys, xs)].max()


@pytest.mark.parametrize("addressing", ["repeat", "clamp"])
def test_block_step_takes_rays_down_to_a_flat_floor(addressing):
    """Over a flat floor every voxel touching it reads 0, and without the block step the finish
    crosses that band a height cell at a time; with it a ray goes down to the block's maximum at
    once.  Same answers (each within the tolerance of the floor, none beyond the exact hit), fewer
    steps.  The block step is switched off by block maxima above every ray (2.0)."""
    h = np.full((32, 32), 0.26)  # just above a layer's bottom: the band is a whole layer (2.3 texels) deep
    h[3, 5] = 1.0  # one spike: a relief, and a block whose maximum stops the step
    hf = HeightField(h, 0.3, addressing=addressing)
    uv0, view = random_rays(4000, 75.0, seed=5, min_angle_deg=40.0)
    ex = parallax.get("exact").trace(hf, uv0, view)
    m = parallax.get("donnelly", map_size=(8, 8, 4), stop="adaptive", iterations=200)
    prepared = m.prepare(hf)
    found = {}
    for label, block in (("with", prepared.block_max.copy()), ("without", np.full_like(prepared.block_max, 2.0))):
        prepared.block_max = block
        rays = RayBuffers.allocate(uv0, view)
        m.run(prepared, hf, rays, 1)
        found[label] = rays
    for rays in found.values():
        t, uv, w = rays.t, rays.uv, rays.w
        assert np.all((t - ex.t) * hf.texel_scale <= 0.5)
        assert np.all((w - hf.sample(uv)) * hf.depth * hf.texel_scale <= 0.25 + 1e-6)
    with_steps, without_steps = found["with"].iterations.mean(), found["without"].iterations.mean()
    # measured 5.79 against 7.25 (repeat) and 7.03 against 7.73 (clamp: rays that leave the tile take
    # no block step there)
    assert with_steps < (0.85 if addressing == "repeat" else 0.95) * without_steps, (with_steps, without_steps)


def test_block_maxima_of_the_wrong_shape_are_refused():
    from parallax.methods._distance_trace import distance_trace

    hf = bundled("rock_ambientcg", 16)
    m = parallax.get("donnelly", map_size=(8, 8, 4))
    km = m.prepare(hf)
    assert km.block_max.shape == (8, 8)  # 16 cells a side (repeat), blocks of 2
    uv0, view = random_rays(10)
    with pytest.raises(ValueError, match=r"block_max must be \(8, 8\) for blocks of 2 cells, got \(8, 7\)"):
        distance_trace(RayBuffers.allocate(uv0, view), hf, maps=km.values, scales=km.scales, axes=km.axes,
                       cos_half=km.cos_half, trilinear=km.trilinear, block_max=km.block_max[:, :7].copy(),
                       block_shift=1, iterations=4, finish=4, adaptive=False, tolerance=0.25, num_threads=1)


def test_bin_choices_and_stacks_are_kept_across_passes(monkeypatch):
    """A frame may trace its material several times (the camera's rays, then each light's), each
    batch with its own bins.  Tracing three such batches over and over chooses each batch's bins
    once and stacks each set of maps once (with room for two stacks, the camera's was rebuilt every
    frame); the answers are those of a fresh method."""
    from parallax.methods import refined as refined_module

    hf = bundled("rock_ambientcg", 32)
    m = parallax.get("refined", map_size=(16, 16, 8))
    prepared = m.prepare(hf)
    batches = [random_rays(3000, 60.0, seed=1, min_angle_deg=40.0)]
    batches += [(uv0, np.tile(view[:1], (len(view), 1))) for uv0, view in
                (random_rays(2000, 70.0, seed=s, min_angle_deg=50.0) for s in (2, 3))]  # two lights
    calls = {"choose": 0, "stack": 0}
    choose, stack = refined_module.choose_bins, refined_module.kernel_maps

    def counting_choose(*a, **k):
        calls["choose"] += 1
        return choose(*a, **k)

    def counting_stack(*a, **k):
        calls["stack"] += 1
        return stack(*a, **k)

    monkeypatch.setattr(refined_module, "choose_bins", counting_choose)
    monkeypatch.setattr(refined_module, "kernel_maps", counting_stack)
    answers = []
    for frame in range(3):
        for uv0, view in batches:
            rays = RayBuffers.allocate(uv0, view)
            m.run(prepared, hf, rays, 1)
            answers.append(rays.t.copy())
    assert len(set(prepared["choices"].values())) == 3  # three different sets of bins
    assert calls == {"choose": 3, "stack": 3}
    for k, (uv0, view) in enumerate(batches):
        fresh = parallax.get("refined", map_size=(16, 16, 8)).trace(hf, uv0, view, num_threads=1)
        for frame in range(3):
            np.testing.assert_allclose(answers[3 * frame + k], fresh.t, rtol=1e-6, atol=1e-7)
