"""Whole frames of the bench view, per method: the stage medians and fragments per second.

The frame-time targets (``docs/performance.md``, "Targets": ``offset-limited``, ``layered-32``,
``donnelly-16``, ``donnelly-stage``, ``relaxed-cone-stage``, ``exact``, and the overhead of a frame
outside its parallax stage) are measured here, against the llvmpipe anchors (``docs/anchors/llvmpipe.toml``).  One benchmark per method at
its default parameters (``layered``: 32 layers, linear refinement), rendered through the
pipeline exactly as ``raster render scenes/bench.toml --method M --threads 2`` renders it, plus one
that alternates blocks of 1- and 2-thread frames of ``offset`` and ``layered`` (their speed-up).

``extra_info`` holds, per benchmark: the median of each stage over the timed frames (ms), the median
frame, the overhead (the frame minus its parallax stage: rasterization, albedo, composition and
bookkeeping) and fragments per second.  The smoke run (the configured ``--benchmark-disable``)
renders each frame once at 160 x 90, with each method's ``smoke_params``.  Measure, and print the table::

    python -m pytest benchmarks/test_frame_bench.py --benchmark-enable --benchmark-only -s
"""

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

from bench_view import scene_pipeline

SCENE = Path(__file__).resolve().parent.parent / "scenes" / "bench.toml"
METHODS = ("offset", "layered", "donnelly", "refined", "relaxed_cone", "cone", "exact")
ROUNDS = 15
THREADS = 2



@dataclass
class _Timed:
    timings: dict
    fragments: int


def _summary(runs) -> dict:
    stages = {name: float(np.median([r.timings[name] for r in runs])) for name in runs[0].timings}
    frame = stages["total"]
    return {"stages_ms": stages, "frame_ms": frame, "overhead_ms": frame - stages.get("parallax", 0.0),
            "fragments": int(runs[0].fragments), "fragments_per_s": runs[0].fragments / (frame / 1e3)}


def _pipeline(method, threads, smoke):
    """``scene_pipeline`` counting nothing, as ``raster render`` without ``--counters`` renders."""
    pipeline = scene_pipeline(SCENE, method, threads, smoke)
    pipeline.counting = False
    return pipeline


@pytest.mark.parametrize("method", METHODS)
def test_frame(benchmark, smoke, method):
    pipeline = _pipeline(method, THREADS, smoke)
    pipeline.render()
    runs = []

    def frame():
        # Keep the timings only: holding every frame's buffers would make each new frame allocate
        # (and the kernel zero) fresh memory, which a render loop does not do (measured: the
        # raster stage 4 ms -> 20-40 ms with 15 results held).
        r = pipeline.render()
        runs.append(_Timed(r.timings, r.fragments.count))

    benchmark.group = "frame/bench"
    benchmark.pedantic(frame, rounds=1 if smoke else ROUNDS, iterations=1, warmup_rounds=0)
    info = _summary(runs)
    benchmark.extra_info.update(method=method, threads=THREADS, smoke=smoke, **info)
    stages = "  ".join(f"{k} {v:.1f}" for k, v in info["stages_ms"].items() if k != "total")
    print(f"\n{method:<9} frame {info['frame_ms']:6.1f} ms  overhead {info['overhead_ms']:5.1f} ms  "
          f"{info['fragments_per_s'] / 1e6:5.1f} M fragments/s  |  {stages}")
    assert info["fragments"] > 0 and np.isfinite(info["frame_ms"])


@pytest.mark.parametrize("method", ("offset", "layered"))
def test_thread_scaling(benchmark, smoke, method):
    """1 -> 2 threads on the whole frame, measured alternately (a drifting load hits both alike), as
    ``test_raster_bench.test_thread_scaling`` measures the raster frame: blocks of ``BLOCK`` frames
    with one thread count, alternating, the first frame of each block dropped (and reported): a frame
    right after a switch pays for waking the second core and refilling its caches, which a renderer
    that keeps its thread count never does (2026-12-16: a 2-thread offset frame after 15 ms idle
    took 10.3 ms against 7.7-8.5 back to back).

    One pipeline renders both, its thread count switched between blocks: two pipelines would hold
    two copies of every texture and height map (20 MB for the bench view), and alternating between
    them measures the caches refilling (the 2-thread offset frame 9.2 ms instead of 7.2)."""
    pipeline = _pipeline(method, 2, smoke)
    pipeline.render()
    blocks, block = (1, 2) if smoke else (8, 6)
    times = {1: [], 2: []}
    first = {1: [], 2: []}

    def alternate():
        for _ in range(blocks):
            for threads in (1, 2):
                pipeline.num_threads = threads
                for k in range(block):
                    (first if k == 0 else times)[threads].append(pipeline.render().timings["total"])

    benchmark.group = "frame/threads"
    benchmark.pedantic(alternate, rounds=1, iterations=1, warmup_rounds=0)
    one, two = float(np.median(times[1])), float(np.median(times[2]))
    speedup = one / two
    benchmark.extra_info.update(method=method, smoke=smoke, one_thread_ms=one, two_threads_ms=two, speedup=speedup,
                                speedup_of_fastest=float(np.min(times[1]) / np.min(times[2])),
                                switch_ms_1_thread=float(np.median(first[1])),
                                switch_ms_2_threads=float(np.median(first[2])))
    print(f"\n{method:<9} 1 thread {one:6.1f} ms, 2 threads {two:6.1f} ms: {speedup:.2f}x "
          f"(fastest frames {np.min(times[1]) / np.min(times[2]):.2f}x; first frame after a switch "
          f"{np.median(first[1]):.1f} / {np.median(first[2]):.1f} ms)")
    assert speedup > 0
