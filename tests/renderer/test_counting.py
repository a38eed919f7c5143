"""A render that asks for no counters draws the same frame as one that counts, and counts nothing."""

import numpy as np
import pytest

from renderer.pipeline import Pipeline
from renderer.scene import load_scene, parse_scene

from renderer_helpers import SCENES
from test_plan import ALL_EFFECTS

SMALL = [("output.width", "96"), ("output.height", "54")]


@pytest.mark.parametrize("method", ["offset", "layered", "exact", "steep"])
def test_counting_changes_no_byte_and_counts_only_when_asked(method):
    scene = load_scene(SCENES / "bench.toml", overrides=SMALL, method=method)
    counted = Pipeline(scene, num_threads=2).render()
    silent = Pipeline(scene, num_threads=2, counters=False).render()
    assert np.array_equal(counted.srgb8(), silent.srgb8())
    assert np.array_equal(counted.fragments.uv, silent.fragments.uv)
    assert silent.counters.names() == []
    # The covered pixels are still known: exactly the fragments' pixels.
    assert np.array_equal(silent.counters.covered, counted.fragments.covered())
    n = counted.fragments.count
    assert n > 1000
    assert int(counted.counters["raster/fragments"].sum()) >= n  # every visible fragment was scan-converted
    if method == "offset":  # one iteration and one fetch per fragment, by definition of the method
        assert int(counted.counters["parallax/iterations"].sum()) == n
        assert int(counted.counters["parallax/height_fetches"].sum()) == n
        assert "parallax/map_fetches" not in counted.counters


def test_counting_can_change_between_renders():
    scene = load_scene(SCENES / "bench.toml", overrides=SMALL, method="offset")
    pipeline = Pipeline(scene, num_threads=1, counters=False)
    first = pipeline.render()
    pipeline.counting = True
    second = pipeline.render()
    assert first.counters.names() == []
    assert "parallax/iterations" in second.counters
    assert np.array_equal(first.srgb8(), second.srgb8())


def test_effects_draw_the_same_frame_without_counters():
    scene = parse_scene(ALL_EFFECTS, file=str(SCENES / "x.toml"))
    counted = Pipeline(scene, num_threads=2).render()
    silent = Pipeline(scene, num_threads=2, counters=False).render()
    assert np.array_equal(counted.srgb8(), silent.srgb8())
    assert silent.counters.names() == []
    assert any(name.startswith("shadow/") for name in counted.counters.names())
