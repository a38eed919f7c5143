"""``cone`` and ``relaxed_cone`` on the bench view: accuracy, cost, safety and bake time.

Full run (``--benchmark-enable``): the bench view's 709k rays (``bench_view.bench_rays(None)``) over
Bricks076C at full resolution (1024 x 1024) and the bench depth, 2 threads; the rays go to the kernel
as ``resolve`` hands them (float32) and the kernel alone is timed (``run``: the parallax stage's
work, median of 7 after a warm-up; maps baked beforehand, their bake timed separately, uncached).
Printed per method setting: mean and 95th-percentile hit error against ``exact`` (texels), mean
iterations and fetches, overshoot count (a hit more than 0.5 texel beyond the exact one), kernel
time and its ratio to ``layered``'s at its defaults (32 layers, POM), timed in the same rounds: the
methods take turns, one run each per round, so a load that comes and goes on a shared machine
falls on all of them alike.  ``--benchmark-disable`` (the default): the map downsampled to 64 x 64 and 4 000 rays, a
smoke test.

    python -m pytest benchmarks/test_cone_bench.py --benchmark-enable -s
"""

import math
import os
import time

import numpy as np

import parallax
from bench_view import BRICKS_HEIGHT, DEPTH, bench_rays, load_heights
from parallax import RayBuffers
from parallax.bakers.cone_step import bake_cone_step

THREADS = 2
SETTINGS = [
    ("layered", {}),  # the reference of the time ratios
    ("relaxed_cone", {}),
    ("relaxed_cone", {"binary_steps": 1}),
    ("relaxed_cone", {"iterations": 16, "binary_steps": 6}),  # the defaults before 2026-12-16
    ("cone", {}),
    ("cone", {"iterations": 32, "finish": 0}),
    ("cone", {"safe": False, "iterations": 16, "finish": 0}),
]


def _kernel_ms(methods, hf, uv32, view32, repeat):
    """Median kernel ms of each method, the methods taking turns (one run each per round)."""
    prepared = [m.prepared(hf) for m in methods]
    times = [[] for _ in methods]
    for k in range(repeat + 1):
        for m, prep, ts in zip(methods, prepared, times):
            rays = RayBuffers.allocate(uv32, view32)
            t0 = time.perf_counter()
            m.run(prep, hf, rays, THREADS)
            if k:
                ts.append(time.perf_counter() - t0)
    return [1000.0 * float(np.median(ts)) for ts in times]


def test_cone_methods_on_the_bench_view(benchmark, smoke, tmp_path, monkeypatch):
    monkeypatch.setenv("RASTER_CACHE_DIR", str(tmp_path))
    heights = load_heights(BRICKS_HEIGHT, smoke=smoke)
    hf = parallax.HeightField(heights, DEPTH, name="Bricks076C")
    uv0, view = bench_rays(4_000 if smoke else None)
    repeat = 1 if smoke else 7
    bakes = {c: bake_cone_step(hf, c, num_threads=THREADS).bake_seconds for c in ("conservative", "relaxed", "dummer")}
    ex = parallax.get("exact").trace(hf, uv0, view, num_threads=THREADS)
    ts = hf.texel_scale
    scale = np.array([ts, ts, ts * hf.depth])
    lines = [f"\nBricks076C {hf.shape[1]}x{hf.shape[0]}, {len(uv0)} rays, {THREADS} threads; bakes (s): "
             + ", ".join(f"{k} {v:.2f}" for k, v in bakes.items())]
    runs = {}
    methods = [parallax.get(name, **kw) for name, kw in SETTINGS]
    for (name, kw), m in zip(SETTINGS, methods):
        res = m.trace(hf, uv0, view, num_threads=THREADS)
        err = np.linalg.norm((res.point() - ex.point()) * scale, axis=1)
        runs[f"{name} {kw}"] = {"error": float(err.mean()), "error_p95": float(np.percentile(err, 95)),
                                "iterations": float(res.iterations.mean()), "fetches": float(res.fetches.mean()),
                                "overshoot": int(np.sum((res.t - ex.t) * ts > 0.5))}
    kernel = _kernel_ms(methods, hf, uv0.astype(np.float32), view.astype(np.float32), repeat)
    for r, ms in zip(runs.values(), kernel):
        r["kernel_ms"] = ms
        r["kernel_vs_layered"] = ms / kernel[0]
    for key, r in runs.items():
        lines.append(f"  {key:48s} error {r['error']:6.3f} (p95 {r['error_p95']:6.3f})  iter {r['iterations']:6.2f}  "
                     f"fetches {r['fetches']:6.2f}  overshoot {r['overshoot']:6d}  kernel {r['kernel_ms']:7.1f} ms "
                     f"({r['kernel_vs_layered']:.2f}x layered)")
    lines.append(f"  load average {os.getloadavg()[0]:.2f}")
    benchmark.group = "rays/cones"
    benchmark.extra_info.update({"bakes_s": bakes, "runs": runs, "rays": len(uv0)})
    benchmark.pedantic(lambda: None, rounds=1, iterations=1)  # the figures are measured above
    print("\n".join(lines))
    for key, r in runs.items():
        assert math.isfinite(r["error"])
        if key.startswith("cone") and "'safe': False" not in key:
            assert r["overshoot"] == 0, key
