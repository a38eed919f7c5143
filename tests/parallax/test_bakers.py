"""Distance-map bakers: the Euclidean map E, the paper's refined map R, the direction-binned maps,
storage, and the on-disk cache.

Expected values are computed here independently: brute-force distances over explicit point sets, a
brute-force minimum over the height map's prisms, and per-point, per-direction marches along the
bilinear surface (the definition of R and of a bin's free distance), all in NumPy.
"""

from __future__ import annotations

import logging
import math

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st
from scipy.spatial import cKDTree

from parallax import HeightField
from parallax.bakers.cache import cache_path, cached_bake
from parallax.bakers.distance_map import DistanceMap, quantise
from parallax.bakers import cone as cone_module
from parallax.bakers import euclidean
from parallax.bakers.cone import bake_cone, choose_bins, direction_bounds, lattice_axis, patch_max_table
from parallax.bakers.euclidean import (bake_euclidean, box_distances, euclidean_params, half_patch_maxima, map_grid,
                                       resolve_map_size)
from parallax.bakers.refined import bake_refined, direction_samples

from raster import limits

from _distance_helpers import bundled, nearest, random_rays, trilinear


def tiny_field(addressing="repeat", seed=3, W=6, H=5, depth=0.4):
    rng = np.random.default_rng(seed)
    return HeightField(rng.random((H, W)), depth, addressing)


def centres(W, H, D, i_range=None, j_range=None, k_range=None):
    i = np.arange(W) if i_range is None else i_range
    j = np.arange(H) if j_range is None else j_range
    k = np.arange(D) if k_range is None else k_range
    K, J, I = np.meshgrid(k, j, i, indexing="ij")
    return np.stack([(I + 0.5) / W, (J + 0.5) / H, (K + 0.5) / D], axis=-1)


def physical(uvw, depth):
    p = np.array(uvw, dtype=np.float64, copy=True)
    p[..., 2] *= depth
    return p


def surface_samples(hf, per_texel=8, reach=1.0):
    """Dense points of the bilinear surface graph over ``[-reach, 1 + reach]^2`` (addressing applied),
    and the sampling error bound ``eps`` (no surface point is farther than ``eps`` from a sample)."""
    H, W = hf.shape
    nu = int(round((1 + 2 * reach) * W * per_texel)) + 1
    nv = int(round((1 + 2 * reach) * H * per_texel)) + 1
    u = np.linspace(-reach, 1 + reach, nu)
    v = np.linspace(-reach, 1 + reach, nv)
    U, V = np.meshgrid(u, v)
    h = hf.sample(np.stack([U, V], axis=-1))
    pts = np.column_stack([U.ravel(), V.ravel(), h.ravel() * hf.depth])
    heights = hf.heights.astype(np.float64)
    slope = hf.depth * (np.abs(np.diff(heights, axis=1)).max(initial=0) * W + np.abs(np.diff(heights, axis=0)).max(initial=0) * H)
    if hf.addressing == "repeat":
        slope = max(slope, hf.depth * (np.abs(heights[:, 0] - heights[:, -1]).max() * W + np.abs(heights[0] - heights[-1]).max() * H))
    s = max(u[1] - u[0], v[1] - v[0])
    eps = s * math.sqrt(2) / 2 * math.sqrt(1 + slope**2)
    return pts, eps


def true_distance(hf, uvw, pts):
    """Distance from points (N, 3) in (u, v, w) to the solid; 0 inside."""
    d, _ = cKDTree(pts).query(physical(uvw, hf.depth))
    inside = uvw[:, 2] <= hf.sample(uvw[:, :2])
    return np.where(inside, 0.0, d)


# -- E ---------------------------------------------------------------------------------------------
@pytest.mark.parametrize("addressing", ["repeat", "clamp"])
def test_textbook_E_is_the_EDT_between_centres(addressing):
    """safe=False: Donnelly's map = brute-force distance from each centre to the nearest solid centre
    (centres of the tile and, for repeat, its periodic images; for clamp, the clamped surface beyond)."""
    hf = tiny_field(addressing)
    W, H, D = 6, 5, 4
    dm = bake_euclidean(hf, (W, H, D), storage="float32", safe=False)
    c = centres(W, H, D).reshape(-1, 3)
    # candidate solid centres over three tiles each way, plus the floor layer below w = 0
    ext = centres(W, H, D, np.arange(-W, 2 * W), np.arange(-H, 2 * H), np.arange(-1, D)).reshape(-1, 3)
    solid = (ext[:, 2] <= hf.sample(ext[:, :2])) | (ext[:, 2] < 0)
    cand = physical(ext[solid], hf.depth)
    d, _ = cKDTree(cand).query(physical(c, hf.depth))
    np.testing.assert_allclose(dm.distances().reshape(-1), d, rtol=1e-6, atol=1e-7)


def prism_box_distances(hf, W, H, D, halves=True):
    """Brute force of the safe E's construction: per voxel box, the minimum over every half-patch
    (a quarter of a patch, the square between four texel centres) of a wide band of tiles of the
    distance from the box to its prism (half-patch x (-inf, hmax]), hmax the largest value of the
    bilinear surface at the half-patch's corners, evaluated here from the four texels."""
    Hh, Wh = hf.shape
    h = hf.heights.astype(np.float64)
    ii, jj = np.arange(-2 * Wh, 3 * Wh), np.arange(-2 * Hh, 3 * Hh)

    def idx(a, n):
        return a % n if hf.addressing == "repeat" else np.clip(a, 0, n - 1)

    c00, c10 = h[np.ix_(idx(jj, Hh), idx(ii, Wh))], h[np.ix_(idx(jj, Hh), idx(ii + 1, Wh))]
    c01, c11 = h[np.ix_(idx(jj + 1, Hh), idx(ii, Wh))], h[np.ix_(idx(jj + 1, Hh), idx(ii + 1, Wh))]

    def surface(x, y):
        return c00 * (1 - x) * (1 - y) + c10 * x * (1 - y) + c01 * (1 - x) * y + c11 * x * y

    out = np.full((D, H, W), np.inf)
    side = 0.5 if halves else 1.0  # with halves=False, whole patches under their highest texel
    corners = (0.0, 0.5) if halves else (0.0,)
    for qy in corners:
        for qx in corners:
            hmax = np.maximum.reduce([surface(qx + dx, qy + dy) for dx in (0.0, side) for dy in (0.0, side)])
            lu, lv = (ii + 0.5 + qx) / Wh, (jj + 0.5 + qy) / Hh
            for k in range(D):
                gz = np.maximum(0.0, k / D * hf.depth - hmax * hf.depth) ** 2
                for j in range(H):
                    gv = np.maximum(0, np.maximum(lv - (j + 1) / H, j / H - (lv + side / Hh))) ** 2
                    for i in range(W):
                        gu = np.maximum(0, np.maximum(lu - (i + 1) / W, i / W - (lu + side / Wh))) ** 2
                        out[k, j, i] = min(out[k, j, i], math.sqrt((gu[None, :] + gv[:, None] + gz).min()))
    return out


@pytest.mark.parametrize("addressing", ["repeat", "clamp"])
def test_a_band_over_the_patch_budget_takes_whole_patches(addressing, monkeypatch):
    """When four half-patches a patch would exceed the budget, the box distances are those of whole
    patches under their highest texels (brute force), never more than the half-patches' (which bound
    the solid more tightly), and safe by the same argument."""
    hf = tiny_field(addressing)
    grid = map_grid(hf, (6, 5, 4))
    halves = box_distances(hf, grid, num_threads=1)
    pu, pv = euclidean.patch_band(hf)
    H, W = hf.shape
    monkeypatch.setattr(limits, "MAX_BAKE_PATCHES", 3 * (W + 2 * pu + 1) * (H + 2 * pv + 1))
    assert euclidean.patch_band(hf) == (pu, pv)  # the band itself still fits
    whole = box_distances(hf, grid, num_threads=1)
    np.testing.assert_allclose(whole, prism_box_distances(hf, 6, 5, 4, halves=False), rtol=1e-9, atol=1e-9)
    assert np.all(whole <= halves + 1e-12)


@pytest.mark.parametrize("addressing", ["repeat", "clamp"])
@pytest.mark.parametrize("map_size", [(6, 5, 4), (4, 7, 3), (9, 9, 5)])
def test_safe_E_is_the_exact_box_distance_to_the_prisms(addressing, map_size):
    """The lower-envelope transform gives exactly the brute-force minimum over the prisms."""
    hf = tiny_field(addressing)
    got = box_distances(hf, map_grid(hf, map_size), num_threads=1)
    np.testing.assert_allclose(got, prism_box_distances(hf, *map_size), rtol=1e-9, atol=1e-9)


@pytest.mark.parametrize("addressing", ["repeat", "clamp"])
@pytest.mark.parametrize("storage", ["float32", "uint8"])
def test_safe_E_read_nearest_never_overstates_and_is_tight(addressing, storage):
    """Anywhere (random points, and for clamp beyond the tile, where the read clamps), the voxel
    that holds a point stores at most the point's true distance to the continuous bilinear solid;
    and within a voxel diagonal of it (the box's own extent) where the surface is near."""
    hf = tiny_field(addressing)
    map_size = (6, 5, 4)
    dm = bake_euclidean(hf, map_size, storage=storage)
    assert dm.extra["read"] == "nearest"
    pts, eps = surface_samples(hf)
    rng = np.random.default_rng(0)
    X = rng.random((6000, 3))
    if addressing == "clamp":
        X = np.vstack([X, rng.uniform(-0.3, 1.3, (2000, 3)) * [1, 1, 0] + rng.random((2000, 1)) * [0, 0, 1]])
    brute = true_distance(hf, X, pts)  # >= true distance, by at most eps
    read = nearest(dm, X, addressing == "repeat")
    # brute is within eps above the true distance, and a tight map may come that close: the
    # exact construction is checked by test_safe_E_is_the_exact_box_distance_to_the_prisms; this checks
    # the reads against the real surface
    assert np.all(read <= brute + 1e-12), (read - brute).max()
    diag = 2 * map_grid(hf, map_size).half_diag
    patch = math.hypot(1 / hf.shape[1], 1 / hf.shape[0])
    inside = (np.abs(X[:, :2] - 0.5) <= 0.5).all(axis=1)
    slack = brute[inside] - read[inside]
    quantum = 2 * math.sqrt(hf.depth * dm.scale * 255**2) / 255 if storage == "uint8" else 0.0
    assert np.all(slack <= diag + patch + hf.depth + quantum)  # never more than the relief allows
    assert np.median(slack) <= diag + quantum  # and typically within the box's own size


def test_E_wraps_for_repeat_and_not_for_clamp():
    """A single tall spike in column 0: the voxel column at the far edge (u near 1) is one voxel away
    from it through the tile edge with repeat; with clamp the spike is a whole tile away."""
    h = np.zeros((8, 8))
    h[:, 0] = 1.0
    for addressing, near in (("repeat", True), ("clamp", False)):
        hf = HeightField(h, 0.5, addressing)
        dm = bake_euclidean(hf, (8, 8, 4), storage="float32", safe=False)
        d_edge = dm.distances()[-1, :, -1]  # top layer, last column
        box = bake_euclidean(hf, (8, 8, 4), storage="float32").distances()[-1, :, -1]
        if near:
            np.testing.assert_allclose(d_edge, 1.0 / 8, rtol=1e-6)
            # the box of the last column touches the patch that rises to the spike across the edge
            np.testing.assert_allclose(box, 0.0, atol=1e-7)
        else:
            assert np.all(d_edge > 3.0 / 8)  # the floor below, not the spike across the edge
            assert np.all(box > 0.3)


def test_the_resolution_policy():
    """"auto": two-texel voxels beyond 256 texels a side, one below; layers as tall as a voxel is
    wide, between 4 and 64."""
    big = HeightField(np.zeros((1024, 1024)), 0.08)
    assert resolve_map_size(big, "auto") == (512, 512, 41)  # 0.08 * 512 = 40.96
    with pytest.raises(ValueError, match="MAX_BAKE_VOXELS"):  # 1024 x 1024 x 64 is over 2^25 voxels
        resolve_map_size(big, "match")
    half = HeightField(np.zeros((512, 512)), 0.08)
    assert resolve_map_size(half, "match") == (512, 512, 41)  # one voxel per texel, 0.08 * 512 layers
    small = HeightField(np.zeros((48, 64)), 0.1)
    assert resolve_map_size(small, "auto") == (64, 48, 7)  # 0.1 * 64 = 6.4
    assert resolve_map_size(small.with_depth(0.001), "auto")[2] == 4
    assert resolve_map_size(HeightField(np.zeros((348, 348)), 0.1), "auto") == (174, 174, 18)


# -- storage -----------------------------------------------------------------------------------------
@settings(max_examples=60, deadline=None)
@given(st.lists(st.floats(0, 0.5, allow_nan=False), min_size=1, max_size=50), st.floats(0.01, 1.0))
def test_quantisation_never_overstates(dist, value_range):
    """float32 rounds toward zero; uint8 stores q = floor(255 sqrt(d / range)) meaning q^2 scale:
    never above d, and below it by at most one step of the square-root code."""
    d = np.asarray(dist)
    for storage in ("float32", "uint8"):
        values, scale = quantise(d, storage, value_range)
        stored = values.astype(np.float64)
        stored = (stored * stored if storage == "uint8" else stored) * scale
        assert np.all(stored <= d)
        if storage == "uint8":
            x = np.minimum(d, value_range)
            assert np.all(stored >= x - (2 * np.sqrt(x * value_range) / 255 + scale) * (1 + 1e-9))


def test_uint8_maps_are_below_float32_maps_by_at_most_one_step():
    hf = bundled("rock_ambientcg", 32)
    for bake in (lambda s: bake_euclidean(hf, (32, 32, 8), s), lambda s: bake_refined(hf, (32, 32, 8), s, directions=32, progress=False)):
        f, b = bake("float32"), bake("uint8")
        assert b.nbytes * 4 == f.nbytes
        df, db = f.distances(), b.distances()
        value_range = b.scale * 255**2
        x = np.minimum(df, value_range)
        assert np.all(db <= df)
        assert np.all(db >= x - (2 * np.sqrt(x * value_range) / 255 + b.scale) * 1.0001)


# -- R -----------------------------------------------------------------------------------------------
def direction_vectors(q):
    v = np.column_stack([q, -np.ones(len(q))])
    return v / np.linalg.norm(v, axis=1, keepdims=True)


def march(hf, P, d, steps=400):
    """Per point ``P`` (N, 3) (u, v, w) and physical unit direction ``d`` (N, 3) (z = physical height):
    ``(reached, t)``: the segment from w = 1 down to P is free, and the distance to the first hit
    (fine march + bisection)."""
    z = P[:, 2] * hf.depth
    s_top = (hf.depth - z) / -d[:, 2]
    frac = np.linspace(0, 1, steps)[None, :]

    def solid_at(s):  # s: (N, k) along-ray distances from P
        u = P[:, 0:1] + s * d[:, 0:1]
        v = P[:, 1:2] + s * d[:, 1:2]
        zz = z[:, None] + s * d[:, 2:3]
        return zz <= hf.sample(np.stack([u, v], axis=-1)) * hf.depth

    up = solid_at(-(frac * s_top[:, None]))
    reached = ~up.any(axis=1)
    s_bottom = z / -d[:, 2] + 1e-9
    s = frac * s_bottom[:, None]
    down = solid_at(s)
    first = np.argmax(down, axis=1)
    lo = s[np.arange(len(P)), np.maximum(first - 1, 0)]
    hi = s[np.arange(len(P)), first]
    for _ in range(30):
        mid = 0.5 * (lo + hi)
        inside = solid_at(mid[:, None])[:, 0]
        hi = np.where(inside, mid, hi)
        lo = np.where(inside, lo, mid)
    return reached, np.where(first == 0, 0.0, hi)


def test_R_is_at_least_E_and_identical_for_any_thread_count():
    hf = bundled("bricks_ambientcg", 32, depth=0.1)
    e = bake_euclidean(hf, (32, 32, 16), "float32")
    r1 = bake_refined(hf, (32, 32, 16), "float32", directions=64, num_threads=1, progress=False)
    r2 = bake_refined(hf, (32, 32, 16), "float32", directions=64, num_threads=2, progress=False)
    np.testing.assert_array_equal(r1.values, r2.values)
    assert np.all(r1.distances() >= e.distances())
    u1 = bake_refined(hf, (32, 32, 16), directions=64, num_threads=1, safe=False, progress=False)
    u2 = bake_refined(hf, (32, 32, 16), directions=64, num_threads=2, safe=False, progress=False)
    np.testing.assert_array_equal(u1.values, u2.values)


def test_R_equals_E_over_a_flat_patch():
    """Over a flat floor the straight-down ray (a direction sample) reaches every point: R = E."""
    hf = HeightField(np.full((16, 16), 0.3), 0.2)
    for safe in (True, False):
        e = bake_euclidean(hf, (16, 16, 8), "float32", safe=safe).distances()
        r = bake_refined(hf, (16, 16, 8), "float32", safe=safe, directions=32, progress=False).distances()
        free = e > 0
        np.testing.assert_allclose(r[free], e[free], rtol=1e-6)


def test_R_against_the_definition_by_brute_force():
    """Per voxel and per sampled direction: march up (reached?) and down (distance to the hit).
    Safe R is at most the definition's minimum everywhere; the textbook R follows it closely."""
    hf = tiny_field("repeat", seed=5, W=8, H=8, depth=0.3)
    W, H, D, n = 8, 8, 6, 24
    safe = bake_refined(hf, (W, H, D), "float32", directions=n, max_angle=50, progress=False).distances().reshape(-1)
    text = bake_refined(hf, (W, H, D), "float32", directions=n, max_angle=50, safe=False, progress=False).distances().reshape(-1)
    q, _ = direction_samples(n, 50)
    P = centres(W, H, D).reshape(-1, 3)
    R = np.full(len(P), np.inf)
    for d in direction_vectors(q):
        reached, t = march(hf, P, np.repeat(d[None], len(P), axis=0))
        R = np.where(reached, np.minimum(R, t), R)
    ok = np.isfinite(R)
    assert ok.mean() > 0.3
    assert np.all(safe[ok] <= R[ok] + 1e-9)
    # the textbook map works on centres only: close to the definition, but not conservative
    voxel = math.sqrt((1 / W) ** 2 + (1 / H) ** 2 + (hf.depth / D) ** 2)
    both = ok & (text < 0.99 * 0.3 * math.sqrt(1 + math.tan(math.radians(50)) ** 2))
    assert np.median(np.abs(text[both] - R[both])) < voxel


def test_R_read_anywhere_never_exceeds_the_hit_distance_of_a_ray_that_got_there():
    """The property the tracer relies on: for random points X and random directions in Omega (not
    only the samples), when the ray reaches X unblocked, R at X (read nearest, as the tracer does,
    and trilinearly: the construction covers a voxel's whole neighbourhood) <= its distance to the hit."""
    hf = bundled("terrain_raylib", 32, depth=0.15)
    max_angle = 60.0
    dm = bake_refined(hf, (32, 32, 8), directions=48, max_angle=max_angle, progress=False)
    rng = np.random.default_rng(7)
    N = 6000
    X = rng.random((N, 3))
    r = math.tan(math.radians(max_angle)) * np.sqrt(rng.random(N))
    a = rng.uniform(0, 2 * math.pi, N)
    d = direction_vectors(np.column_stack([r * np.cos(a), r * np.sin(a)]))
    above = X[:, 2] > hf.sample(X[:, :2])
    X, d = X[above], d[above]
    reached, t = march(hf, X, d)
    assert reached.sum() > 1000
    for read in (nearest(dm, X, True), trilinear(dm.distances(), 1.0, X, True)):
        assert np.all(read[reached] <= t[reached] + 1e-9)


# -- cache -------------------------------------------------------------------------------------------
class CountingBake:
    def __init__(self, hf):
        self.hf = hf
        self.calls = 0

    def __call__(self):
        self.calls += 1
        return bake_euclidean(self.hf, (8, 8, 4), "float32")


PARAMS = euclidean_params((8, 8, 4), "float32", True)  # the key bake_euclidean's map carries


def test_cache_hit_returns_identical_data(tmp_path, monkeypatch):
    monkeypatch.setenv("RASTER_CACHE_DIR", str(tmp_path))
    hf = tiny_field()
    bake = CountingBake(hf)
    a = cached_bake(hf, "euclidean", PARAMS, bake)
    b = cached_bake(hf, "euclidean", PARAMS, bake)
    assert bake.calls == 1
    np.testing.assert_array_equal(a.values, b.values)
    assert b.heightfield_digest == hf.digest() and b.params == PARAMS and b.scale == a.scale
    assert cache_path(hf.digest(), "euclidean", PARAMS).parent == tmp_path
    assert not list(tmp_path.glob("*.tmp"))  # atomic write leaves no temporary behind


@pytest.mark.parametrize("damage", ["flip", "truncate", "stale", "garbage"])
def test_damaged_or_stale_cache_entries_are_detected_and_rebuilt(tmp_path, monkeypatch, caplog, damage):
    monkeypatch.setenv("RASTER_CACHE_DIR", str(tmp_path))
    hf = tiny_field()
    bake = CountingBake(hf)
    good = cached_bake(hf, "euclidean", PARAMS, bake)
    path = cache_path(hf.digest(), "euclidean", PARAMS)
    data = bytearray(path.read_bytes())
    if damage == "flip":
        mid = len(data) // 2
        data[mid : mid + 8] = bytes(b ^ 0xFF for b in data[mid : mid + 8])
    elif damage == "truncate":
        data = data[: len(data) // 3]
    elif damage == "garbage":
        data = bytearray(b"not a distance map")
    else:  # a valid file for another height field at this key
        other = bake_euclidean(tiny_field(seed=99), (8, 8, 4), "float32")
        data = bytearray(other.to_bytes())
    path.write_bytes(bytes(data))
    with caplog.at_level(logging.WARNING, logger="parallax.bakers.cache"):
        again = cached_bake(hf, "euclidean", PARAMS, bake)
    assert bake.calls == 2
    assert "rejected" in caplog.text
    np.testing.assert_array_equal(again.values, good.values)
    # and the rebuilt entry is good again
    np.testing.assert_array_equal(DistanceMap.load(path).values, good.values)


def test_every_parameter_changes_the_key():
    hf = tiny_field()
    base = cache_path(hf.digest(), "refined", {"map_size": [8, 8, 4], "storage": "float32", "safe": True, "directions": 16, "max_angle": 60.0})
    variants = [
        ("refined", {"map_size": [8, 8, 5], "storage": "float32", "safe": True, "directions": 16, "max_angle": 60.0}),
        ("refined", {"map_size": [8, 8, 4], "storage": "uint8", "safe": True, "directions": 16, "max_angle": 60.0}),
        ("refined", {"map_size": [8, 8, 4], "storage": "float32", "safe": False, "directions": 16, "max_angle": 60.0}),
        ("refined", {"map_size": [8, 8, 4], "storage": "float32", "safe": True, "directions": 17, "max_angle": 60.0}),
        ("refined", {"map_size": [8, 8, 4], "storage": "float32", "safe": True, "directions": 16, "max_angle": 61.0}),
        ("euclidean", {"map_size": [8, 8, 4], "storage": "float32", "safe": True, "directions": 16, "max_angle": 60.0}),
    ]
    keys = {base} | {cache_path(hf.digest(), k, p) for k, p in variants}
    assert len(keys) == len(variants) + 1
    assert cache_path(hf.with_depth(0.5).digest(), "refined", variants[0][1]) != cache_path(hf.digest(), "refined", variants[0][1])


def test_save_load_round_trip(tmp_path):
    dm = bake_refined(tiny_field(), (6, 5, 4), directions=8, progress=False)
    dm.save(tmp_path / "m.npz")
    back = DistanceMap.load(tmp_path / "m.npz")
    np.testing.assert_array_equal(back.values, dm.values)
    assert (back.kind, back.params, back.scale, back.extra) == (dm.kind, dm.params, dm.scale, dm.extra)
    assert back.nbytes == dm.values.nbytes and "refined" in repr(back)


def test_R_exceeds_E_in_deep_grooves_under_a_narrow_omega():
    """Where the definition allows a gain — deep grooves, Omega of 15 degrees — R is larger than E:
    the textbook map by about 2.5x on average, the safe one on 6 % of the free voxels (3.7 % more on
    average: the Euclidean map of half-patch prisms is close behind it; over whole patches it was a
    sixth and 5 %)."""
    h = np.ones((64, 64))
    h[:, (np.arange(64) % 32) < 14] = 0.0  # grooves 14 texels wide, walls 18 wide
    hf = HeightField(h, 0.5)
    text = bake_refined(hf, (64, 64, 32), directions=128, max_angle=15.0, safe=False, progress=False)
    safe = bake_refined(hf, (64, 64, 32), directions=128, max_angle=15.0, progress=False)
    assert text.extra["mean_over_euclidean"] > 2.0
    assert safe.extra["above_euclidean_fraction"] > 0.04 and safe.extra["mean_over_euclidean"] > 1.02


# -- direction-binned maps ------------------------------------------------------------------------------
def cone_directions(axis, half_angle, n, rng):
    """``n`` unit directions uniform in solid angle within ``half_angle`` degrees of ``axis``."""
    a = np.asarray(axis, dtype=np.float64) / np.linalg.norm(axis)
    helper = np.array([1.0, 0, 0]) if abs(a[0]) < 0.9 else np.array([0, 1.0, 0])
    e1 = np.cross(a, helper)
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(a, e1)
    c = rng.uniform(math.cos(math.radians(half_angle)), 1.0, n)
    s = np.sqrt(1 - c**2)
    ph = rng.uniform(0, 2 * math.pi, n)
    return c[:, None] * a + (s * np.cos(ph))[:, None] * e1 + (s * np.sin(ph))[:, None] * e2


@pytest.mark.parametrize("name, addressing", [("bricks_ambientcg", "repeat"), ("terrain_jacksboro", "clamp")])
@pytest.mark.parametrize("axis_angle, half_angle", [(60.0, 10.0), (30.0, 20.0), (80.0, 5.0)])
def test_bin_map_never_exceeds_the_free_distance_of_any_ray_of_its_bin(name, addressing, axis_angle, half_angle):
    """For random points X (reached or not) and random directions d of the cone, the bin map read
    at X (nearest, as the tracer reads it) is at most the distance along d to the first hit, by a
    fine march on the bilinear surface; it is at least E voxel by voxel, and for a narrow bin well
    above it on average."""
    hf = bundled(name, 64, depth=0.4, addressing=addressing)
    axis = np.array([math.sin(math.radians(axis_angle)) * 0.6, math.sin(math.radians(axis_angle)) * 0.8,
                     -math.cos(math.radians(axis_angle))])
    dm = bake_cone(hf, axis, half_angle, (64, 64, 24), "float32", num_threads=2)
    e = bake_euclidean(hf, (64, 64, 24), "float32")
    assert np.all(dm.distances() >= e.distances())
    rng = np.random.default_rng(int(axis_angle))
    X = rng.random((8000, 3))
    X = X[X[:, 2] > hf.sample(X[:, :2])]
    d = cone_directions(axis, half_angle, len(X), rng)
    _, t = march(hf, X, d, steps=600)
    read = nearest(dm, X, addressing == "repeat")
    assert np.all(read <= t + 1e-9), (read - t).max()
    if half_angle <= 10.0:
        assert dm.extra["mean_over_euclidean"] > 1.3


@pytest.mark.parametrize("addressing", ["repeat", "clamp"])
def test_the_interval_pass_only_raises_bin_values_and_raises_many(addressing, monkeypatch):
    """Pass 2 of a bin bake (interval tests against the patch maxima) starts from pass 1's safe
    values and only extends them: never lower anywhere, higher on many free voxels of a real
    relief (the brute-force test above holds the result to the rays' true free distances)."""
    hf = bundled("bricks_ambientcg", 64, depth=0.4, addressing=addressing)
    axis = lattice_axis(4, 3, 10.0)
    both = bake_cone(hf, axis, 10.0, (64, 64, 24), "float32", num_threads=2).distances()
    monkeypatch.setattr(cone_module, "INTERVAL_TESTS", 0)
    march_only = bake_cone(hf, axis, 10.0, (64, 64, 24), "float32", num_threads=2).distances()
    assert np.all(both >= march_only)
    free = march_only > 0
    assert np.mean(both[free] > march_only[free] * 1.05) > 0.1


def _march_reference(box, du, dv, dz, a, chord, repeat, stop, steps):
    """The margin march of ``cone.py``, voxel after voxel in plain Python (the kernel advances a
    row's voxels together): from s = B, step m / (1 + chord) while m > stop."""
    D, H, W = box.shape
    out = np.zeros(box.shape)
    for k, j, i in np.ndindex(D, H, W):
        s = float(box[k, j, i])
        if not s > 0:
            continue
        c = np.array([(i + 0.5) * du, (j + 0.5) * dv, (k + 0.5) * dz])
        for _ in range(steps):
            p = c + s * a
            if p[2] < 0:
                break
            f = np.floor(p / [du, dv, dz])
            e = p - (f + 0.5) * [du, dv, dz]
            ni, nj, nk = int(f[0]), int(f[1]), min(int(f[2]), D - 1)
            if repeat:
                ni, nj = ni % W, nj % H
            elif not (0 <= ni < W and 0 <= nj < H):
                break
            m = box[nk, nj, ni] - math.sqrt(e @ e) - s * chord
            if not m > stop:
                break
            s += m / (1 + chord)
        out[k, j, i] = s
    return out


def _interval_reference(box, out, table, unit, a_lo, b_lo, Wh, Hh, du, dv, dz, bounds, repeat, least, tests):
    """The interval search of ``cone.py`` in plain Python: a probe of [s, s + least], then doubling
    and halving ``delta``; an interval is free when the box that bounds its rays' points (the voxel
    box plus [s, s2] times the cone's direction bounds) is above the floor and the largest
    half-patch maximum under it (the table's four reads; half-patch ``a`` spans ``u`` in
    ``[(a + 1) / Wh, (a + 2) / Wh]``, ``Wh`` twice the texels)."""
    K = table.shape[0]
    voxel = min(du, dv, dz)
    lo_x, hi_x, lo_y, hi_y, lo_z = bounds

    def free(x0, y0, z0, s, s2):
        bottom = z0 + s2 * lo_z
        if not bottom > 0:
            return False
        u0 = (x0 + min(s * lo_x, s2 * lo_x)) * Wh
        u1 = (x0 + du + max(s * hi_x, s2 * hi_x)) * Wh
        v0 = (y0 + min(s * lo_y, s2 * lo_y)) * Hh
        v1 = (y0 + dv + max(s * hi_y, s2 * hi_y)) * Hh
        a0, a1 = math.floor(u0 - 2.0), math.floor(u1 - 1.0)
        b0, b1 = math.floor(v0 - 2.0), math.floor(v1 - 1.0)
        na, nb = a1 - a0 + 1, b1 - b0 + 1
        if na > (1 << K) - 1 or nb > (1 << K) - 1:
            return False
        if repeat:
            a1, a0 = a1 - a0 + a0 % Wh, a0 % Wh
            b1, b0 = b1 - b0 + b0 % Hh, b0 % Hh
        else:
            a0, a1, b0, b1 = a0 - a_lo, a1 - a_lo, b0 - b_lo, b1 - b_lo
        if a0 < 0 or b0 < 0 or a1 >= table.shape[3] or b1 >= table.shape[2]:
            return False
        kx, ky = na.bit_length() - 1, nb.bit_length() - 1
        block = table[kx, ky, [b0, b0, b1 - (1 << ky) + 1, b1 - (1 << ky) + 1],
                      [a0, a1 - (1 << kx) + 1, a0, a1 - (1 << kx) + 1]]
        return int(block.max()) * unit < bottom

    res = out.astype(np.float64).copy()
    for k, j, i in np.ndindex(*box.shape):
        s = float(out[k, j, i])
        if not box[k, j, i] > 0 or not free(i * du, j * dv, k * dz, s, s + least):
            continue
        s += least
        delta, n = max(0.5 * s, voxel), 1
        while n < tests and delta >= least:
            n += 1
            if free(i * du, j * dv, k * dz, s, s + delta):
                s, delta = s + delta, 2 * delta
            else:
                delta *= 0.5
        res[k, j, i] = s
    return res


@pytest.mark.parametrize("addressing", ["repeat", "clamp"])
def test_bin_bake_passes_equal_their_plain_reference(addressing):
    """The two kernels of a bin bake (``cone_march_volume``: a row's marches advanced together;
    ``cone_interval_volume``) against the construction written out voxel by voxel above, on a small
    real relief: equal up to the float32 rounding toward zero of the kernels' values."""
    from parallax.bakers._box_distance import cone_interval_volume, cone_march_volume
    from parallax.bakers.cone import lower_float32

    hf = bundled("bricks_ambientcg", 24, depth=0.3, addressing=addressing)
    grid = map_grid(hf, (12, 12, 8))
    box = lower_float32(box_distances(hf, grid, 1))
    a = lattice_axis(3, 2, 10.0)
    chord = 2 * math.sin(math.radians(10.0) / 2)
    voxel = min(grid.du, grid.dv, grid.dz)
    repeat = addressing == "repeat"
    cap = 16 * hf.depth
    march = np.empty(box.shape, np.float32)
    cone_march_volume(box, grid.du, grid.dv, grid.dz, *a, chord, repeat, voxel / 4, 48, cap, march, 2)
    expected = np.minimum(_march_reference(box, grid.du, grid.dv, grid.dz, a, chord, repeat, voxel / 4, 48), cap)
    np.testing.assert_allclose(march, expected, rtol=1e-6, atol=0)
    assert np.all(march <= expected) and np.all(march >= box)
    table, unit, a_lo, b_lo = patch_max_table(hf, levels=4)
    H, W = hf.shape
    out = march.copy()
    bounds = direction_bounds(a, 10.0)
    cone_interval_volume(box, table, unit, a_lo, b_lo, 2 * W, 2 * H, grid.du, grid.dv, grid.dz, bounds, repeat,
                         voxel / 8, 40, cap, out, 2)
    expected = np.minimum(_interval_reference(box, march, table, unit, a_lo, b_lo, 2 * W, 2 * H, grid.du, grid.dv,
                                              grid.dz, bounds, repeat, voxel / 8, 40), cap)
    np.testing.assert_allclose(out, expected, rtol=1e-6, atol=0)
    assert np.all(out <= expected) and np.count_nonzero(out > march) >= 20  # the search is exercised


def test_patch_max_table_answers_rectangle_maxima():
    """Every level of the sparse table against the maximum over its block of half-patches, by NumPy,
    for both addressings; codes never below 65535 times the half-patch's largest value."""
    rng = np.random.default_rng(5)
    for addressing in ("repeat", "clamp"):
        h = rng.random((40, 56)).astype(np.float32)
        hf = HeightField(h, 0.2, addressing=addressing)
        table, unit, a_lo, b_lo = patch_max_table(hf, levels=4)
        mode = "wrap" if addressing == "repeat" else "edge"
        pad = 0 if addressing == "repeat" else 8  # texels: 16 half-patches, the table's span
        hp = np.pad(h.astype(np.float64), ((pad, 9), (pad, 9)), mode=mode)
        hmax = half_patch_maxima(hp)
        assert (a_lo, b_lo) == ((0, 0) if addressing == "repeat" else (-16, -16))
        assert unit == pytest.approx(0.2 / 65535)
        assert table.shape[2:] == hmax.shape
        for kx in range(4):
            for ky in range(4):
                for _ in range(20):
                    b = int(rng.integers(0, table.shape[2] - (1 << ky) + 1))
                    a = int(rng.integers(0, table.shape[3] - (1 << kx) + 1))
                    block = hmax[b : b + (1 << ky), a : a + (1 << kx)].max()
                    assert table[kx, ky, b, a] >= block * 65535 - 1e-9
                    assert table[kx, ky, b, a] < block * 65535 + 1


def test_half_patch_maxima_bound_the_bilinear_surface():
    """Each quarter patch's value is the largest of the bilinear surface over it: at least every
    sampled point of the quarter (its corners and a grid inside), and equal to one of its corners."""
    rng = np.random.default_rng(8)
    h = rng.random((5, 7))
    hmax = half_patch_maxima(h)
    assert hmax.shape == (8, 12)
    f = np.linspace(0.0, 0.5, 11)
    for b in range(4):
        for a in range(6):
            h00, h10, h01, h11 = h[b, a], h[b, a + 1], h[b + 1, a], h[b + 1, a + 1]
            for qy in (0, 1):
                for qx in (0, 1):
                    x = 0.5 * qx + f[None, :]
                    y = 0.5 * qy + f[:, None]
                    surf = h00 * (1 - x) * (1 - y) + h10 * x * (1 - y) + h01 * (1 - x) * y + h11 * x * y
                    m = hmax[2 * b + qy, 2 * a + qx]
                    assert m >= surf.max() - 1e-12
                    assert m <= surf.max() + 1e-12  # attained (at a corner of the quarter)


def test_bin_maps_identical_for_any_thread_count_and_cached_by_their_cone(tmp_path, monkeypatch):
    monkeypatch.setenv("RASTER_CACHE_DIR", str(tmp_path))
    hf = bundled("rock_ambientcg", 32)
    axis = lattice_axis(4, 3, 10.0)
    a = bake_cone(hf, axis, 10.0, "auto", num_threads=1)
    b = bake_cone(hf, axis, 10.0, "auto", num_threads=2)
    np.testing.assert_array_equal(a.values, b.values)
    assert a.kind == "cone" and a.extra["half_angle"] == 10.0 and a.extra["mean_over_euclidean"] > 1.0
    np.testing.assert_allclose(a.extra["axis"], axis / np.linalg.norm(axis))


def test_choose_bins_covers_the_rays_and_is_stable():
    """Every descending ray lies within the half-angle of some chosen bin's axis (the lattice's
    covering radius is the half-angle); the choice depends on the directions only, in a fixed order."""
    _, view = random_rays(20000, 75.0, seed=3, min_angle_deg=40.0)
    bins = choose_bins(view, 10.0, 256)
    again = choose_bins(view[::-1].copy(), 10.0, 256)
    assert bins == again and bins == sorted(bins)
    axes = np.array([b.axis for b in bins])
    d = view / np.linalg.norm(view, axis=1, keepdims=True)
    best = np.degrees(np.arccos(np.clip((d @ axes.T).max(axis=1), -1, 1)))
    assert np.mean(best <= 10.0) > 0.999 and best.max() < 12.0
    few = choose_bins(view, 10.0, 5)
    assert len(few) == 5 and set(few) <= set(bins)
    assert choose_bins(np.array([[0.0, 0.0, 1.0], [0.0, 0.0, 0.0]]), 10.0, 8) == []  # none descends


def test_cache_keys_name_the_euclidean_construction():
    """The paper's safe map is max(R_lb, E) and a bin's march reads E's box distances, so each
    cache key names E's construction: maps baked over an older E are baked again, not reused."""
    from parallax.bakers import euclidean
    from parallax.bakers.cone import cone_params
    from parallax.bakers.refined import refined_params

    c = euclidean.CONSTRUCTION
    assert euclidean.euclidean_params((8, 8, 4), "uint8", True)["construction"] == c
    assert "construction" not in euclidean.euclidean_params((8, 8, 4), "uint8", False)  # the textbook map
    assert refined_params((8, 8, 4), "uint8", True, 64, 70.0)["euclidean_construction"] == c
    assert "euclidean_construction" not in refined_params((8, 8, 4), "uint8", False, 64, 70.0)
    assert cone_params((8, 8, 4), "uint8", (0.0, 0.0, -1.0), 10.0)["euclidean_construction"] == c


def test_direction_bounds_are_the_extremes_of_the_cone():
    """The bounds of a cone's unit directions against dense samples of the cone (its rim, a ring
    inside, its axis and the coordinate axes inside it): no sample outside them, and the samples
    reach each bound within 1e-4 (the bounds are attained)."""
    rng = np.random.default_rng(11)
    for axis, half in ((lattice_axis(3, 2, 10.0), 10.0), ((0.0, 0.0, -1.0), 20.0), ((0.8, 0.0, -0.6), 45.0),
                       ((0.1, 0.2, -0.97), 5.0)):
        a = np.asarray(axis, dtype=np.float64) / np.linalg.norm(axis)
        bounds = direction_bounds(a, half)
        p1 = np.cross(a, [0.3, 0.5, 0.8])
        p1 /= np.linalg.norm(p1)
        p2 = np.cross(a, p1)
        phi = np.linspace(0.0, 2.0 * np.pi, 20001)
        for frac in (1.0, rng.random()):
            t = math.radians(half) * frac
            d = math.cos(t) * a + math.sin(t) * (np.cos(phi)[:, None] * p1 + np.sin(phi)[:, None] * p2)
            # the axis, and each coordinate axis that lies in the cone: where a bound clipped at -1
            # or 1 is reached
            e = np.vstack([np.eye(3), -np.eye(3)])
            d = np.vstack([d, a, e[e @ a >= math.cos(math.radians(half))]])
            lo = [d[:, 0].min(), d[:, 0].max(), d[:, 1].min(), d[:, 1].max(), d[:, 2].min()]
            assert d[:, 0].min() >= bounds[0] and d[:, 0].max() <= bounds[1]
            assert d[:, 1].min() >= bounds[2] and d[:, 1].max() <= bounds[3] and d[:, 2].min() >= bounds[4]
            if frac == 1.0:  # the rim attains every bound
                np.testing.assert_allclose(lo, bounds, atol=1e-4)
