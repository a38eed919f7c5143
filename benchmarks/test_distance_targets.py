"""The distance-map methods on the bench view: accuracy, cost and safety, per bundled height map.

The targets these figures are held against (``donnelly-16``, ``bins-iterations``) are stated in
``docs/performance.md`` ("Targets"); the recorded figures, with their date, commit and machine, in
``docs/performance.md`` ("Distance maps and their tracer").

Full run (``--benchmark-enable``): the bench view's 709k rays (``bench_view.bench_rays(None)``), each
bundled height map at full resolution and the bench depth, 2 threads; the rays go to the kernel as
``resolve`` hands them (float32), and the kernel alone is timed (``run``: the parallax stage's work;
maps baked beforehand, their bake time measured separately).  Printed per height map:

* ``donnelly`` at its defaults (16 map steps plus the finish): mean hit error against ``exact``, map
  and height fetches per ray, kernel time;
* equal accuracy (``stop = "adaptive"``, 0.25 texel): ``refined`` with the bins that cover the rays
  (how many, their memory and bake time) and ``refined`` with the paper's map, against ``donnelly``:
  mean iterations and fetches and their ratios, mean hit error, kernel time;
* ``refined`` (bins) at its fixed defaults, like ``donnelly``'s;
* bins of +-5 degrees (``NARROW_BIN_ANGLE``, up to 64 of them) at the same tolerance: their count,
  memory and ratios to ``donnelly``;
* the overshoot count (a hit more than 0.5 texel beyond the exact first hit) of every run, which
  must be 0, and the textbook map's for comparison.

``--benchmark-disable`` (the default): maps downsampled to 64 x 64, 4 000 rays, a smoke test.

    python -m pytest benchmarks/test_distance_targets.py --benchmark-enable -s
"""

import math
import time

import numpy as np
import pytest

import parallax
from bench_view import DEPTH, HEIGHT_MAPS, TEXTURES, bench_rays, load_heights
from parallax import RayBuffers

THREADS = 2
#: The narrower bins measured beside the default (``bin_angle`` 10): where ``bins-iterations`` is met.
NARROW_BIN_ANGLE = 5.0


def _kernel_ms(method, hf, uv32, view32, repeat):
    """Median wall time (ms) of the kernel on float32 rays, after one warm-up call."""
    prepared = method.prepared(hf)
    times = []
    for k in range(repeat + 1):
        rays = RayBuffers.allocate(uv32, view32)
        t0 = time.perf_counter()
        method.run(prepared, hf, rays, THREADS)
        if k:
            times.append(time.perf_counter() - t0)
    return 1000.0 * float(np.median(times))


def _measure(method, hf, uv0, view, ex, repeat) -> dict:
    """Accuracy against ``exact`` (``ex``), cost per ray and kernel time of one method on the rays."""
    ts = hf.texel_scale
    scale = np.array([ts, ts, ts * hf.depth])
    res = method.trace(hf, uv0, view, num_threads=THREADS)  # bakes (or loads) the maps first
    err = np.linalg.norm((res.point() - ex.point()) * scale, axis=1)
    return {
        "iterations": float(res.iterations.mean()),
        "map_fetches": float(res.map_fetches.mean()),
        "height_fetches": float(res.height_fetches.mean()),
        "fetches": float(res.fetches.mean()),
        "error": float(err.mean()),
        "error_p95": float(np.percentile(err, 95)),
        "overshoot": int(np.sum((res.t - ex.t) * ts > 0.5)),
        "kernel_ms": _kernel_ms(method, hf, uv0.astype(np.float32), view.astype(np.float32), repeat),
    }


def _maps_info(hf, view, donnelly, bins, paper) -> dict:
    """Size, memory and bake time of the maps the rays read: E, the bins that cover them, the paper's."""
    chosen = bins.bins_for(view)
    bin_maps = [bins.bin_map(hf, b.axis, b.half_angle) for b in chosen]
    e_map, paper_map = donnelly.euclidean_map(hf), paper.refined_map(hf)
    return {
        "map_size": list(e_map.shape[::-1]),
        "euclidean_MiB": e_map.nbytes / 2**20,
        "euclidean_bake_s": e_map.bake_seconds,
        "bins": len(chosen),
        "bins_MiB": sum(m.nbytes for m in bin_maps) / 2**20,
        "bins_bake_s": sum(m.bake_seconds for m in bin_maps),
        "bins_mean_over_euclidean": float(np.mean([m.extra["mean_over_euclidean"] for m in bin_maps])) if bin_maps else 1.0,
        "paper_bake_s": paper_map.bake_seconds,
        "paper_mean_over_euclidean": paper_map.extra["mean_over_euclidean"],
    }


def _report(name, rays, info, runs) -> str:
    lines = [f"\n{name} ({rays} rays, map {info['map_size']}, E {info['euclidean_MiB']:.1f} MiB baked in "
             f"{info['euclidean_bake_s']:.2f} s; {info['bins']} bins {info['bins_MiB']:.1f} MiB baked in "
             f"{info['bins_bake_s']:.1f} s, mean R/E {info['bins_mean_over_euclidean']:.2f}; paper's map R/E "
             f"{info['paper_mean_over_euclidean']:.3f}, baked in {info['paper_bake_s']:.1f} s)"]
    for key, r in runs.items():
        lines.append(f"  {key:24s} iter {r['iterations']:6.2f}  fetches {r['fetches']:6.2f} (map {r['map_fetches']:5.2f}, "
                     f"height {r['height_fetches']:5.2f})  error {r['error']:6.3f} (p95 {r['error_p95']:6.3f})  "
                     f"overshoot {r['overshoot']}  kernel {r['kernel_ms']:7.1f} ms")
    lines.append(f"  at equal tolerance: bins / donnelly iterations {info['bins_over_donnelly_iterations']:.3f}, fetches "
                 f"{info['bins_over_donnelly_fetches']:.3f}, kernel time {info['bins_over_donnelly_kernel_time']:.3f}; "
                 f"paper / donnelly iterations {info['paper_over_donnelly_iterations']:.3f}; textbook map overshoots "
                 f"on {info['textbook_overshoot']} rays")
    lines.append(f"  bins of +-{NARROW_BIN_ANGLE:g} deg ({info['narrow_bins']} bins, {info['narrow_bins_MiB']:.1f} MiB) / "
                 f"donnelly iterations {info['narrow_over_donnelly_iterations']:.3f}, fetches "
                 f"{info['narrow_over_donnelly_fetches']:.3f}")
    return "\n".join(lines)


@pytest.mark.parametrize("name", sorted(HEIGHT_MAPS))
def test_distance_methods_on_the_bench_view(benchmark, smoke, name):
    rel, invert = HEIGHT_MAPS[name]
    heights = load_heights(TEXTURES / rel, invert, smoke)
    hf = parallax.HeightField(heights, DEPTH, name=name)
    uv0, view = bench_rays(4_000 if smoke else None)
    repeat = 1 if smoke else 7
    ex = parallax.get("exact").trace(hf, uv0, view, num_threads=THREADS)
    adaptive = dict(stop="adaptive", iterations=256, tolerance=0.25)
    donnelly = parallax.get("donnelly")
    bins = parallax.get("refined", **adaptive)
    paper = parallax.get("refined", omega="hemisphere", **adaptive)
    narrow = parallax.get("refined", bin_angle=NARROW_BIN_ANGLE, max_bins=64, **adaptive)
    runs = {key: _measure(method, hf, uv0, view, ex, repeat) for key, method in (
        ("donnelly", donnelly), ("refined bins", parallax.get("refined")),
        ("donnelly adaptive", parallax.get("donnelly", **adaptive)), ("refined bins adaptive", bins),
        ("refined 5deg bins adaptive", narrow), ("refined paper adaptive", paper))}
    textbook = parallax.get("donnelly", safe=False, map_size=[256, 256, 16], finish=0).trace(hf, uv0, view,
                                                                                          num_threads=THREADS)
    d, rb, rp = runs["donnelly adaptive"], runs["refined bins adaptive"], runs["refined paper adaptive"]
    info = {
        "height_map": name,
        "rays": len(uv0),
        **_maps_info(hf, view, donnelly, bins, paper),
        "bins_over_donnelly_iterations": rb["iterations"] / d["iterations"],
        "bins_over_donnelly_fetches": rb["fetches"] / d["fetches"],
        "bins_over_donnelly_kernel_time": rb["kernel_ms"] / d["kernel_ms"],
        "narrow_bins": len(narrow.bins_for(view)),
        "narrow_bins_MiB": sum(narrow.bin_map(hf, b.axis, b.half_angle).nbytes for b in narrow.bins_for(view)) / 2**20,
        "narrow_over_donnelly_iterations": runs["refined 5deg bins adaptive"]["iterations"] / d["iterations"],
        "narrow_over_donnelly_fetches": runs["refined 5deg bins adaptive"]["fetches"] / d["fetches"],
        "paper_over_donnelly_iterations": rp["iterations"] / d["iterations"],
        "textbook_overshoot": int(np.sum((textbook.t - ex.t) * hf.texel_scale > 0.5)),
        "runs": runs,
    }
    benchmark.group = "rays/distance-targets"
    benchmark.extra_info.update(info)
    benchmark.pedantic(lambda: None, rounds=1, iterations=1)  # the figures are measured above
    print(_report(name, len(uv0), info, runs))
    for key, r in runs.items():
        assert r["overshoot"] == 0, key  # every safe map, both modes, finish included
        assert math.isfinite(r["error"])
