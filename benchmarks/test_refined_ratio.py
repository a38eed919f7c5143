"""Refined versus Donnelly: mean iterations at equal tolerance, per bundled height map.

Both methods trace the same rays with the same map-independent stop (the ray within 0.25 texel of
the surface, method.md §5) through the same kernel; only the map differs.  Full run: 100 000
bench-view rays, each bundled height map at full resolution and the bench depth, 256 x 256 x 16
maps, 256 directions over 70 degrees.  ``--benchmark-disable``: 5 000 rays, maps downsampled to
64 x 64 with "match" resolution, 64 directions (a smoke test).  The ratio, both means, and the
mean hit error and overshoot rate against ``exact`` go into ``extra_info`` and are printed, for the
safe maps and for the textbook (``safe=False``) ones.

    python -m pytest benchmarks/test_refined_ratio.py --benchmark-enable -s
"""

import tomllib
from pathlib import Path

import numpy as np
import pytest

import parallax
from bench_view import DEPTH, bench_rays
from parallax.heightfield import load_height_image

TEXTURES = Path(__file__).resolve().parent.parent / "scenes" / "textures"
#: name -> (file, invert): every bundled height map, from scenes/textures/height_maps.toml.
HEIGHT_MAPS = {name: (entry["file"], entry["invert"])
               for name, entry in tomllib.loads((TEXTURES / "height_maps.toml").read_text()).items()}
THREADS = 2
TOLERANCE = 0.25


def _downsample(h, n):
    fy, fx = h.shape[0] // n, h.shape[1] // n
    return h[: fy * n, : fx * n].reshape(n, fy, n, fx).mean(axis=(1, 3))


@pytest.mark.parametrize("safe", [True, False], ids=["safe", "textbook"])
@pytest.mark.parametrize("name", sorted(HEIGHT_MAPS))
def test_refined_over_donnelly_iterations(benchmark, request, name, safe):
    smoke = (request.config.getoption("benchmark_disable") and not request.config.getoption("benchmark_enable"))
    rel, invert = HEIGHT_MAPS[name]
    heights = load_height_image(TEXTURES / rel, invert=invert)
    if smoke:
        heights = _downsample(heights, 64)
        map_kw, rays_n, directions = dict(map_size="match"), 5_000, 64
    else:
        map_kw, rays_n, directions = dict(map_size=(256, 256, 16)), 100_000, 256
    hf = parallax.HeightField(heights, DEPTH, name=name)
    uv0, view = bench_rays(rays_n)
    common = dict(stop="adaptive", iterations=4096, tolerance=TOLERANCE, safe=safe, **map_kw)
    donnelly = parallax.get("donnelly", **common)
    refined = parallax.get("refined", directions=directions, max_angle=70.0, **common)
    donnelly.prepared(hf)
    refined.prepared(hf)
    d = donnelly.trace(hf, uv0, view, num_threads=THREADS)
    ex = parallax.get("exact").trace(hf, uv0, view, num_threads=THREADS)
    benchmark.group = "rays/refined-vs-donnelly"
    r = benchmark.pedantic(refined.trace, args=(hf, uv0, view), kwargs=dict(num_threads=THREADS), rounds=3 if not smoke else 1, iterations=1)
    ts = hf.texel_scale
    scale = np.array([ts, ts, ts * hf.depth])

    def err(res):
        return float(np.linalg.norm((res.point() - ex.point()) * scale, axis=1).mean())

    ratio = float(r.iterations.mean() / d.iterations.mean())
    over_d = float(np.mean((d.t - ex.t) * ts > 0.5))
    over_r = float(np.mean((r.t - ex.t) * ts > 0.5))
    fewer_or_equal = float(np.mean(r.iterations <= d.iterations))
    benchmark.extra_info.update(
        height_map=name,
        safe=safe,
        overshoot_rate_donnelly=over_d,
        overshoot_rate_refined=over_r,
        rays=rays_n,
        tolerance_texels=TOLERANCE,
        mean_iterations_donnelly=float(d.iterations.mean()),
        mean_iterations_refined=float(r.iterations.mean()),
        iteration_ratio=ratio,
        rays_refined_no_more=fewer_or_equal,
        mean_hit_error_donnelly=err(d),
        mean_hit_error_refined=err(r),
    )
    print(
        f"\n{name} ({'safe' if safe else 'textbook'}): refined/donnelly mean iterations {r.iterations.mean():.2f}/{d.iterations.mean():.2f}"
        f" = {ratio:.3f}; refined <= donnelly on {100 * fewer_or_equal:.1f} % of rays;"
        f" mean hit error {err(r):.2f} / {err(d):.2f} texels; overshoot {100 * over_r:.2f} / {100 * over_d:.2f} %"
    )
    if safe:
        assert fewer_or_equal >= 0.99
        assert over_r == 0.0 and over_d == 0.0
