"""Bake time of the distance maps, and how it grows when the voxels or the directions double.

Full run (``--benchmark-enable``): the Bricks076C height map at the bench depth; the Euclidean and
refined maps at 256 x 256 x 16 voxels with 256 directions, then 256 x 256 x 32 (twice the voxels)
and 512 directions (twice the directions); 2 threads; one round each (a bake takes seconds).
With ``--benchmark-disable`` the same bakes run once on a 32 x 32 x 8 grid with 16 directions (a
smoke test).  Sizes, voxel x direction counts and seconds go into ``extra_info``.

    python -m pytest benchmarks/test_bake_bench.py --benchmark-enable
"""

import pytest

import parallax
from bench_view import BRICKS_HEIGHT, DEPTH
from parallax.bakers.euclidean import bake_euclidean
from parallax.bakers.refined import bake_refined

THREADS = 2

# (label, (W, H, D), directions)
CASES = [
    ("base", (256, 256, 16), 256),
    ("2x voxels", (256, 256, 32), 256),
    ("2x directions", (256, 256, 16), 512),
]
SMOKE = {"base": ((32, 32, 8), 16), "2x voxels": ((32, 32, 16), 16), "2x directions": ((32, 32, 8), 32)}


@pytest.fixture(scope="module")
def bricks():
    return parallax.HeightField.from_image(BRICKS_HEIGHT, DEPTH)


def _case(request, label, size, directions):
    if (request.config.getoption("benchmark_disable") and not request.config.getoption("benchmark_enable")):
        return SMOKE[label]
    return size, directions


@pytest.mark.parametrize("label,size,directions", CASES[:2], ids=[c[0] for c in CASES[:2]])
def test_bake_euclidean(benchmark, request, bricks, label, size, directions):
    size, _ = _case(request, label, size, directions)
    benchmark.group = "bake/euclidean"
    dm = benchmark.pedantic(bake_euclidean, args=(bricks, size), rounds=1, iterations=1)
    W, H, D = size
    benchmark.extra_info.update(case=label, map_size=list(size), voxels=W * H * D, mib=dm.nbytes / 2**20)


@pytest.mark.parametrize("label,size,directions", CASES, ids=[c[0] for c in CASES])
def test_bake_refined(benchmark, request, bricks, label, size, directions):
    size, directions = _case(request, label, size, directions)
    benchmark.group = "bake/refined"
    dm = benchmark.pedantic(
        bake_refined,
        args=(bricks, size),
        kwargs=dict(directions=directions, num_threads=THREADS, progress=False),
        rounds=1,
        iterations=1,
    )
    W, H, D = size
    benchmark.extra_info.update(
        case=label,
        map_size=list(size),
        directions=directions,
        voxels=W * H * D,
        voxel_directions=W * H * D * directions,
        threads=THREADS,
        seconds=dm.bake_seconds,
        ns_per_voxel_direction=dm.bake_seconds * 1e9 / (W * H * D * directions),
    )
    print(f"\nrefined bake {label}: {W}x{H}x{D}, {directions} directions: {dm.bake_seconds:.2f} s")
