"""Ray-level cost of every registered method on the bench view's rays.

100 000 analytic bench-view rays (``bench_view.bench_rays``) against the Bricks076C height map at
the bench depth; the mean iterations and fetches per ray go into ``extra_info``.  With
``--benchmark-disable`` (the project's default ``addopts``) each method runs once: a smoke test.

    python -m pytest benchmarks/test_rays_bench.py --benchmark-enable --benchmark-only
"""

import numpy as np
import pytest

import parallax
from bench_view import BRICKS_HEIGHT, DEPTH, bench_rays

RAYS = 100_000
THREADS = 2


@pytest.fixture(scope="module")
def bricks():
    return parallax.HeightField.from_image(BRICKS_HEIGHT, DEPTH)


@pytest.fixture(scope="module")
def rays():
    return bench_rays(RAYS)


@pytest.mark.parametrize("name", parallax.methods())
def test_trace_bench_rays(benchmark, name, bricks, rays):
    uv0, view = rays
    method = parallax.get(name)
    method.prepared(bricks)  # bake outside the timing
    benchmark.group = "rays/bench-view"
    result = benchmark(method.trace, bricks, uv0, view, num_threads=THREADS)
    assert len(result) == RAYS
    assert np.isfinite(result.uv).all()
    benchmark.extra_info.update(
        rays=RAYS,
        threads=THREADS,
        mean_iterations=float(result.iterations.mean()),
        mean_height_fetches=float(result.height_fetches.mean()),
        mean_map_fetches=float(result.map_fetches.mean()),
        mean_fetches=float(result.fetches.mean()),
        hit_rate=float(result.hit.mean()),
    )
