"""Whole frames of the bench view, per method: the stage medians and fragments per second.

The frame-time targets (``docs/performance.md``, "Targets": ``offset-limited``, ``layered-32``,
``donnelly-16``, ``exact``, and the overhead of a frame outside its parallax stage) are measured
here, against the llvmpipe anchors (``docs/anchors/llvmpipe.toml``).  One benchmark per method at
its default parameters (``layered``: 32 layers, linear refinement), rendered through the
pipeline exactly as ``raster render scenes/bench.toml --method M --threads 2`` renders it, plus one
that alternates 1- and 2-thread frames of ``offset`` and ``layered`` (their speed-up).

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
METHODS = ("offset", "layered", "donnelly", "refined", "exact")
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
    """1 -> 2 threads on the whole frame, measured alternately (a drifting load hits both alike)."""
    one, two = _pipeline(method, 1, smoke), _pipeline(method, 2, smoke)
    one.render(), two.render()
    rounds = 1 if smoke else ROUNDS
    t1, t2 = [], []

    def both():
        t1.append(one.render().timings["total"])
        t2.append(two.render().timings["total"])

    benchmark.group = "frame/threads"
    benchmark.pedantic(both, rounds=rounds, iterations=1, warmup_rounds=0)
    speedup = float(np.median(t1) / np.median(t2))
    benchmark.extra_info.update(method=method, smoke=smoke, one_thread_ms=float(np.median(t1)),
                                two_threads_ms=float(np.median(t2)), speedup=speedup)
    print(f"\n{method:<9} 1 thread {np.median(t1):6.1f} ms, 2 threads {np.median(t2):6.1f} ms: {speedup:.2f}x")
    assert speedup > 0
