"""Hostile input at ray level: what every kernel and baker must survive or refuse.

Reproductions from the hostile-input report, below the scene reader: NaN and infinite fragments
given to ``resolve()``, views whose squared norm under- or overflows, depths at and past both ends
of the documented range, cache entries that pass their checksum but hold NaN, map files that lie
about their size, and bakes whose working domain a deep relief would blow up.  Where a kernel could
crash, the call runs in a subprocess, so that a segfault fails the test instead of ending pytest.
"""

import io
import json
import logging
import subprocess
import sys
import textwrap
import zipfile

import numpy as np
import pytest

import parallax
from parallax import HeightField, ParameterError
from parallax.bakers.cache import cache_path, cached_bake
from parallax.bakers.distance_map import DistanceMap
from parallax.bakers.euclidean import (bake_euclidean, box_distances, euclidean_params, map_grid,
                                       resolve_map_size, volume_bounds)
from parallax.bakers.refined import bake_refined
from parallax.heightfield import FLAT_RELIEF_TEXELS
from raster import limits
from raster.fragments import Fragments

METHODS = parallax.methods()
#: The methods whose kernels are Cython (the ones that index buffers without bounds checks).
KERNEL_METHODS = [m for m in ("offset", "layered", "donnelly", "refined", "exact") if m in METHODS]


def relief(addressing="repeat", depth=0.1, seed=3):
    return HeightField(np.random.default_rng(seed).random((24, 20)), depth, addressing)


def pillar(addressing="repeat", depth=1.5):
    """A floor with one 2 x 2 pillar: most of the volume is far from the solid."""
    h = np.zeros((24, 20))
    h[10:12, 8:10] = 1.0
    return HeightField(h, depth, addressing)


def grooves(addressing="repeat", depth=0.5):
    """Deep grooves 14 texels wide between walls 18 wide (``test_bakers``' case where the refined
    map gains over E under a narrow Omega)."""
    h = np.ones((64, 64))
    h[:, (np.arange(64) % 32) < 14] = 0.0
    return HeightField(h, depth, addressing)


#: Rounding: box distances taken over other patch sets differ in the last bits.
ULP = 1e-12


def fragments(uv, view):
    uv = np.asarray(uv, dtype=np.float32)
    n = len(uv)
    return Fragments(width=n, height=1, pixel=np.arange(n, dtype=np.int32), depth=np.full(n, 0.5, np.float32),
                     uv=uv.copy(), view=np.asarray(view, dtype=np.float32).copy())


GOOD_UV = [[0.3, 0.4], [0.7, 0.2], [0.5, 0.5]]
GOOD_VIEW = [[0.3, 0.1, -0.9], [-0.2, 0.4, -0.6], [0.0, 0.0, -1.0]]


# -- NaN and infinities are refused at both entry points ---------------------------------------------
@pytest.mark.parametrize("name", METHODS)
@pytest.mark.parametrize("field, bad", [("uv", np.nan), ("uv", np.inf), ("uv", -np.inf),
                                        ("view", np.nan), ("view", np.inf), ("view", -np.inf)])
def test_resolve_refuses_non_finite_fragments_for_every_method(name, field, bad):
    uv, view = np.array(GOOD_UV), np.array(GOOD_VIEW)
    (uv if field == "uv" else view)[1, 0] = bad
    fr = fragments(uv, view)
    before = fr.uv.copy()
    with pytest.raises(ValueError, match=rf"resolve: {field} holds NaN or infinite values .*fragment 1"):
        parallax.get(name).resolve(fr, relief())
    np.testing.assert_array_equal(fr.uv, before)  # nothing was written


@pytest.mark.parametrize("name", METHODS)
def test_trace_refuses_non_finite_rays_for_every_method(name):
    m = parallax.get(name)
    with pytest.raises(ValueError, match=r"trace: uv0 holds NaN or infinite values .*ray 2"):
        m.trace(relief(), [[0.1, 0.1], [0.2, 0.2], [np.inf, 0.5]], GOOD_VIEW)
    with pytest.raises(ValueError, match=r"trace: view holds NaN or infinite values .*ray 0"):
        m.trace(relief(), GOOD_UV, [[np.nan, 0, -1], [0, 0, -1], [0, 0, -1]])


def test_resolve_checks_only_the_selected_fragments():
    uv = np.array(GOOD_UV)
    uv[0] = np.inf  # not selected: not this object's
    fr = fragments(uv, GOOD_VIEW)
    w, hit = parallax.get("layered").resolve(fr, relief(), select=np.array([1, 2]))
    assert hit.all() and np.isfinite(fr.uv[1:]).all() and np.isinf(fr.uv[0, 0])


# -- views of any finite magnitude are directions ------------------------------------------------------
# Views whose largest component is exactly 1: the scaled path of unit_view divides by it exactly, so
# a view times a power of two (or the report's 1e-200 / 1e200 with components +-1) must give the
# unit view's answer bit for bit.
REFERENCE_VIEWS = np.array([[1.0, 0.0, -1.0], [0.5, 0.25, -1.0], [-1.0, 0.375, -0.75], [0.125, -1.0, -0.5]])


@pytest.mark.parametrize("name", METHODS)
@pytest.mark.parametrize("scale", [1e-200, 1e200, 2.0**-1000, 2.0**1000, 2.0**-1060])
def test_tiny_and_huge_views_hit_where_the_unit_view_does(name, scale):
    m = parallax.get(name)
    hf = relief()
    uv0 = np.tile([[0.31, 0.47]], (len(REFERENCE_VIEWS), 1))
    if scale in (1e-200, 1e200):
        views = REFERENCE_VIEWS[:1] * scale  # the report's [1e-200, 0, -1e-200]
        uv0 = uv0[:1]
    else:
        views = REFERENCE_VIEWS * scale
    ref = m.trace(hf, uv0, REFERENCE_VIEWS[: len(views)])
    got = m.trace(hf, uv0, views)
    assert ref.hit.all()  # descending rays over a relief with a floor: every method hits
    for f in ("hit", "uv", "w", "t", "iterations", "height_fetches", "map_fetches"):
        np.testing.assert_array_equal(getattr(got, f), getattr(ref, f), err_msg=f"{name}, scale {scale:g}: {f}")


def test_a_nearly_horizontal_view_stays_finite_in_every_kernel():
    """-V.z of 1e-320 (a subnormal): depth / (-V.z) would be infinite; the answers stay finite."""
    hf = relief()
    for name in KERNEL_METHODS:
        r = parallax.get(name).trace(hf, [[0.3, 0.4]], [[1.0, 0.0, -1e-320]])
        assert np.isfinite(r.uv).all() and np.isfinite(r.t).all() and np.isfinite(r.w).all(), name


def test_axes_of_any_finite_magnitude_are_accepted_with_their_direction():
    small = parallax.get("refined", omega="cone", axis=[1e-200, 0.0, -1e-200])
    big = parallax.get("refined", omega="cone", axis=[1e200, 0.0, -1e200])
    for m in (small, big):
        km = m.prepared(relief())
        np.testing.assert_allclose(km.axes[1], [2**-0.5, 0.0, -(2**-0.5)], rtol=1e-15)
    with pytest.raises(ParameterError, match="axis"):
        parallax.get("refined", omega="cone", axis=[0.0, 0.0, 0.0])


# -- depth: the range is documented, both ends work or are refused ----------------------------------
def test_depth_over_the_limit_is_refused_naming_it():
    for depth in (1e308, limits.MAX_DEPTH_UV_SCALE * 1.0001):
        with pytest.raises(ValueError, match=r"depth is .*over the limit MAX_DEPTH_UV_SCALE = 10000"):
            relief(depth=depth)
        with pytest.raises(ValueError, match="MAX_DEPTH_UV_SCALE"):
            relief().with_depth(depth)


@pytest.mark.parametrize("name", METHODS)
def test_the_deepest_accepted_relief_traces(name):
    hf = relief(depth=limits.MAX_DEPTH_UV_SCALE)
    r = parallax.get(name).trace(hf, GOOD_UV, GOOD_VIEW)
    assert np.isfinite(r.uv).all() and np.isfinite(r.t).all() and ((r.w >= 0) & (r.w <= 1)).all()


@pytest.mark.parametrize("name", METHODS)
@pytest.mark.parametrize("depth", [5e-324, 1e-310, 1e-200])
def test_a_flat_relief_gives_the_depth_zero_answer(name, depth):
    hf = relief(depth=depth)
    assert hf.flat
    m = parallax.get(name)
    flat = m.trace(hf, GOOD_UV, GOOD_VIEW)
    zero = m.trace(relief(depth=0.0), GOOD_UV, GOOD_VIEW)
    for f in ("hit", "uv", "w", "t", "iterations", "height_fetches", "map_fetches"):
        np.testing.assert_array_equal(getattr(flat, f), getattr(zero, f), err_msg=f)
    np.testing.assert_array_equal(flat.uv, GOOD_UV)
    fr = fragments(GOOD_UV, GOOD_VIEW)
    w, hit = m.resolve(fr, hf)
    assert hit.all() and (w == 1).all()
    np.testing.assert_array_equal(fr.uv, np.asarray(GOOD_UV, dtype=np.float32))


@pytest.mark.parametrize("name", METHODS)
def test_a_relief_just_above_flat_runs_its_kernel(name):
    hf = relief(depth=100 * FLAT_RELIEF_TEXELS / 24)  # 100 times the flat threshold, in texels
    assert not hf.flat
    r = parallax.get(name).trace(hf, GOOD_UV, GOOD_VIEW)
    assert r.hit.all() and (r.iterations > 0).all()
    np.testing.assert_allclose(r.uv, GOOD_UV, atol=1e-6)  # it barely moves


def test_a_flat_relief_has_no_distance_map():
    for bake in (lambda hf: bake_euclidean(hf, "auto"), lambda hf: bake_refined(hf, "auto", progress=False)):
        with pytest.raises(ValueError, match=r"needs a relief, and depth 4.94066e-324 is flat"):
            bake(relief(depth=5e-324))


# -- parameter caps name the limit -------------------------------------------------------------------
def test_layer_counts_are_capped_at_max_layers():
    assert parallax.get("layered", min_layers=limits.MAX_LAYERS, max_layers=limits.MAX_LAYERS)
    for key in ("min_layers", "max_layers"):
        with pytest.raises(ParameterError, match=rf"parameter '{key}' is 1000000, over the limit MAX_LAYERS = 1024"):
            parallax.get("layered", **{key: 1_000_000})


def test_refined_directions_are_capped_at_max_directions():
    assert parallax.get("refined", directions=limits.MAX_DIRECTIONS)
    with pytest.raises(ParameterError, match=rf"parameter 'directions' is {limits.MAX_DIRECTIONS + 1}, over the limit MAX_DIRECTIONS = {limits.MAX_DIRECTIONS}"):
        parallax.get("refined", directions=limits.MAX_DIRECTIONS + 1)
    with pytest.raises(ValueError, match="MAX_DIRECTIONS"):
        bake_refined(relief(), "auto", directions=limits.MAX_DIRECTIONS + 1, progress=False)


# -- map sizes -----------------------------------------------------------------------------------------
def test_explicit_map_sizes_over_the_voxel_limit_are_refused():
    with pytest.raises(ParameterError, match=r"map_size \[4096, 4096, 16\]'s voxel count is 268435456, over the "
                                             r"limit MAX_BAKE_VOXELS = 33554432"):
        parallax.get("donnelly", map_size=[4096, 4096, 16])
    with pytest.raises(ValueError, match="MAX_BAKE_VOXELS"):
        bake_euclidean(relief(), (8192, 8192, 1))
    assert parallax.get("donnelly", map_size=[1024, 1024, 32])  # exactly at the limit


def test_match_over_the_voxel_limit_is_refused():
    big = HeightField(np.zeros((1024, 1024)), 0.08)
    with pytest.raises(ValueError, match=r"map_size 'match' \[1024, 1024, 64\]'s voxel count .*MAX_BAKE_VOXELS"):
        resolve_map_size(big, "match")
    assert resolve_map_size(big.with_depth(0.02), "match") == (1024, 1024, 21)


def test_auto_coarsens_the_voxels_of_large_maps_to_fit():
    big = HeightField(np.zeros((4096, 4096), dtype=np.float32), 0.05)
    W, H, D = resolve_map_size(big, "auto")
    assert (W, H, D) == (820, 820, 41)  # five-texel voxels: four would give 1024 x 1024 x 52
    assert W * H * D <= limits.MAX_BAKE_VOXELS
    assert resolve_map_size(big.with_depth(4.0), "auto") == (683, 683, 64)
    # maps the policy fits already keep their size
    assert resolve_map_size(HeightField(np.zeros((1024, 1024)), 0.08), "auto") == (512, 512, 41)


# -- the cache and map files ---------------------------------------------------------------------------
class CountingBake:
    def __init__(self, hf, size):
        self.hf, self.size, self.calls = hf, size, 0

    def __call__(self):
        self.calls += 1
        return bake_euclidean(self.hf, self.size, "float32")


def _rewrite(path, mutate):
    """Rewrite a cache entry with ``mutate`` applied to its map, with a valid checksum."""
    dm = DistanceMap.load(path)
    dm.values = dm.values.copy()
    mutate(dm)
    path.write_bytes(dm.to_bytes())


@pytest.mark.parametrize("damage", ["nan", "inf", "negative", "shape", "storage", "scale"])
def test_a_cache_entry_with_a_valid_checksum_but_bad_data_is_rebuilt(tmp_path, monkeypatch, caplog, damage):
    monkeypatch.setenv("RASTER_CACHE_DIR", str(tmp_path))
    hf = relief()
    size = (10, 12, 5)
    params = euclidean_params(size, "float32", True)
    bake = CountingBake(hf, size)
    good = cached_bake(hf, "euclidean", params, bake)
    path = cache_path(hf.digest(), "euclidean", params)

    def mutate(dm):
        if damage == "nan":
            dm.values[2, 3, 4] = np.nan
        elif damage == "inf":
            dm.values[0, 0, 0] = np.inf
        elif damage == "negative":
            dm.values[1, 1, 1] = -0.5
        elif damage == "shape":
            dm.values = np.ascontiguousarray(dm.values[:, :, :-1])
        elif damage == "storage":
            dm.values = dm.values.astype(np.uint8)
        else:
            dm.scale = float("nan")

    _rewrite(path, mutate)
    with pytest.raises(ValueError, match="distance map"):
        DistanceMap.load(path)
    with caplog.at_level(logging.WARNING, logger="parallax.bakers.cache"):
        again = cached_bake(hf, "euclidean", params, bake)
    assert bake.calls == 2 and "rejected" in caplog.text
    np.testing.assert_array_equal(again.values, good.values)
    np.testing.assert_array_equal(DistanceMap.load(path).values, good.values)  # the entry is good again


def test_a_nan_cache_entry_does_not_reach_the_tracer(tmp_path, monkeypatch):
    monkeypatch.setenv("RASTER_CACHE_DIR", str(tmp_path))
    hf = relief()
    ref = parallax.get("donnelly", storage="float32").trace(hf, GOOD_UV, GOOD_VIEW)
    size = resolve_map_size(hf, "auto")
    path = cache_path(hf.digest(), "euclidean", euclidean_params(size, "float32", True))
    _rewrite(path, lambda dm: dm.values.__setitem__((slice(None),) * 3, np.nan))
    again = parallax.get("donnelly", storage="float32").trace(hf, GOOD_UV, GOOD_VIEW)  # a new method: no memory
    np.testing.assert_array_equal(again.uv, ref.uv)


def _npz(members: dict) -> bytes:
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w") as z:
        for name, data in members.items():
            z.writestr(name, data)
    return buf.getvalue()


def _npy_header(shape, dtype="|u1") -> bytes:
    header = repr({"descr": dtype, "fortran_order": False, "shape": tuple(shape)}).encode()
    header += b" " * (-(len(header) + 11) % 64) + b"\n"
    return b"\x93NUMPY\x01\x00" + len(header).to_bytes(2, "little") + header


def test_a_map_file_whose_header_claims_a_huge_array_is_refused_before_reading(tmp_path):
    meta = np.frombuffer(json.dumps({"format": 6}).encode(), dtype=np.uint8)
    buf = io.BytesIO()
    np.save(buf, meta)
    data = _npz({"values.npy": _npy_header((1 << 20, 1 << 20, 64)) + b"\0" * 64, "meta.npy": buf.getvalue()})
    with pytest.raises(ValueError, match=r"declares shape \(1048576, 1048576, 64\).*MAX_MAP_ARRAY_BYTES"):
        DistanceMap.from_bytes(data)


def test_a_map_file_over_the_file_limit_is_refused_unread(tmp_path, monkeypatch):
    path = tmp_path / "big.npz"
    path.write_bytes(bake_euclidean(relief(), (6, 6, 4)).to_bytes())
    monkeypatch.setattr(limits, "MAX_MAP_FILE_BYTES", 100)
    with pytest.raises(ValueError, match=r"file's size is \d+ bytes, over the limit MAX_MAP_FILE_BYTES = 100"):
        DistanceMap.load(path)


# -- bakes stay within the domain budget, and stay safe when they narrow --------------------------------
def test_box_distances_with_a_narrowed_patch_band_stay_lower_bounds(monkeypatch):
    hf = pillar(depth=2.0)
    grid = map_grid(hf, (10, 12, 6))
    full = box_distances(hf, grid, 1)
    monkeypatch.setattr(limits, "MAX_BAKE_PATCHES", 30 * 34)  # room for a band of a few patches only
    narrow = box_distances(hf, grid, 1)
    assert (narrow <= full + ULP).all() and (narrow < full - 1e-3).any()


@pytest.mark.parametrize("addressing", ["repeat", "clamp"])
def test_a_narrowed_edt_band_gives_lower_bounds(monkeypatch, addressing):
    hf = pillar(addressing, depth=1.5)
    grid = map_grid(hf, (10, 12, 6))
    full = volume_bounds(hf, grid, 0, safe=True)
    assert not full["band_capped"]
    monkeypatch.setattr(limits, "MAX_BAKE_DOMAIN_VOXELS", (6 + 2) * (12 + 6) * (10 + 6))  # a band of 3
    narrow = volume_bounds(hf, grid, 0, safe=True)
    assert narrow["band_capped"]
    for key in ("E_lb", "F_lb"):
        assert (narrow[key] <= full[key]).all()
    assert (narrow["E_lb"] < full["E_lb"] - 1e-3).any()
    textbook = volume_bounds(hf, grid, 0, safe=False)
    monkeypatch.undo()
    full_textbook = volume_bounds(hf, grid, 0, safe=False)
    assert (textbook["E_centres"] <= full_textbook["E_centres"]).all()
    np.testing.assert_array_equal(textbook["solid_centres"], full_textbook["solid_centres"])


@pytest.mark.parametrize("addressing, mode", [("repeat", "wrapped"), ("clamp", "euclidean")])
def test_a_refined_bake_too_deep_for_its_band_stays_safe(monkeypatch, addressing, mode):
    """A refined map past the domain budget: ``repeat`` sweeps the lines on the torus, ``clamp``
    keeps the Euclidean map.  Either way no value exceeds the full bake's (which is safe)."""
    hf = grooves(addressing)
    size = (64, 64, 32)
    full = bake_refined(hf, size, "float32", True, 64, 15.0, progress=False)
    assert "sweep" not in full.extra
    # under the band the lines need (9 columns and 34 of EDT context), over the tile's with one
    monkeypatch.setattr(limits, "MAX_BAKE_DOMAIN_VOXELS", 200_000)
    deep = bake_refined(hf, size, "float32", True, 64, 15.0, progress=False)
    assert deep.extra["sweep"] == mode
    e = bake_euclidean(hf, size, "float32").values
    assert (deep.values >= e).all()  # R >= E, voxel by voxel
    if mode == "euclidean":
        np.testing.assert_array_equal(deep.values, e)
    else:
        assert (full.values > e).any()
        # The surface repeats, so the lines on the torus meet what the padded lines met: the same map.
        np.testing.assert_array_equal(deep.values, full.values)


def test_deep_bakes_of_the_bench_map_stay_within_the_domain_budget():
    """The 1024^2 bench map at depth 10: the working domain the refined bake would need runs to
    billions of voxels; the modes keep it within MAX_BAKE_DOMAIN_VOXELS (measured, not baked)."""
    from parallax.bakers.euclidean import domain_voxels, edt_pad
    from parallax.bakers.refined import sweep_mode

    hf = HeightField(np.zeros((1024, 1024), dtype=np.float32), 10.0)
    grid = map_grid(hf, "auto")
    pad = int(np.ceil(10.0 * np.tan(np.radians(70.0)) * grid.W))
    assert domain_voxels(grid, pad + edt_pad(grid)) > 1000 * limits.MAX_BAKE_DOMAIN_VOXELS
    assert sweep_mode(grid, pad, "repeat") == "wrapped"
    assert sweep_mode(grid, pad, "clamp") == "euclidean"
    assert domain_voxels(grid, 1) <= limits.MAX_BAKE_DOMAIN_VOXELS  # the torus sweep's domain fits


# -- the kernels themselves: unchecked values never index outside a buffer ----------------------------
KERNEL_SCRIPT = textwrap.dedent(f"""
    KERNEL_METHODS = {KERNEL_METHODS!r}
    import numpy as np, parallax
    from parallax import HeightField
    from parallax.method import RayBuffers
    from raster.texture import Texture
    bad = [np.nan, np.inf, -np.inf, 1e300, -1e300, 3e38]
    n = len(bad) ** 2
    uv = np.array([[a, b] for a in bad for b in bad])
    views = np.array([[a, 0.3, -0.5] for a in bad] + [[0.3, 0.2, a] for a in bad] + [[0, 0, -1e-320]] * 2)
    h = np.random.default_rng(0).random((16, 12))
    for addressing in ("repeat", "clamp"):
        for depth in (0.1, 1e4):
            hf = HeightField(h, depth, addressing)
            for name in KERNEL_METHODS:
                m = parallax.get(name)
                for dtype in (np.float64, np.float32):
                    u = np.ascontiguousarray(np.repeat(uv, len(views), axis=0), dtype=dtype)
                    v = np.ascontiguousarray(np.tile(views, (len(uv), 1)), dtype=dtype)
                    rays = RayBuffers.allocate(u, v)
                    m.run(m.prepared(hf), hf, rays, 2)  # no check in the way: the kernel's own clamps
                    good = np.isfinite(u).all(axis=1) & np.isfinite(v).all(axis=1) & (np.abs(u) < 1e30).all(axis=1)
                    assert np.isfinite(rays.uv[good]).all() or dtype == np.float32, (name, addressing, depth)
        tex = Texture(np.random.default_rng(1).random((8, 8, 3)), addressing=addressing)
        for f in ("nearest", "bilinear", "trilinear"):
            d = np.full_like(uv, 1e-3)
            out = tex.sample(uv, f, duv_dx=d, duv_dy=d)
            assert out.shape == (len(uv), 3)
            assert np.isfinite(out[np.isfinite(uv).all(axis=1)]).all(), f  # NaN in, NaN out: but no crash
    print("survived")
""")


def test_kernels_survive_nan_inf_and_huge_values_unchecked():
    """Every kernel (and the texture sampler), called below the checks with NaN, infinities and
    values near the float range, in both addressings: no crash, and finite outputs wherever the
    inputs were finite.  In a subprocess: a segfault must fail the test, not end pytest."""
    proc = subprocess.run([sys.executable, "-c", KERNEL_SCRIPT], capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert "survived" in proc.stdout
