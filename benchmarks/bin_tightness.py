"""How close a bin map's safe values come to the most any safe bin map could store.

A bin map (``parallax/bakers/cone.py``) stores per voxel box ``C`` a lower bound ``L(C)`` of the
free distance of every ray ``X + s d`` with ``X`` in ``C`` and ``d`` in the bin's cone ``K``.  The
tracer only ever stands at points it reached along its own direction, so no safe map could store
more than

    F(C) = min over X in C, d in K, X reachable from the top along d, of the free distance from X along d

(the paper's restriction to rays that reach the point unblocked, over the bin's cone).  This script
estimates ``F`` by brute force and prints the stored values against it, per bin: on sampled voxels
(free, below the top layers), ``X`` on a 4 x 4 x 4 grid of the box (faces and corners included)
and ``d`` the axis, 8 directions at half the half-angle and 16 on the rim; each ray is traced from
the top by ``exact`` (so the free distance is that of the bilinear surface, and a point the ray does
not reach is left out).  A sampled minimum can only be larger than the true one, so
``stored / brute`` is a *lower* bound of the construction's tightness ``stored / F``.

Why the figure matters: over flat ground at ``h`` below the ray, a map value ``L`` takes a ray at
``phi`` from the normal to ``h (1 - (L / h) cos phi)``.  Donnelly's ``L = h`` keeps ``1 - cos phi``
of the height per step (0.45 at 57 degrees); a bin of +-10 degrees around that direction could store
``h / cos(phi - 10)`` and keep 0.20 — half the steps — but at 75 % of it, 0.40: an eighth fewer.
The bins' gain is a difference of two nearly equal numbers, so a bound's slack costs it most.

    python benchmarks/bin_tightness.py bricks_ambientcg --voxels 400
"""

from __future__ import annotations

import argparse
import math

import numpy as np

import parallax
from bench_view import DEPTH, HEIGHT_MAPS, TEXTURES, bench_rays, load_heights

#: Points per axis of a voxel box, and directions of a cone (the axis, a ring at half the
#: half-angle, the rim).
BOX_POINTS = 4
HALF_RING, RIM = 8, 16


def cone_directions(axis, half_angle_deg: float) -> np.ndarray:
    """(1 + HALF_RING + RIM, 3) unit directions of the cone: its axis, a ring at half its half-angle
    and its rim."""
    a = np.asarray(axis, dtype=np.float64)
    a = a / np.linalg.norm(a)
    p1 = np.cross(a, [0.0, 0.0, 1.0])
    p1 = p1 / np.linalg.norm(p1) if np.linalg.norm(p1) > 1e-9 else np.array([1.0, 0.0, 0.0])
    p2 = np.cross(a, p1)
    theta = math.radians(half_angle_deg)
    out = [a]
    for frac, n in ((0.5, HALF_RING), (1.0, RIM)):
        for k in range(n):
            phi = 2.0 * math.pi * k / n
            out.append(math.cos(frac * theta) * a + math.sin(frac * theta) * (math.cos(phi) * p1 + math.sin(phi) * p2))
    return np.array(out)


def brute_free_distance(heightfield, voxels: np.ndarray, shape, directions: np.ndarray, cap: float,
                        num_threads: int = 2) -> np.ndarray:
    """The sampled ``F`` (texture units, at most ``cap``) of each voxel ``(k, j, i)`` of a map of
    ``shape`` ``(D, H, W)``: the least free distance over the box's grid points and ``directions``,
    among the rays that reach the point from the top; ``inf`` where none does."""
    D, H, W = shape
    g = np.linspace(0.0, 1.0, BOX_POINTS)
    offsets = np.stack(np.meshgrid(g, g, g, indexing="ij"), -1).reshape(-1, 3)
    points = (voxels[:, None, ::-1] + offsets[None]) / np.array([W, H, D])  # (N, P, 3): (u, v, w)
    p = np.repeat(points.reshape(-1, 3), len(directions), axis=0)
    d = np.tile(directions, (points.shape[0] * points.shape[1], 1))
    dw = d[:, 2] / heightfield.depth  # w per unit length along the ray
    t_point = (1.0 - p[:, 2]) / -dw  # from the top (w = 1) to the point
    entry = p[:, :2] - t_point[:, None] * d[:, :2]
    hit = parallax.get("exact").trace(heightfield, entry, d, num_threads=num_threads)
    free = hit.t - t_point
    free = np.where(free >= -1e-9, np.maximum(free, 0.0), np.inf)  # a point not reached: left out
    return np.minimum(free.reshape(len(voxels), -1).min(axis=1), cap)


#: Bands of the Euclidean distance (texels) over which :func:`tightness` pools its voxels.
CLEARANCE_BANDS = ((0.0, 2.0), (2.0, 4.0), (4.0, 8.0), (8.0, math.inf))


def tightness(heightfield, bins: int = 13, voxels: int = 400, seed: int = 0, num_threads: int = 2):
    """Per bin of ``refined``'s default bins for the bench view (the ``bins`` most populous):
    ``(bin, axis angle from the normal (deg), mean stored / E, mean brute / E, mean and median stored /
    brute, voxels)`` on ``voxels`` random free voxels below the two top layers; and, pooled over the
    bins, per band of :data:`CLEARANCE_BANDS` (the voxel's ``E`` in texels): ``(band, voxels, mean
    stored / brute)``."""
    refined = parallax.get("refined")
    _, view = bench_rays(None)
    e = parallax.get("donnelly").euclidean_map(heightfield)
    E = e.distances()
    D = E.shape[0]
    candidates = np.argwhere((E > 0) & (np.arange(D)[:, None, None] < D - 2))
    rng = np.random.default_rng(seed)
    rows, pooled = [], []
    for b in refined.bins_for(view)[:bins]:
        stored = refined.bin_map(heightfield, b.axis, b.half_angle).distances()
        pick = candidates[rng.choice(len(candidates), min(voxels, len(candidates)), replace=False)]
        cap = 16.0 * heightfield.depth  # the bins' value range (parallax.bakers.cone.MAX_VALUE_DEPTHS)
        brute = brute_free_distance(heightfield, pick, E.shape, cone_directions(b.axis, b.half_angle), cap, num_threads)
        ok = np.isfinite(brute) & (brute > 0)
        at = tuple(pick[ok].T)
        s, ev, bf = stored[at], E[at], brute[ok]
        angle = math.degrees(math.acos(-float(np.asarray(b.axis)[2])))
        rows.append((tuple(b), angle, float(np.mean(s / ev)), float(np.mean(bf / ev)), float(np.mean(s / bf)),
                     float(np.median(s / bf)), int(ok.sum())))
        pooled.append(np.column_stack([ev * heightfield.texel_scale, s / bf]))
    pooled = np.concatenate(pooled) if pooled else np.zeros((0, 2))
    bands = []
    for lo, hi in CLEARANCE_BANDS:
        m = (pooled[:, 0] >= lo) & (pooled[:, 0] < hi)
        bands.append(((lo, hi), int(m.sum()), float(pooled[m, 1].mean()) if m.any() else math.nan))
    return rows, bands


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("height_map", nargs="?", default="bricks_ambientcg", choices=sorted(HEIGHT_MAPS))
    parser.add_argument("--bins", type=int, default=13, help="the most populous bins measured")
    parser.add_argument("--voxels", type=int, default=400, help="random free voxels per bin")
    parser.add_argument("--threads", type=int, default=2)
    a = parser.parse_args(argv)
    rel, invert = HEIGHT_MAPS[a.height_map]
    hf = parallax.HeightField(load_heights(TEXTURES / rel, invert, False), DEPTH, name=a.height_map)
    print(f"{a.height_map}: stored bin values against the sampled most any safe bin map could store")
    print("bin              axis    stored/E  brute/E  stored/brute (median)  voxels")
    rows, bands = tightness(hf, a.bins, a.voxels, num_threads=a.threads)
    for b, angle, se, be, sb, sbm, n in rows:
        print(f"{str(b):16s} {angle:5.1f}   {se:7.2f}  {be:7.2f}   {sb:6.3f} ({sbm:5.3f})        {n}")
    print("by the voxel's E (texels): " + ", ".join(f"{lo:g}-{hi:g}: {r:.3f} ({n})" for (lo, hi), n, r in bands))


if __name__ == "__main__":
    main()
