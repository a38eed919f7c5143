"""Safety of ``cone``: over 100 000 random rays per bundled height map (views up to 85 degrees), no
hit lies more than 0.5 texel beyond the exact first hit; Dummer's textbook cones do overshoot.

The set-up of ``tests/parallax/test_overshoot.py``: every bundled height map downsampled to 48 x 48
texels by block means (so that the exact reference and the bakes take a second), entry points
uniform over the tile, directions uniform in solid angle.  ``relaxed_cone`` is not a safe method
(its cones let rays into the relief); its overshoot rate is measured and bounded.
"""

from __future__ import annotations

import numpy as np
import pytest

import parallax

from _distance_helpers import HEIGHT_MAPS, bundled, overshoot, random_rays

pytestmark = pytest.mark.slow  # 100 000 rays per height map

N_RAYS = 100_000


@pytest.fixture(autouse=True)
def _cache(tmp_path, monkeypatch):
    monkeypatch.setenv("RASTER_CACHE_DIR", str(tmp_path))


def sweep(name, seed=21):
    hf = bundled(name, 48, depth=0.08)
    uv0, view = random_rays(N_RAYS, 85.0, seed=seed)
    return hf, uv0, view, parallax.get("exact").trace(hf, uv0, view)


@pytest.mark.parametrize("name", sorted(HEIGHT_MAPS))
def test_conservative_cones_never_overshoot(name):
    hf, uv0, view, ex = sweep(name)
    assert (np.degrees(np.arccos(-view[:, 2])) > 80).sum() > 5000
    for kw in ({}, {"finish": 0}, {"iterations": 64, "finish": 0}, {"map_scale": 2}):
        res = parallax.get("cone", **kw).trace(hf, uv0, view)
        assert overshoot(res, ex, hf).sum() == 0, kw
        assert np.isfinite(res.t).all()
    rate = overshoot(parallax.get("relaxed_cone").trace(hf, uv0, view), ex, hf).mean()
    assert rate < 0.05, rate


@pytest.mark.parametrize("name,least", [("bricks_ambientcg", 0.01), ("panel_bevy", 0.005), ("terrain_raylib", 0.005),
                                        ("terrain_himalaya", 0.001)])
def test_dummers_textbook_cones_do_overshoot(name, least):
    """safe = false (ratios between texel centres, read bilinearly), Dummer's loop (no finish): 0.4 % to
    5 % of the rays go through the surface (rock_ambientcg, the smoothest at 48 x 48: 0.02 %)."""
    hf, uv0, view, ex = sweep(name, seed=22)
    rate = overshoot(parallax.get("cone", safe=False, iterations=32, finish=0).trace(hf, uv0, view), ex, hf).mean()
    assert rate > least, rate
