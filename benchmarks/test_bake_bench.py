"""Bake time and memory of the distance maps the methods bake by default.

Full run (``--benchmark-enable``): the Bricks076C height map (1024 x 1024) at the bench depth, 2
threads, one round each (a bake takes seconds), maps at the default resolution policy
(``map_size = "auto"``: 512 x 512 x 41) in the default ``uint8`` storage:

* ``euclidean``: the Euclidean map (``donnelly``'s, and every ``refined`` ray's fallback),
  :func:`parallax.bakers.euclidean.bake_euclidean`;
* ``bin``: one direction bin of ``refined`` (``omega = "auto"``), :func:`parallax.bakers.cone.bake_cone`
  with a 10-degree half-angle around the lattice axis that holds the most bench-view rays (the bin
  the bench view uses most), its Euclidean box distances computed inside (as a lone bin bakes).

With ``--benchmark-disable`` (the default) the same bakes run once on the height map downsampled to
64 x 64 (a smoke test).  Map size, voxels, memory (MiB) and seconds go into ``extra_info`` and are
printed.

    python -m pytest benchmarks/test_bake_bench.py --benchmark-enable -s
"""

import numpy as np
import pytest

import parallax
from bench_view import BRICKS_HEIGHT, DEPTH, bench_rays, load_heights
from parallax.bakers.cone import bake_cone, choose_bins
from parallax.bakers.euclidean import bake_euclidean, resolve_map_size

THREADS = 2
BIN_ANGLE = 10.0



@pytest.fixture(scope="module")
def bricks(smoke):
    heights = load_heights(BRICKS_HEIGHT, smoke=smoke)
    return parallax.HeightField(heights, DEPTH, name="Bricks076C")


@pytest.fixture(scope="module")
def bench_bin():
    """The bin (lattice axis, half-angle) that holds the most bench-view rays."""
    _, view = bench_rays(20_000)
    (b,) = choose_bins(view, BIN_ANGLE, max_bins=1)
    return b


def _record(benchmark, smoke, hf, dm, label, **more):
    W, H, D = dm.params["map_size"]
    assert dm.shape == (D, H, W) and (W, H, D) == resolve_map_size(hf, "auto")
    assert dm.values.dtype == np.uint8 and dm.params["storage"] == "uint8"
    benchmark.extra_info.update(
        case=label,
        smoke=smoke,
        heightfield=list(hf.shape[::-1]),
        map_size=[W, H, D],
        voxels=W * H * D,
        storage="uint8",
        mib=dm.nbytes / 2**20,
        seconds=dm.bake_seconds,
        threads=THREADS,
        **more,
    )
    print(f"\n{label} bake: {hf.shape[1]}x{hf.shape[0]} height map -> {W}x{H}x{D} uint8, "
          f"{dm.nbytes / 2**20:.2f} MiB, {dm.bake_seconds:.2f} s")


def test_bake_euclidean(benchmark, smoke, bricks):
    benchmark.group = "bake/default"
    dm = benchmark.pedantic(bake_euclidean, args=(bricks,), kwargs=dict(num_threads=THREADS), rounds=1, iterations=1)
    assert dm.kind == "euclidean" and dm.extra["read"] == "nearest"
    _record(benchmark, smoke, bricks, dm, "euclidean")


def test_bake_bin(benchmark, smoke, bricks, bench_bin):
    benchmark.group = "bake/default"
    axis = bench_bin.axis
    dm = benchmark.pedantic(bake_cone, args=(bricks, axis, bench_bin.half_angle),
                            kwargs=dict(num_threads=THREADS), rounds=1, iterations=1)
    assert dm.kind == "cone" and dm.extra["half_angle"] == BIN_ANGLE
    np.testing.assert_allclose(dm.extra["axis"], axis / np.linalg.norm(axis))
    gain = dm.extra["mean_over_euclidean"]
    assert gain >= 1.0  # a bin map is the Euclidean map or more, voxel by voxel
    _record(benchmark, smoke, bricks, dm, "bin", axis=[float(x) for x in axis], half_angle=BIN_ANGLE,
            mean_over_euclidean=gain)
    print(f"  axis {np.round(axis, 4).tolist()}, {BIN_ANGLE:g} degrees; mean distance over the Euclidean map's "
          f"{gain:.3f}")
