"""The rasterizer on the bench view: a textured plane, albedo bilinear, no parallax.

Targets: ``raster-frame`` and ``raster-scaling`` (``docs/performance.md``, "Targets"); for scale,
llvmpipe renders this view with offset mapping, one extra height fetch per fragment, in the time
``docs/anchors/llvmpipe.toml`` records (``offset-limited``).  A frame is rasterize (uv) + bilinear
albedo + sRGB encode into an RGB8 framebuffer; writing the PNG is not part of it.  Measured
figures: ``docs/performance.md``, "The raster frame (bench view)".

Run for real: ``python -m pytest benchmarks/test_raster_bench.py --benchmark-only``.
"""

import pytest

import raster
from bench_view import BRICKS_ALBEDO, FOV_Y_DEG, HEIGHT, WIDTH, eye_target_up


@pytest.fixture(scope="module")
def bench_scene():
    eye, target, up = eye_target_up()
    camera = raster.Camera(eye=eye, target=target, up=up, fov_y=FOV_Y_DEG, aspect=WIDTH / HEIGHT)
    return raster.Mesh.plane(size=1.0), camera, raster.Texture.from_image(BRICKS_ALBEDO)


def render_frame(mesh, camera, albedo, threads):
    fragments = raster.rasterize(mesh, camera, WIDTH, HEIGHT, attributes=("uv",), num_threads=threads)
    # The unlit path: bilinear albedo encoded straight into the RGB8 frame (no colour buffer).
    return fragments, raster.albedo_to_srgb8(fragments, albedo, background=(0.0, 0.0, 0.0), num_threads=threads)


@pytest.mark.parametrize("threads", [1, 2])
def test_bench_view_textured_plane(benchmark, bench_scene, threads):
    mesh, camera, albedo = bench_scene
    benchmark.group = "raster/bench-view"
    fragments, image = benchmark.pedantic(render_frame, args=(mesh, camera, albedo, threads), rounds=20,
                                          warmup_rounds=2, iterations=1)
    assert fragments.count == 708848  # 76.9 % of the frame, as the bench view is defined
    assert image.shape == (HEIGHT, WIDTH, 3)
    benchmark.extra_info["fragments"] = fragments.count
    benchmark.extra_info["threads"] = threads
    if benchmark.stats is not None:
        median = benchmark.stats.stats.median
        benchmark.extra_info["ms_per_frame"] = 1e3 * median
        benchmark.extra_info["mfragments_per_s"] = fragments.count / median / 1e6


def test_raster_stage_alone(benchmark, bench_scene):
    """Rasterization only (uv and view vectors, the inputs every parallax method needs), 2 threads."""
    mesh, camera, _ = bench_scene
    benchmark.group = "raster/bench-view"
    fragments = benchmark.pedantic(raster.rasterize, args=(mesh, camera, WIDTH, HEIGHT),
                                   kwargs={"attributes": ("uv", "view"), "num_threads": 2}, rounds=20,
                                   warmup_rounds=2, iterations=1)
    assert fragments.view is not None
    benchmark.extra_info["fragments"] = fragments.count


def test_thread_scaling(benchmark, bench_scene):
    """1- and 2-thread frames measured in alternating blocks, so both see the same machine: the ratio
    of their medians is the 1 -> 2 thread speed-up of one run (target: ``raster-scaling``,
    ``docs/performance.md``).

    Each block renders ``BLOCK`` frames with one thread count and drops the first: a frame right
    after a switch pays for waking the second core and refilling its caches, which a renderer that
    keeps its thread count never does.  The dropped frames are reported too (``switch_ms``).
    """
    import time

    import numpy as np

    mesh, camera, albedo = bench_scene
    benchmark.group = "raster/bench-view"
    blocks, block = (12, 6) if benchmark.enabled else (1, 2)

    def alternate():
        times = {1: [], 2: []}
        first = {1: [], 2: []}
        for _ in range(blocks):
            for threads in (1, 2):
                for k in range(block):
                    t0 = time.perf_counter()
                    render_frame(mesh, camera, albedo, threads)
                    (first if k == 0 else times)[threads].append(time.perf_counter() - t0)
        return times, first

    fragments = render_frame(mesh, camera, albedo, 2)[0].count  # warm-up: the texture packs, buffers allocate
    times, first = benchmark.pedantic(alternate, rounds=1, iterations=1)
    one, two = float(np.median(times[1])), float(np.median(times[2]))
    # The fastest frames are the least disturbed by other tenants of the machine: their ratio is a
    # second, steadier estimate (the target is checked against the medians).
    best = float(np.min(times[1])) / float(np.min(times[2]))
    benchmark.extra_info.update(ms_1_thread=1e3 * one, ms_2_threads=1e3 * two, speedup=one / two,
                                speedup_of_fastest=best,
                                switch_ms_1_thread=1e3 * float(np.median(first[1])),
                                switch_ms_2_threads=1e3 * float(np.median(first[2])))
    print(f"\nbench view frame: 1 thread {1e3 * one:.2f} ms ({fragments / one / 1e6:.0f} Mfragments/s), "
          f"2 threads {1e3 * two:.2f} ms ({fragments / two / 1e6:.0f} Mfragments/s), speed-up {one / two:.2f}x "
          f"(fastest frames: {best:.2f}x; first frame after a switch: {1e3 * np.median(first[1]):.2f} / "
          f"{1e3 * np.median(first[2]):.2f} ms)")
    assert len(times[1]) == len(times[2]) == blocks * (block - 1)
