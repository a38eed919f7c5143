"""The same scene with every effect off and with every effect on (public API only).

Off: the bench view of ``scenes/bench.toml`` (raster, parallax, albedo).  On: the same scene with a
light, ``lighting``, hard ``self_shadow``, ``mipmap``, ``depth_offset`` and ``silhouette``.  At a
reduced size (640x360) so that the pair also runs quickly as a smoke test (``--benchmark-disable``).
``extra_info`` holds the per-stage timings (ms) and the counter totals of the last render.
"""

from pathlib import Path

import pytest

from renderer.pipeline import Pipeline, plan

BENCH = Path(__file__).resolve().parent.parent / "scenes" / "bench.toml"
SIZE = [("output.width", "640"), ("output.height", "360")]
EFFECTS_ON = SIZE + [
    ("effects.lighting", "true"),
    ("effects.self_shadow", "true"),
    ("effects.mipmap", "true"),
    ("effects.depth_offset", "true"),
    ("effects.silhouette", "true"),
]


def _scene(overrides):
    from renderer.scene import parse_scene

    text = BENCH.read_text()
    if overrides is not SIZE:  # the light the lighting effect needs
        text += '\n[[lights]]\ntype = "directional"\ndirection = [0.5, 0.6, -0.6]\n'
    return parse_scene(text, file=str(BENCH), base=BENCH.parent, overrides=overrides)


@pytest.mark.parametrize("effects", ["off", "on"])
def test_effects_off_vs_on(benchmark, effects):
    scene = _scene(SIZE if effects == "off" else EFFECTS_ON)
    pipeline = Pipeline(scene, num_threads=2)
    result = benchmark.pedantic(pipeline.render, rounds=3, iterations=1, warmup_rounds=1)
    benchmark.extra_info["stages"] = list(plan(scene).stages)
    benchmark.extra_info["timings_ms"] = {k: round(v, 2) for k, v in result.timings.items()}
    benchmark.extra_info["counters"] = {n: int(result.counters[n].sum()) for n in result.counters.names()}
    assert result.fragments.count > 0
    if effects == "off":
        assert set(result.counters.names()) <= {"raster/fragments", "parallax/iterations", "parallax/height_fetches",
                                                "parallax/map_fetches", "parallax/misses"}
    else:
        assert "shadow/rays" in result.counters.names()
