"""Overshoot: a hit more than half a texel beyond the exact first hit along the ray
(``(t_method - t_exact) * texel_scale > 0.5``), i.e. the method stepped through a feature.

Every bundled height map (``scenes/textures``; depth maps inverted on load) is downsampled to 48 x 48
texels by block means so that 100 000 rays per map, the exact reference and the bakes stay within
seconds; the maps are ``"auto"`` resolution (one texel per voxel here) and, for one case, coarser
than the height map (24 x 24 x 8).  Rays enter uniformly over the tile with directions uniform in
solid angle up to 85 degrees from the normal (grazing views included; rays outside a refined map's
directions fall back to the Euclidean map).  Every safe map (Euclidean, bins, the paper's) in both
modes, finish included.
"""

from __future__ import annotations

import numpy as np
import pytest

import parallax
from parallax import HeightField
from raster import limits

from _distance_helpers import HEIGHT_MAPS, bundled, overshoot, random_rays

pytestmark = pytest.mark.slow  # 100 000 rays per height map and map

N_RAYS = 100_000


@pytest.fixture(autouse=True)
def _cache(tmp_path, monkeypatch):
    monkeypatch.setenv("RASTER_CACHE_DIR", str(tmp_path))


def sweep(name, n=48, depth=0.08, seed=11):
    hf = bundled(name, n, depth=depth)
    uv0, view = random_rays(N_RAYS, 85.0, seed=seed)
    return hf, uv0, view, parallax.get("exact").trace(hf, uv0, view)


SAFE = [
    ("donnelly", {}),
    ("refined", {"omega": "auto", "max_bins": 64}),
    ("refined", {"omega": "auto", "bin_angle": 5.0, "max_bins": 64}),  # the narrow bins of the distance targets
    ("refined", {"omega": "hemisphere", "directions": 32}),
]


@pytest.mark.parametrize("name", sorted(HEIGHT_MAPS))
def test_safe_maps_never_overshoot(name):
    hf, uv0, view, ex = sweep(name)
    steep = np.degrees(np.arccos(-view[:, 2])) > 80
    assert steep.sum() > 5000
    for method, kw in SAFE:
        for stop, iters in (("adaptive", 4000), ("fixed", 16)):
            m = parallax.get(method, stop=stop, iterations=iters, **kw)
            res = m.trace(hf, uv0, view)
            assert overshoot(res, ex, hf).sum() == 0, (method, kw, stop)
            assert np.isfinite(res.t).all() and (res.iterations < 4000).all()


@pytest.mark.parametrize("storage", ["float32", "uint8"])
def test_safe_maps_coarser_than_the_height_map_never_overshoot(storage):
    hf, uv0, view, ex = sweep("rock_ambientcg", seed=12)
    for method in ("donnelly", "refined"):
        m = parallax.get(method, map_size=(24, 24, 8), stop="adaptive", iterations=4000, storage=storage)
        res = m.trace(hf, uv0, view)
        assert overshoot(res, ex, hf).sum() == 0, method


@pytest.mark.parametrize("name", ["rock_ambientcg", "terrain_himalaya"])
def test_the_textbook_maps_do_overshoot(name):
    """safe=False (Donnelly's centre-sampled EDT read trilinearly; the paper's refined map without
    neighbourhoods or direction cells), run as a GPU runs it (16 fixed steps, no finish): a
    measurable fraction of rays goes through the surface."""
    hf, uv0, view, ex = sweep(name, seed=13)
    for method, kw in (("donnelly", {}), ("refined", {"omega": "hemisphere"})):
        m = parallax.get(method, map_size="match", stop="fixed", iterations=16, finish=0, safe=False, **kw)
        rate = overshoot(m.trace(hf, uv0, view), ex, hf).mean()
        assert rate > 0.01, (method, rate)


HARD = {
    # a cliff: half the tile at the top, half at the floor
    "cliff": np.where(np.arange(32)[None, :] < 16, 1.0, 0.0) * np.ones((32, 1)),
    # walls one texel wide every 8 texels, the rest at the floor
    "thin walls": np.where(np.arange(32)[None, :] % 8 == 0, 1.0, 0.0) * np.ones((32, 1)),
    # a single one-texel spike
    "spike": np.pad(np.ones((1, 1)), ((15, 16), (15, 16))),
}


@pytest.mark.parametrize("relief", sorted(HARD))
@pytest.mark.parametrize("depth", [0.05, 1.0])
def test_hard_cases_stay_finite_terminate_and_never_overshoot(relief, depth):
    """Cliffs, one-texel walls and spikes, at a shallow and at the deepest relief (depth 1: as deep
    as the tile is wide), with views from the normal to V.z -> 0 (89.99 degrees)."""
    hf = HeightField(HARD[relief], depth)
    uv0, view = random_rays(20_000, 89.0, seed=4)
    grazing = np.column_stack([np.cos(np.linspace(0, 6.28, 200)), np.sin(np.linspace(0, 6.28, 200)),
                               np.full(200, -1e-4)])
    uv0 = np.vstack([uv0, np.random.default_rng(1).random((200, 2))])
    view = np.vstack([view, grazing])
    ex = parallax.get("exact").trace(hf, uv0, view)
    for method, kw in SAFE:
        for stop, iters in (("adaptive", limits.MAX_STEPS), ("fixed", 16)):
            res = parallax.get(method, stop=stop, iterations=iters, **kw).trace(hf, uv0, view)
            assert np.isfinite(res.t).all() and np.isfinite(res.uv).all() and np.isfinite(res.w).all()
            # Every ray ends on its own, except rays at V.z = -1e-4 over the nearly flat spike map: they
            # cross about 500 tiles (16 000 cells) before the floor and stop at the MAX_STEPS cap,
            # short of the surface but finite and never beyond it (checked below).
            capped = res.iterations >= limits.MAX_STEPS
            assert (res.iterations <= limits.MAX_STEPS).all()
            assert not capped[np.abs(view[:, 2]) > 1e-3].any()
            assert overshoot(res, ex, hf).sum() == 0, (method, kw, stop)
            assert res.hit.all()
