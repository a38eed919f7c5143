"""Overshoot: a hit more than half a texel beyond the exact first hit along the ray
(``(t_method - t_exact) * texel_scale > 0.5``), i.e. the method stepped through a feature.

Every bundled height map (``scenes/textures``; depth maps inverted on load) is downsampled to 48 x 48
texels by block means so that 10 000 rays per map, the exact reference and the bakes stay within a
few seconds; the maps are ``"match"`` resolution (48 x 48 x 16) and, for one case, coarser than the
height map (24 x 24 x 8).  Rays enter uniformly over the tile with directions uniform in solid angle
up to 80 degrees from the normal (grazing views included; beyond the refined map's ``Omega`` of 70
degrees they fall back to the Euclidean map).
"""

from __future__ import annotations

import numpy as np
import pytest

import parallax

from _distance_helpers import HEIGHT_MAPS, bundled, overshoot, random_rays

N_RAYS = 10_000


@pytest.fixture(autouse=True)
def _cache(tmp_path, monkeypatch):
    monkeypatch.setenv("RASTER_CACHE_DIR", str(tmp_path))


def sweep(name, n=48, depth=0.08, seed=11):
    hf = bundled(name, n, depth=depth)
    uv0, view = random_rays(N_RAYS, 80.0, seed=seed)
    return hf, uv0, view, parallax.get("exact").trace(hf, uv0, view)


@pytest.mark.parametrize("name", sorted(HEIGHT_MAPS))
def test01_safe_maps_never_overshoot(name):
    hf, uv0, view, ex = sweep(name)
    steep = np.degrees(np.arccos(-view[:, 2])) > 75
    assert steep.sum() > 500
    for method in ("donnelly", "refined"):
        for stop, iters in (("adaptive", 2000), ("fixed", 16)):
            m = parallax.get(method, map_size="match", stop=stop, iterations=iters, **({"directions": 128} if method == "refined" else {}))
            res = m.trace(hf, uv0, view)
            assert overshoot(res, ex, hf).sum() == 0, (method, stop)


@pytest.mark.parametrize("storage", ["float32", "uint8"])
def test02_safe_maps_coarser_than_the_height_map_never_overshoot(storage):
    hf, uv0, view, ex = sweep("rock_ambientcg", seed=12)
    for method in ("donnelly", "refined"):
        m = parallax.get(method, map_size=(24, 24, 8), stop="adaptive", iterations=2000, storage=storage)
        res = m.trace(hf, uv0, view)
        assert overshoot(res, ex, hf).sum() == 0, method


@pytest.mark.parametrize("name", ["rock_ambientcg", "terrain_himalaya"])
def test03_the_textbook_maps_do_overshoot(name):
    """safe=False (Donnelly's centre-sampled EDT; the paper's refined map without neighbourhoods or
    direction cells), run as a GPU runs it (16 fixed steps): a measurable fraction of rays goes
    through the surface."""
    hf, uv0, view, ex = sweep(name, seed=13)
    for method in ("donnelly", "refined"):
        m = parallax.get(method, map_size="match", stop="fixed", iterations=16, safe=False)
        rate = overshoot(m.trace(hf, uv0, view), ex, hf).mean()
        assert rate > 0.01, (method, rate)
