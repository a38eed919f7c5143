"""The bin maps' tightness: stored values against the most any safe bin map could store
(``bin_tightness.py``, whose docstring gives the measure and why it decides the bins' gain).

Full run (``--benchmark-enable``): every bundled height map at full resolution and the bench depth,
the 13 default bins of the bench view, 400 random free voxels each; printed per bin, and the means
per map go into ``extra_info``.  Both runs first check the brute force itself on flat ground, where
the answer is known in closed form, and that the stored values never exceed it (they are safe).

    python -m pytest benchmarks/test_bin_tightness.py --benchmark-enable -s
"""

import math

import numpy as np
import pytest

import parallax
from bench_view import DEPTH, HEIGHT_MAPS, TEXTURES, bench_rays, load_heights
from bin_tightness import brute_free_distance, cone_directions, tightness


def test_brute_force_over_flat_ground_is_the_closed_form():
    """Over flat ground the least free distance from a voxel box along a cone is from the box's
    bottom along the cone's steepest direction: (z0 - floor) depth / cos(angle(axis) - half-angle).
    A stored bin value never exceeds it, and over flat ground the construction keeps most of it."""
    h = np.full((64, 64), 0.3)
    h[0, 0] = 0.31  # a relief (a flat map is traced as plain texture mapping, with no bake)
    hf = parallax.HeightField(h, 0.25)
    axis_angle, half = 50.0, 10.0
    axis = (math.sin(math.radians(axis_angle)), 0.0, -math.cos(math.radians(axis_angle)))
    refined = parallax.get("refined", omega="cone", axis=axis, bin_angle=half, map_size=(64, 64, 16),
                           storage="float32")
    stored = refined.bin_map(hf, axis, half).distances()
    D, H, W = stored.shape
    voxels = np.array([(k, j, i) for k in (6, 9, 12) for j in (20, 40) for i in (20, 40)])  # away from the bump
    brute = brute_free_distance(hf, voxels, stored.shape, cone_directions(axis, half), cap=16 * hf.depth, num_threads=1)
    z0 = voxels[:, 0] / D
    expected = (z0 - 0.3) * hf.depth / math.cos(math.radians(axis_angle - half))
    np.testing.assert_allclose(brute, expected, rtol=1e-6)
    s = stored[tuple(voxels.T)]
    assert np.all(s <= brute * (1 + 1e-9))
    assert np.mean(s / brute) > 0.85  # measured 0.9 and more over flat ground


@pytest.mark.parametrize("name", sorted(HEIGHT_MAPS))
def test_bin_tightness_on_the_bench_bins(benchmark, smoke, name):
    rel, invert = HEIGHT_MAPS[name]
    hf = parallax.HeightField(load_heights(TEXTURES / rel, invert, smoke), DEPTH, name=name)
    benchmark.group = "bins/tightness"
    benchmark.pedantic(lambda: None, rounds=1, iterations=1)  # the figures are measured below
    if smoke:  # a downsampled map, a small map of one bin: the path runs, the values stay safe
        refined = parallax.get("refined", map_size=[32, 32, 8])
        b = refined.bins_for(bench_rays(2000)[1])[0]
        stored = refined.bin_map(hf, b.axis, b.half_angle).distances()
        E = parallax.get("donnelly", map_size=[32, 32, 8]).euclidean_map(hf).distances()
        free = np.argwhere(E > 0)[::37][:40]
        brute = brute_free_distance(hf, free, stored.shape, cone_directions(b.axis, b.half_angle), 16 * hf.depth)
        reached = np.isfinite(brute)
        assert reached.any() and np.all(stored[tuple(free[reached].T)] <= brute[reached] * (1 + 1e-9))
        return
    rows, bands = tightness(hf, bins=13, voxels=400, num_threads=2)
    benchmark.extra_info.update({
        "height_map": name, "bins": len(rows),
        "stored_over_e": float(np.mean([r[2] for r in rows])), "brute_over_e": float(np.mean([r[3] for r in rows])),
        "stored_over_brute": float(np.mean([r[4] for r in rows])),
        "stored_over_brute_by_clearance": [[lo, hi, n, r] for (lo, hi), n, r in bands],
    })
    print(f"\n{name}: bin, axis angle, stored/E, brute/E, stored/brute (median), voxels")
    for b, angle, se, be, sb, sbm, n in rows:
        print(f"  {str(b):16s} {angle:5.1f}  {se:6.2f}  {be:6.2f}  {sb:6.3f} ({sbm:5.3f})  {n}")
    print(f"  mean stored/brute {benchmark.extra_info['stored_over_brute']:.3f}; by the voxel's E (texels): "
          + ", ".join(f"{lo:g}-{hi:g}: {r:.3f} ({n})" for (lo, hi), n, r in bands))
    assert all(r[4] <= 1.0 + 1e-9 for r in rows)  # safe maps never store more than the brute force finds
