"""Refined over Donnelly at equal tolerance, per bundled height map: what the refined maps save.

Every method traces the same bench-view rays (``bench_view.bench_rays``) with the same
map-independent stop (``stop = "adaptive"``: finish steps until the ray is within 0.25 texel of the
surface, ``parallax/methods/donnelly.py``) through the same kernel; only the maps differ:

* ``donnelly``: the Euclidean map;
* ``refined`` (``omega = "auto"``, the default): the direction bins (10 degrees) that cover the rays,
  each ray reading its bin's map (the Euclidean map outside every bin); how many bins, and their
  memory and bake time, go into ``extra_info``;
* ``refined`` with ``omega = "hemisphere"``: the paper's map over every direction up to 70 degrees.

Recorded (``extra_info``, and printed): mean iterations and mean fetches (map + height) of each,
the two refined over Donnelly ratios of both — measurements, not targets —, the mean hit error
against ``exact`` and the overshoot rate (a hit more than 0.5 texel beyond the exact first hit).
Asserted: no overshoot for these safe maps, and every ray stops before the step cap.  The timed
call is the ``omega = "auto"`` trace (maps baked or loaded beforehand).

Full run (``--benchmark-enable``): every bundled height map at full resolution and the bench depth,
maps at the default resolution policy (``map_size = "auto"``, uint8), 100 000 rays.
``--benchmark-disable`` (the default): maps downsampled to 64 x 64, 5 000 rays (a smoke test).

    python -m pytest benchmarks/test_refined_ratio.py --benchmark-enable -s
"""


import numpy as np
import pytest

import parallax
from bench_view import DEPTH, HEIGHT_MAPS, TEXTURES, bench_rays, load_heights
from renderer.tradeoff import hit_errors

THREADS = 2
TOLERANCE = 0.25
#: The most finish steps a ray may take; every ray must stop before.
CAP = 4096


def _stats(r, ex, hf) -> dict:
    """Cost and accuracy of one trace against ``exact``'s (``ex``)."""
    err, over = hit_errors(r, ex, hf.texel_scale, hf.depth)
    return {
        "iterations": float(r.iterations.mean()),
        "iterations_max": int(r.iterations.max()),
        "fetches": float(r.fetches.mean()),
        "hit_error": float(err.mean()),
        "overshoot_rate": float(over.mean()),
    }


def _report(name, rays_n, info, stats) -> str:
    lines = [f"\n{name} ({rays_n} rays, maps {info['map_size']} {info['storage']}, E {info['euclidean_mib']:.2f} MiB; "
             f"{info['bins']} bins, {info['bins_mib']:.2f} MiB, mean bin/E {info['bins_mean_over_euclidean']:.3f}; "
             f"paper's map/E {info['hemisphere_mean_over_euclidean']:.3f})"]
    for key, s in stats.items():
        lines.append(f"  {key:10s} iterations {s['iterations']:7.3f} (max {s['iterations_max']:4d})  fetches "
                     f"{s['fetches']:7.3f}  hit error {s['hit_error']:6.3f} texel  overshoot {100 * s['overshoot_rate']:.2f} %")
    lines.append(f"  over donnelly: refined iterations {info['refined_over_donnelly_iterations']:.3f}, fetches "
                 f"{info['refined_over_donnelly_fetches']:.3f}; hemisphere iterations "
                 f"{info['hemisphere_over_donnelly_iterations']:.3f}, fetches {info['hemisphere_over_donnelly_fetches']:.3f}")
    return "\n".join(lines)


@pytest.mark.parametrize("name", sorted(HEIGHT_MAPS))
def test_refined_over_donnelly(benchmark, smoke, name):
    rel, invert = HEIGHT_MAPS[name]
    heights = load_heights(TEXTURES / rel, invert, smoke)
    rays_n = 5_000 if smoke else 100_000
    hf = parallax.HeightField(heights, DEPTH, name=name)
    uv0, view = bench_rays(rays_n)
    common = dict(stop="adaptive", iterations=CAP, tolerance=TOLERANCE)
    methods = {
        "donnelly": parallax.get("donnelly", **common),
        "refined": parallax.get("refined", **common),
        "hemisphere": parallax.get("refined", omega="hemisphere", **common),
    }
    ex = parallax.get("exact").trace(hf, uv0, view, num_threads=THREADS)
    # Each trace bakes (or loads) its maps first; the bins are those that cover these rays.
    res = {key: m.trace(hf, uv0, view, num_threads=THREADS) for key, m in methods.items()}
    refined = methods["refined"]
    bins = refined.bins_for(view)
    bin_maps = [refined.bin_map(hf, b.axis, b.half_angle) for b in bins]
    e_map = methods["donnelly"].euclidean_map(hf)
    paper_map = methods["hemisphere"].refined_map(hf)

    benchmark.group = "rays/refined-vs-donnelly"
    timed = benchmark.pedantic(refined.trace, args=(hf, uv0, view), kwargs=dict(num_threads=THREADS),
                               rounds=1 if smoke else 3, iterations=1)
    np.testing.assert_array_equal(timed.iterations, res["refined"].iterations)  # deterministic

    stats = {key: _stats(r, ex, hf) for key, r in res.items()}
    d = stats["donnelly"]
    info = {
        "height_map": name,
        "smoke": bool(smoke),
        "rays": rays_n,
        "tolerance_texels": TOLERANCE,
        "map_size": list(e_map.shape[::-1]),
        "storage": str(e_map.values.dtype),
        "euclidean_mib": e_map.nbytes / 2**20,
        "bins": len(bins),
        "bins_mib": sum(m.nbytes for m in bin_maps) / 2**20,
        "bins_bake_seconds": sum(m.bake_seconds for m in bin_maps),
        "bins_mean_over_euclidean": (float(np.mean([m.extra["mean_over_euclidean"] for m in bin_maps]))
                                     if bin_maps else 1.0),
        "hemisphere_mean_over_euclidean": float(paper_map.extra.get("mean_over_euclidean", float("nan"))),
        "refined_over_donnelly_iterations": stats["refined"]["iterations"] / d["iterations"],
        "refined_over_donnelly_fetches": stats["refined"]["fetches"] / d["fetches"],
        "hemisphere_over_donnelly_iterations": stats["hemisphere"]["iterations"] / d["iterations"],
        "hemisphere_over_donnelly_fetches": stats["hemisphere"]["fetches"] / d["fetches"],
        "rays_refined_no_more_iterations": float(np.mean(res["refined"].iterations <= res["donnelly"].iterations)),
        **{f"{key}_{k}": v for key, s in stats.items() for k, v in s.items()},
    }
    benchmark.extra_info.update(info)
    print(_report(name, rays_n, info, stats))
    assert bins and len(bins) <= refined.params.max_bins  # descending bench rays: at least one bin
    for key, s in stats.items():
        assert s["overshoot_rate"] == 0.0, key  # safe maps never step past the first hit
        assert s["iterations_max"] < CAP, key  # every ray stopped on its own
