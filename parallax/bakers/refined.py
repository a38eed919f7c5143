"""The refined distance map ``R`` of Romanyuk, Dudnyk & Romanyuk (2017).

Definition (``docs/conventions.md``, "Distance maps"):
``R(P) = min over d in Omega that reach P unblocked of t_d(P)``, with ``t_d(P)`` the distance along ``d`` from ``P`` to the first hit and ``Omega`` the view directions
within ``max_angle`` of ``-N``.  Grid, units and voxel centres are those of the Euclidean map
(:mod:`parallax.bakers.euclidean`).

Directions
----------
A direction is described by its *slope* ``q = V.xy / (-V.z)``: the horizontal displacement per
unit of vertical (physical) drop.  ``Omega`` is the disc ``|q| <= Q = tan(max_angle)``.  The
``directions`` samples form a sunflower (Fibonacci) pattern that is uniform in that disc,
``q_n = Q sqrt(n / (N - 1)) (cos n phi, sin n phi)`` with the golden angle ``phi``: it contains the
normal (``n = 0``) and the rim (``n = N - 1``), and uniform density in ``q`` is what matters here,
because every error bound below grows with the slope difference ``|q' - q_n|``.  Each sample owns
its Voronoi cell in the disc; ``rho_n`` is the cell's covering radius (measured on a dense grid of
the disc plus that grid's half diagonal), so every ``q'`` in ``Omega`` is within ``rho_n`` of some
sample ``n``.

Algorithm (cost ~ voxels x directions)
--------------------------------------
For each direction one sweep over *digital lines* (``_refined_bake.pyx``): the line through a top
voxel shifted, per layer, by the direction's displacement rounded to whole voxels.  Lines of one
direction partition the voxels, so one pass per line gives every voxel its "reached" flag (a
running maximum from the top) and its distance to the next hit below (a short downward search).

Safety (``safe=True``): why a value never overstates
----------------------------------------------------
The argument is made for trilinear reads, which cover the nearest reads the tracer makes (the voxel
holding a point is one of the eight corners around it).  A trilinear read of ``R`` at a point ``X``
its own ray (unit direction ``d'``, slope in ``Omega``) reached unblocked steps safely if every
corner ``c`` of the cell around ``X`` stores at most ``t_{d'}(X)``, the distance along that very ray
to its first hit.  So the value at ``c``
must bound ``t_{d'}(X)`` for every ``X`` within one voxel of ``c`` per axis (``|X - c| <= diag``,
the voxel diagonal) and every ``d'`` whose slope lies within ``rho_n`` of a sample ``n`` credited
to ``c``; then ``|d' - d_n| <= a_n = rho_n / sqrt(1 + max(|q_n| - rho_n, 0)^2)`` (the map from slope
to unit vector shrinks distances by at least that factor).  Compare the ray ``X + t d'`` with the
sample line ``c + t d_n``: at equal ``t`` they are ``diag + t a_n`` apart, and the line's voxel
``c_m`` on layer ``m`` sits within ``2 hh`` (two roundings, ``hh`` half the horizontal voxel
diagonal) of ``c + t_m d_n``, ``t_m = |k - m| s_n``, ``s_n = dz sqrt(1 + |q_n|^2)`` the line's length
per layer.  Hence, with ``A = diag + 2 hh``:

* *reached, conservatively.*  If the ray reaches ``X``, its point at ``t_m`` back up the ray is free
  (or above the volume), so the distance from ``c_m`` into the solid is at most
  ``A + t_m a_n``.  The bake credits ``n`` to ``c`` when ``F_lb(c_m) <= A + t_m a_n`` for all
  layers ``m > k`` (``F_lb``: an EDT lower bound of the distance to free space) — every true reach
  passes (a superset; crediting more directions can only lower the minimum).
* *hit distance, from below.*  The first hit ``Y* = X + t* d'`` has a nearest line sample ``m*``
  (``|t_{m*} - t*| <= s_n / 2``), where ``E_lb(c_{m*}) <= A + s_n / 2 + (t_{m*} + s_n / 2) a_n``.
  The bake takes the first layer ``m_f <= k`` passing that test, so ``t_{m_f} <= t_{m*}`` and
  ``t* >= t_{m_f} - s_n / 2``: the stored value is ``max((k - m_f - 1/2) s_n, 0)``.

``R`` is not Lipschitz in space or direction, so these fattened tests (a neighbourhood of one voxel
and the direction's whole cell) replace the single margin that suffices for ``E``.  Finally the
stored value is ``max(R_lb, E)`` (``E`` the Euclidean box distance, :func:`.euclidean.box_distances`)
— both are safe lower bounds for a reached point, so their maximum is too, and ``R >= E`` holds
voxel by voxel.  The tracer reads safe maps nearest (the voxel box that holds its point), a subset
of the one-voxel neighbourhood this argument covers.  A voxel that no direction reaches stores
``E``: the argument above shows that no ray in ``Omega`` ever reads it (all eight corners
around a reached point are credited), and a ray outside ``Omega`` uses the Euclidean map, so any
safe value would do; ``E`` also keeps the map meaningful for tools that display it.  uint8 storage
rounds down (range ``depth * sqrt(1 + Q^2)``, the longest possible step: 2.9 depths at 70 degrees,
against ``E``'s one depth, so where ``R = E`` the refined map is stored more coarsely and, on the
bench view, costs 0.3-0.8 % more iterations than ``E``).

Clamp addressing: the bake runs on the clamped surface beyond the tile; a tracer point outside the
tile reads the Euclidean map (whose clamped reads stay safe there), see
``parallax/methods/_distance_trace.pyx``.

Deep reliefs (:func:`sweep_mode`): the lines leave the tile by up to ``depth * tan(max_angle)``, and
the bounds ``L``, ``F`` are needed on that band.  When the band and its EDT context would exceed
:data:`raster.limits.MAX_BAKE_DOMAIN_VOXELS`, ``repeat`` maps sweep the lines on the torus (offsets
modulo the tile; the surface, and so every distance, repeats), so the bounds are needed on the tile
alone; ``clamp`` maps keep a narrower EDT context when the lines' band still fits, and otherwise
store ``E`` (no sweep: safe, no gain; ``extra["sweep"]`` says which).  Bounds from a narrowed EDT
context stop at its width, so they stay lower bounds and every argument above holds.

The textbook construction (``safe=False``)
------------------------------------------
Centre flags (a voxel is solid when its centre is), a digital line is "reached" when every voxel on
it from the top down to and including ``c`` is free, ``t`` = the drop to the first solid voxel below
times the direction's secant, no neighbourhood, no direction cells; unreached free voxels store the
largest value (the paper's "nothing ever steps there"), solid ones 0, and the textbook Euclidean
map is a floor (``R >= E``, which line rounding could otherwise break).  It overstates distances
between voxels and between directions and is kept to show that (``test_overshoot.py``).
"""

from __future__ import annotations

import math
import time

import numpy as np
from tqdm import tqdm

from raster import limits
from raster.threads import resolve_threads

from .distance_map import STORAGES, DistanceMap, quantise

from .euclidean import CONSTRUCTION as EUCLIDEAN_CONSTRUCTION
from .euclidean import box_distances, check_relief, domain_voxels, edt_pad, map_grid, volume_bounds
from ._refined_bake import sweep_directions

__all__ = ["direction_samples", "bake_refined", "refined_params", "sweep_mode"]

GOLDEN_ANGLE = math.pi * (3.0 - math.sqrt(5.0))


def direction_samples(n: int, max_angle_deg: float, grid_points: int = 401):
    """``(q, rho)``: ``n`` sunflower slopes ``q`` (n, 2) in the disc ``|q| <= tan(max_angle)`` and
    each one's covering radius ``rho`` (n,) (see the module docstring)."""
    from scipy.spatial import cKDTree

    Q = math.tan(math.radians(max_angle_deg))
    idx = np.arange(n, dtype=np.float64)
    r = Q * np.sqrt(idx / max(n - 1, 1))
    a = idx * GOLDEN_ANGLE
    q = np.column_stack([r * np.cos(a), r * np.sin(a)])
    # Dense test points: a square grid clipped to the disc, plus the rim.
    g = np.linspace(-Q, Q, grid_points)
    spacing = g[1] - g[0] if grid_points > 1 else Q
    X, Y = np.meshgrid(g, g)
    pts = np.column_stack([X.ravel(), Y.ravel()])
    pts = pts[np.hypot(pts[:, 0], pts[:, 1]) <= Q]
    rim = np.linspace(0, 2 * math.pi, 8 * grid_points, endpoint=False)
    pts = np.vstack([pts, Q * np.column_stack([np.cos(rim), np.sin(rim)])])
    dist, owner = cKDTree(q).query(pts)
    rho = np.zeros(n)
    np.maximum.at(rho, owner, dist)
    rho += spacing / math.sqrt(2.0)
    return q, rho


def sweep_mode(grid, pad: int, addressing: str) -> str:
    """How the bake sweeps the direction lines, from the band ``pad`` they leave the tile by:

    * ``"padded"``: the bounds on the tile and that band, the band's EDT context around it, within
      :data:`raster.limits.MAX_BAKE_DOMAIN_VOXELS` (every relief up to a few tenths of the tile
      deep);
    * ``"wrapped"`` (``repeat``, beyond that budget): the lines run on the torus, their offsets
      taken modulo the tile, so the bounds are needed on the tile alone (the surface repeats, so
      does every distance);
    * ``"euclidean"`` (``clamp``, beyond it): no sweep; the map is its Euclidean floor ``E`` (safe,
      no gain), since the lines' band would not fit.
    """
    if domain_voxels(grid, pad + edt_pad(grid)) <= limits.MAX_BAKE_DOMAIN_VOXELS:
        return "padded"
    if addressing == "repeat":
        return "wrapped"
    return "padded" if domain_voxels(grid, pad + 1) <= limits.MAX_BAKE_DOMAIN_VOXELS else "euclidean"


def refined_params(map_size, storage: str, safe: bool, directions: int, max_angle: float) -> dict:
    key = {
        "map_size": list(map_size),
        "storage": storage,
        "safe": bool(safe),
        "directions": int(directions),
        "max_angle": float(max_angle),
    }
    if safe:  # the safe map is max(R_lb, E): a new construction of E is a new map
        key["euclidean_construction"] = EUCLIDEAN_CONSTRUCTION
    return key


def bake_refined(
    heightfield,
    map_size="auto",
    storage: str = "uint8",
    safe: bool = True,
    directions: int = 64,
    max_angle: float = 70.0,
    num_threads: int | None = None,
    progress: bool | None = None,
) -> DistanceMap:
    """Bake ``R`` (see the module docstring); ``map_size`` is ``(W, H, D)``, ``max_angle`` degrees.

    ``progress=None`` shows a tqdm bar only on a terminal.  Identical results for any thread count.
    """
    if storage not in STORAGES:
        raise ValueError(f"storage must be one of {STORAGES}, got {storage!r}")
    if not (0.0 <= max_angle < 90.0):
        raise ValueError(f"max_angle must be in [0, 90) degrees, got {max_angle!r}")
    if not directions >= 1:
        raise ValueError(f"directions must be >= 1, got {directions!r}")
    if directions > limits.MAX_DIRECTIONS:
        raise ValueError(limits.limit_error("directions", directions, "MAX_DIRECTIONS", limits.MAX_DIRECTIONS))
    check_relief(heightfield)
    threads = resolve_threads(num_threads)
    start = time.perf_counter()
    grid = map_grid(heightfield, map_size)
    lines = _direction_lines(grid, directions, max_angle, heightfield.addressing)
    sweep = lines["sweep"]
    floors = None if sweep == "euclidean" else _line_bounds(heightfield, grid, lines, safe)
    out = np.full((grid.D, grid.H, grid.W), np.inf, dtype=np.float32)
    if floors is not None:
        _sweep_lines(out, floors, lines, grid, threads, progress)
    Q = math.tan(math.radians(max_angle))
    value_range = float(heightfield.depth) * math.sqrt(1.0 + Q * Q)
    reached = float(np.isfinite(out).mean())
    out = out.astype(np.float64)
    dist, e_floor = _refined_distances(heightfield, grid, out, safe, sweep, value_range, floors, threads)
    del out
    values, scale = quantise(dist, storage, value_range)
    free = e_floor > 0
    return DistanceMap(
        values=values,
        kind="refined",
        params=refined_params((grid.W, grid.H, grid.D), storage, safe, directions, max_angle),
        scale=scale,
        bake_seconds=time.perf_counter() - start,
        heightfield_digest=heightfield.digest(),
        extra={
            "read": "nearest" if safe else "trilinear",
            "max_slope": Q,
            # diagnostics: voxels some direction reaches; free voxels where R exceeds E, and by how much
            "reached_fraction": reached,
            "above_euclidean_fraction": float((dist[free] > e_floor[free]).mean()) if free.any() else 0.0,
            "mean_over_euclidean": float(dist[free].mean() / e_floor[free].mean()) if free.any() else 1.0,
            **({} if sweep == "padded" else {"sweep": sweep}),
        },
    )


def _direction_lines(grid, directions: int, max_angle: float, addressing: str) -> dict:
    """The sampled directions and their digital lines: per direction and layer, the offsets
    ``dx, dy`` (voxels) of the line through the top layer, the band ``pad`` they need, the sweep
    mode (:func:`sweep_mode`), and the line length per layer ``step``."""
    W, H, D = grid.W, grid.H, grid.D
    q, rho = direction_samples(directions, max_angle)
    qn = np.hypot(q[:, 0], q[:, 1])
    drop = (D - 1 - np.arange(D)) * grid.dz  # vertical drop from the top layer to layer k
    dx = np.rint(drop[None, :] * q[:, 0:1] / grid.du).astype(np.int64)
    dy = np.rint(drop[None, :] * q[:, 1:2] / grid.dv).astype(np.int64)
    pad = int(max(np.abs(dx).max(), np.abs(dy).max()))
    sweep = sweep_mode(grid, pad, addressing)
    if sweep == "wrapped":  # lines on the torus: offsets modulo the tile, no band for them
        pad = 0
        dx, dy = dx % W, dy % H
    return {"directions": directions, "rho": rho, "qn": qn, "dx": dx.astype(np.int32), "dy": dy.astype(np.int32),
            "pad": pad, "sweep": sweep, "step": grid.dz * np.sqrt(1.0 + qn**2)}


def _line_bounds(heightfield, grid, lines: dict, safe: bool) -> dict:
    """What the sweep starts from: the bounds ``L`` (distance) and ``F`` (free length) per voxel of
    the padded domain, and the per-direction margins of the safe construction (zero for the
    textbook one, which also keeps its solid centres and centre distances for the finish)."""
    pad, directions, step = lines["pad"], lines["directions"], lines["step"]
    W, H = grid.W, grid.H
    if safe:
        # the bounds rounded toward zero to float32 (rounding must not raise a bound)
        b = volume_bounds(heightfield, grid, pad, safe=True, lower_float32=True)
        hh = 0.5 * math.hypot(grid.du, grid.dv)
        ang = lines["rho"] / np.sqrt(1.0 + np.maximum(lines["qn"] - lines["rho"], 0.0) ** 2)
        grow = step * ang
        a_reach = np.full(directions, grid.diag + 2.0 * hh)
        return {"L": b.pop("E_lb"), "F": b.pop("F_lb"), "grow": grow, "a_reach": a_reach,
                "a_hit": a_reach + 0.5 * step + 0.5 * grow, "reach_self": 0, "slack": 0.5}
    b = volume_bounds(heightfield, grid, pad, safe=False)
    solid = b.pop("solid_centres")
    zeros = np.zeros(directions)
    return {"L": np.ascontiguousarray(np.where(solid, 0.0, 1.0), dtype=np.float32),
            "F": np.ascontiguousarray(np.where(solid, 1.0, 0.0), dtype=np.float32),
            "grow": zeros, "a_reach": zeros, "a_hit": zeros, "reach_self": 1, "slack": 0.0,
            "solid_tile": solid[:, pad : pad + H, pad : pad + W].copy(),
            "e_tile": b.pop("E_centres")[:, pad : pad + H, pad : pad + W].copy()}


def _sweep_lines(out, floors: dict, lines: dict, grid, threads: int, progress) -> None:
    """Sweep every direction's lines over the bounds into ``out`` (float32, inf where no line
    reaches), a chunk of directions at a time behind a progress bar."""
    directions = lines["directions"]
    chunk = max(1, directions // 32)
    args = [np.ascontiguousarray(floors[k], dtype=np.float64) for k in ("grow", "a_reach", "a_hit")]
    args.append(np.ascontiguousarray(lines["step"], dtype=np.float64))
    L, F = floors.pop("L"), floors.pop("F")
    with tqdm(total=directions, desc=f"refined map {grid.W}x{grid.H}x{grid.D}", unit="dir",
              disable=None if progress is None else not progress, leave=False) as bar:
        for s0 in range(0, directions, chunk):
            s1 = min(directions, s0 + chunk)
            sweep_directions(L, F, out, lines["dx"], lines["dy"], *args, s0, s1, lines["pad"], floors["reach_self"],
                             floors["slack"], threads, lines["sweep"] == "wrapped")
            bar.update(s1 - s0)


def _refined_distances(heightfield, grid, out, safe: bool, sweep: str, value_range: float, floors, threads):
    """``(R, E)``: the swept distances with their floor (``R >= E``), and that floor: the safe
    map's exact box distances, or the textbook map's distances between centres."""
    if safe:
        e_safe = box_distances(heightfield, grid, threads)
        return np.where(np.isfinite(out), np.maximum(out, e_safe), e_safe), e_safe
    if sweep == "euclidean":
        e_tile = volume_bounds(heightfield, grid, 0, safe=False)["E_centres"]
        return e_tile.copy(), e_tile  # the textbook floor: no direction was swept
    e_tile = floors["e_tile"]
    dist = np.where(np.isfinite(out), out, value_range)
    dist[floors["solid_tile"]] = 0.0
    # R >= E holds for the continuous definition; on digital lines the rounding of the line's
    # offsets can make a drop look shorter than the distance between the centres, so restore it.
    return np.maximum(dist, e_tile), e_tile
