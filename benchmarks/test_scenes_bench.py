"""Every method on every bundled scene at its default settings: full renders through the pipeline.

One benchmark per (scene, method): ``scenes/<name>.toml`` loaded with ``method=<name>`` (every
material's method replaced, its parameters the method's defaults, as ``raster render --method``),
2 threads, one warm-up render (it also loads or bakes the maps), then timed renders.  Groups are per
scene (``scene/<name>``), so a comparison table lines the methods up side by side.
``extra_info`` holds what the frame cost: fragments, mean and p95 iterations and fetches per
covered pixel (``parallax/iterations``, ``parallax/height_fetches + parallax/map_fetches``), the
counters' totals and the per-stage timings (ms) of the last render.

Measuring (``--benchmark-enable``): the scenes at their own size, the distance methods at their
defaults (maps of the resolution policy, ``map_size = "auto"``, uint8; ``refined`` with the
direction bins that cover the frame's rays, ``omega = "auto"``).  Smoke run (the configured
``--benchmark-disable``): each scene at 160 x 90, with each method's ``smoke_params`` (the distance
maps, the Euclidean map and the bins, at 32 x 32 x 8), so that CI's run of the whole suite stays
fast; ``extra_info["smoke"]`` says which.  The methods are every registered one.

    python -m pytest benchmarks/test_scenes_bench.py --benchmark-enable --benchmark-only
"""

from pathlib import Path

import numpy as np
import pytest

import parallax
from bench_view import scene_pipeline

SCENES = sorted((Path(__file__).resolve().parent.parent / "scenes").glob("*.toml"))
#: Every registered method (a newly registered one is benchmarked with no edit here).
METHODS = parallax.methods()
THREADS = 2



def _stats(values):
    if values.size == 0:
        return 0.0, 0.0
    return float(values.mean()), float(np.percentile(values, 95))


@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize("path", SCENES, ids=[p.stem for p in SCENES])
def test_scene_method(benchmark, smoke, path, method):
    pipeline = scene_pipeline(path, method, THREADS, smoke)
    pipeline.render()  # warm-up: loads or bakes the maps (the bakes have their own benchmark)
    benchmark.group = f"scene/{path.stem}"
    result = benchmark.pedantic(pipeline.render, rounds=1 if smoke else 5, iterations=1, warmup_rounds=0)
    c = result.counters
    per = result.plan.supersampling ** 2  # counters of a supersampled frame are summed per output pixel

    def sample(name):
        if name not in c:
            return np.zeros(int(c.covered.sum()))
        return c[name][c.covered].astype(np.float64) / per

    it = sample("parallax/iterations")
    fetches = sample("parallax/height_fetches") + sample("parallax/map_fetches")
    it_mean, it_p95 = _stats(it)
    f_mean, f_p95 = _stats(fetches)
    benchmark.extra_info.update(
        scene=path.stem,
        method=method,
        smoke=smoke,
        threads=THREADS,
        frame=list(result.plan.frame),
        fragments=int(result.fragments.count),
        iterations_mean=it_mean,
        iterations_p95=it_p95,
        fetches_mean=f_mean,
        fetches_p95=f_p95,
        counters={n: int(c[n].sum()) for n in c.names()},
        timings_ms={k: round(v, 2) for k, v in result.timings.items()},
    )
    assert result.fragments.count > 0
    assert np.isfinite(result.image).all()
    if any(res.method is not None for res in pipeline.materials):
        assert it_mean > 0.0  # below 1 per pixel only where supersampled pixels are partly covered
