"""What accuracy costs in time: sweep every method's quality knob on one scene against ``exact``.

For a scene, :func:`run_sweep` renders the scene once with ``exact`` (the reference image) and traces
the frame's own rays exactly (the reference hits), then, for every point of every method's knob
(:func:`sweep_points`), measures

* **time**: the median of ``repeat`` full renders through :class:`~renderer.pipeline.Pipeline`
  (after one warm-up render that also loads or bakes the maps), ms per frame, ``threads`` threads,
  counting nothing (as ``raster render`` without ``--counters``); the parallax stage's own median
  too;
* **cost**: mean and 95th percentile, over covered pixels, of ``parallax/iterations`` and of the
  fetches (``parallax/height_fetches + parallax/map_fetches``) per fragment, from the counters of one
  more render (divided by ``supersampling**2``: the counters of a supersampled frame are summed per
  output pixel);
* **accuracy at ray level**: the frame's rays (the fragments' ``uv`` and tangent-space ``view``
  before parallax, from one rasterization of the scene's geometry with the pipeline's camera and
  frame size, ``uv_scale`` applied) are traced in float64 by the point's method and by ``exact``
  (:meth:`parallax.ParallaxMethod.trace`).  Hit error (texels) = distance between the two hit points
  ``(u, v, w)`` with ``u, v`` times ``texel_scale`` and ``w`` times ``depth * texel_scale``
  (``docs/conventions.md``, "Error measures"); mean and p95 over every ray (and the mean of the
  ``u, v`` part alone, the measure of the llvmpipe anchors, ``docs/anchors/llvmpipe.toml``).
  Overshoot rate = the fraction of rays whose exact ray hits and whose hit lies more than 0.5 texel
  beyond the exact first hit along the ray (``(t - t_exact) * texel_scale > 0.5``);
* **accuracy of the image**: PSNR (dB, over RGB) and SSIM (:func:`ssim`, on luminance) of the
  sRGB8 image against the ``exact`` render's, over the whole frame;
* **load**: the 1-minute load average when the point's measurement began (``load_avg``: the
  machine may be shared; points are measured with the methods round-robin,
  :func:`measurement_order`, so a drifting load does not favour one method's curve);
* **precomputation**: bake time (as recorded by the baker when the map was built, even when the map
  now comes from the on-disk cache) and map memory of the maps the frame reads: the Euclidean map,
  plus for ``refined`` the paper's map (``omega = "hemisphere"``), the one bin (``"cone"``) or the
  bins the frame's rays fall in (``"auto"``, :meth:`~parallax.methods.refined.RefinedParallax.bins_for`;
  a bin's recorded bake time leaves out the Euclidean box distances it starts from, counted once in
  the Euclidean map's); for another method, the arrays its prepared data holds.

Knobs (:func:`sweep_points`; each method declares its own, :meth:`parallax.ParallaxMethod.sweep`,
next to its parameters): ``layered`` ``max_layers`` 4...256 (``min_layers = max_layers / 4``,
the default's ratio 8:32) for each ``refine`` mode; ``donnelly`` and ``refined`` (``refined`` with
``omega = "auto"``: the direction bins that cover the frame's rays), on maps of the resolution
policy (``map_size = "auto"``, uint8):

* ``fixed``: ``iterations`` 1...64 map steps, then the default finish (at most 32 finish steps);
* ``fixed-nofinish``: ``iterations`` 16 and 64 with ``finish = 0``: pure sphere tracing, Donnelly's
  original loop on the new map;
* ``adaptive``: ``tolerance`` 4...0.1 texel with ``stop = "adaptive"`` (at most 256 finish steps);

``donnelly`` only, Donnelly's original (textbook, ``safe = false``) map at ``map_xy`` (default
256 x 256, Donnelly's) by 16 layers, kept to compare against a GPU port (it can overshoot: the
overshoot column shows by how much): ``textbook-fixed`` (``iterations`` 4, 16, 64, no finish) and
``textbook-adaptive`` (``tolerance`` 1 and 0.25, at most 256 steps); ``refined`` only, the paper's
map (``omega = "hemisphere"``, its defaults): ``hemisphere-fixed`` (16 map steps and the default
finish) and ``hemisphere-adaptive`` (tolerance 0.25, at most 256 steps).
``offset`` its two forms; ``exact`` one point.  A method that declares no sweep is measured at its
defaults.

Outputs (:func:`write_outputs`, all three or none): ``tradeoff.csv`` (one row per point,
:data:`COLUMNS`), ``tradeoff.png`` (error against time and against fetches, log axes, one curve
per method/mode, the Pareto front of error against time marked) and ``tradeoff.md`` (a Markdown
table).  Command line: ``raster tradeoff SCENE -o DIR``.
"""

from __future__ import annotations

import csv
import dataclasses
import io
import json
import math
import os
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from tqdm import tqdm

import parallax
from parallax.method import SweepPoint
from parallax.methods._distance_common import block_maxima_nbytes
from raster import rasterize
from raster.outputs import OutputSet

from .pipeline import Pipeline
from .scene import MethodSpec, SceneError, load_scene

__all__ = ["SweepPoint", "sweep_points", "run_sweep", "write_outputs", "reserve_outputs", "psnr", "ssim",
           "luminance", "pareto_front", "hit_errors", "frame_rays", "distance_maps_used", "COLUMNS", "SweepResult",
           "Reference", "reference", "exact_pipeline", "point_row", "mark_pareto", "method_names", "check_sweepable"]

#: CSV columns, in order.
COLUMNS = (
    "scene", "method", "mode", "knob", "value", "params",
    "ms_per_frame", "ms_min", "ms_max", "ms_parallax", "repeat", "threads", "rays",
    "iterations_mean", "iterations_p95", "fetches_mean", "fetches_p95",
    "height_fetches_mean", "map_fetches_mean",
    "hit_error_mean", "hit_error_p95", "uv_error_mean", "overshoot_rate", "miss_rate",
    "psnr_db", "ssim", "bake_seconds", "map_mib", "load_avg", "pareto",
)

def sweep_points(methods, quick: bool = False, map_xy=(256, 256)) -> list[SweepPoint]:
    """The points of each method's knob, as the method declares them
    (:meth:`parallax.ParallaxMethod.sweep`); ``quick``: at most two per curve.  ``map_xy``: texels
    per layer of the textbook maps (the other maps follow the resolution policy)."""
    return [point for m in methods for point in parallax.method_class(m).sweep(quick=quick, map_xy=map_xy)]


# -- image measures ---------------------------------------------------------------------------------
def luminance(image: np.ndarray) -> np.ndarray:
    """Rec. 709 luma ``0.2126 R + 0.7152 G + 0.0722 B`` of an ``(H, W, 3)`` image; 2-D input as is."""
    a = np.asarray(image, dtype=np.float64)
    if a.ndim == 2:
        return a
    return a[..., 0] * 0.2126 + a[..., 1] * 0.7152 + a[..., 2] * 0.0722


def psnr(image, reference, data_range: float = 1.0) -> float:
    """Peak signal-to-noise ratio in dB, ``10 log10(data_range^2 / MSE)`` over every sample; ``inf``
    for identical images."""
    a = np.asarray(image, dtype=np.float64)
    b = np.asarray(reference, dtype=np.float64)
    if a.shape != b.shape:
        raise ValueError(f"psnr: shapes differ: {a.shape} vs {b.shape}")
    mse = float(np.mean((a - b) ** 2))
    return math.inf if mse == 0.0 else 10.0 * math.log10(data_range ** 2 / mse)


def ssim(image, reference, data_range: float = 1.0, sigma: float = 1.5, k1: float = 0.01, k2: float = 0.03) -> float:
    """Mean structural similarity (Wang, Bovik, Sheikh, Simoncelli 2004) of two images' luminance.

    The standard form: local means, variances and covariance under a normalised gaussian window of
    ``sigma = 1.5`` pixels truncated to 11 x 11 (``scipy.ndimage.gaussian_filter``, ``truncate=3.5``),
    ``C1 = (k1 L)^2``, ``C2 = (k2 L)^2`` with ``L = data_range``,

        SSIM = (2 mu_x mu_y + C1)(2 s_xy + C2) / ((mu_x^2 + mu_y^2 + C1)(s_x^2 + s_y^2 + C2)),

    averaged over the pixels whose whole window lies inside the image (5-pixel border cropped, as
    Wang's reference code's ``valid`` filtering and scikit-image do); the whole image if it is
    smaller than a window.  RGB input is reduced to :func:`luminance` first.  Identical images give
    exactly 1.
    """
    from scipy.ndimage import gaussian_filter

    x = luminance(image)
    y = luminance(reference)
    if x.shape != y.shape:
        raise ValueError(f"ssim: shapes differ: {x.shape} vs {y.shape}")
    truncate = 3.5
    r = int(truncate * sigma + 0.5)  # window radius: 5 for sigma 1.5

    def blur(a):
        return gaussian_filter(a, sigma=sigma, truncate=truncate, mode="reflect")

    mx, my = blur(x), blur(y)
    sxx = blur(x * x) - mx * mx
    syy = blur(y * y) - my * my
    sxy = blur(x * y) - mx * my
    c1, c2 = (k1 * data_range) ** 2, (k2 * data_range) ** 2
    s = ((2 * mx * my + c1) * (2 * sxy + c2)) / ((mx * mx + my * my + c1) * (sxx + syy + c2))
    if s.shape[0] > 2 * r and s.shape[1] > 2 * r:
        s = s[r:-r, r:-r]
    return float(s.mean())


# -- ray-level accuracy -----------------------------------------------------------------------------
def hit_errors(result, reference, texel_scale: float, depth: float):
    """Per-ray hit error (texels) and overshoot flags of ``result`` against ``reference``.

    Both are :class:`parallax.TraceResult` of the same rays.  Error: the distance between the hit
    points with ``u, v`` times ``texel_scale`` and ``w`` times ``depth * texel_scale``.  Overshoot:
    the reference hits and ``result`` lies more than 0.5 texel beyond it along the ray.
    """
    du = (result.uv - reference.uv) * texel_scale
    dw = (result.w - reference.w) * depth * texel_scale
    error = np.sqrt(du[:, 0] ** 2 + du[:, 1] ** 2 + dw ** 2)
    overshoot = reference.hit & ((result.t - reference.t) * texel_scale > 0.5)
    return error, overshoot


@dataclass
class FrameRays:
    """The frame's rays of one parallax material: ``uv0`` (N, 2), ``view`` (N, 3) float64."""

    material: int
    heightfield: object
    uv0: np.ndarray
    view: np.ndarray


def frame_rays(pipeline) -> list[FrameRays]:
    """The rays the pipeline's frame traces, per parallax material, before parallax.

    One rasterization of every object (``uv``, ``view``, and ``object_id`` with several objects) with
    the pipeline's camera and frame size; ``uv_scale`` applied as the pipeline applies it.  With
    ``depth_offset`` the pipeline rasterizes per object and keeps the nearest relief; here the
    nearest polygon's fragment stands for the pixel.
    """
    W, H = pipeline.plan.frame
    attrs = ("uv", "view") + (("object_id",) if len(pipeline.items) > 1 else ())
    fr = rasterize(pipeline.items, pipeline.camera, W, H, attributes=attrs,
                   cull_backfaces=pipeline.scene.output.cull_backfaces, num_threads=pipeline.num_threads)
    if fr.object_id is not None:
        mat = pipeline.object_material[fr.object_id]
    else:
        mat = np.zeros(fr.count, dtype=np.int32)
    out = []
    for m, res in enumerate(pipeline.materials):
        if res.method is None:
            continue
        sel = mat == m
        if not sel.any():
            continue
        uv = fr.uv[sel].astype(np.float64) * np.asarray(res.spec.uv_scale, dtype=np.float64)
        out.append(FrameRays(m, res.heightfield, np.ascontiguousarray(uv),
                             np.ascontiguousarray(fr.view[sel].astype(np.float64))))
    return out


# -- the sweep --------------------------------------------------------------------------------------
@dataclass
class SweepResult:
    scene: str
    rows: list
    frame: tuple
    rays: int
    threads: int
    repeat: int
    seconds: float
    exact_image: np.ndarray | None = None


def _scene_with(scene, name: str, params: dict):
    mats = {}
    for key, mat in scene.materials.items():
        if mat.has_parallax:
            mat = dataclasses.replace(mat, method=MethodSpec(name, dict(params)))
        mats[key] = mat
    return dataclasses.replace(scene, materials=mats)


def _use_method(pipeline, name: str, params: dict):
    """Give every parallax material of ``pipeline`` a fresh method ``name(**params)``.

    The pipeline's textures and height fields stay loaded (so a sweep decodes its images once);
    what the pipeline would have built from a scene naming that method is exactly this, since a
    plan does not depend on the method."""
    for res in pipeline.materials:
        if res.method is not None:
            res.method = parallax.get(name, **params)
    return pipeline


def distance_maps_used(method, heightfield, view=None, num_threads=None) -> list | None:
    """The :class:`~parallax.bakers.distance_map.DistanceMap` objects a distance-map method reads for
    rays along ``view`` (N, 3), loaded or baked (so a timed render bakes nothing); ``None`` for a
    method without distance maps.

    ``donnelly``: its Euclidean map.  ``refined``: the Euclidean map (every ray's fallback) and the
    paper's map (``omega = "hemisphere"``), the one bin (``"cone"``) or the bins that cover ``view``
    (``"auto"``; none without rays), baked from one shared computation of the box distances as the
    method itself bakes them."""
    euclidean = getattr(method, "euclidean_map", None)
    if euclidean is None:
        return None
    maps = [euclidean(heightfield, num_threads)]
    p = method.params
    omega = getattr(p, "omega", None)
    if omega == "hemisphere":
        maps.append(method.refined_map(heightfield, num_threads))
    elif omega == "cone":
        maps.append(method.bin_map(heightfield, p.axis, p.bin_angle, num_threads))
    elif omega == "auto" and view is not None and len(view):
        maps.extend(m for m, _, _ in method.bin_maps(heightfield, method.bins_for(view), num_threads))
    return maps


def _prepared_info(pipeline, rays=(), threads=None):
    """Bake seconds (as recorded by the bakers) and MiB of the data every parallax material's method
    reads for this frame (:func:`distance_maps_used`, with the views of the material's ``rays``, the
    frame's :class:`FrameRays`; else the arrays of the method's prepared data)."""
    views = {}
    for r in rays:
        views.setdefault(r.material, []).append(r.view)
    bake, nbytes = 0.0, 0
    for m, res in enumerate(pipeline.materials):
        if res.method is None:
            continue
        view = np.concatenate(views[m]) if m in views else None
        maps = distance_maps_used(res.method, res.heightfield, view, threads)
        if maps is not None:  # the distance maps, and the finish's block maxima beside them
            bake += sum(float(dm.bake_seconds) for dm in maps)
            nbytes += sum(int(dm.nbytes) for dm in maps) + block_maxima_nbytes(res.heightfield)
            continue
        prepared = res.method.prepared(res.heightfield)
        items = prepared if isinstance(prepared, (tuple, list)) else (prepared,)
        nbytes += sum(int(a.nbytes) for a in items if isinstance(a, np.ndarray))
    return bake, nbytes / 2 ** 20


def _percentile(values, q):
    return float(np.percentile(values, q)) if values.size else 0.0


def _counter_sample(result, name, per):
    c = result.counters
    if name not in c:
        return np.zeros(int(c.covered.sum()) if c.covered is not None else 0)
    arr = c[name]
    sample = arr[c.covered] if c.covered is not None else arr.reshape(-1)
    return sample.astype(np.float64) / per


def measure(pipeline, point: SweepPoint, rays, references, exact_srgb, repeat: int, threads: int) -> dict:
    """Every measure of one sweep point (a CSV row without ``scene`` and ``pareto``) and its image."""
    _use_method(pipeline, point.method, point.params)
    bake, mib = _prepared_info(pipeline, rays, threads)  # loads or bakes the maps before any timed render
    pipeline.render()  # warm-up
    # The timed renders count nothing, as `raster render` without --counters renders, and only their
    # timings are kept (holding every result would time page faults of fresh buffers); one more,
    # counted render gives the counters and the image.
    counting, pipeline.counting = pipeline.counting, False
    total, par = [], []
    try:
        for _ in range(repeat):
            timings = pipeline.render().timings
            total.append(timings["total"])
            par.append(timings.get("parallax", 0.0))
    finally:
        pipeline.counting = counting
    total, par = np.array(total), np.array(par)
    last = pipeline.render()
    per = last.plan.supersampling ** 2
    it = _counter_sample(last, "parallax/iterations", per)
    hf_ = _counter_sample(last, "parallax/height_fetches", per)
    mf = _counter_sample(last, "parallax/map_fetches", per)
    fetch = hf_ + mf
    errors, over, hits, uv_err = [], [], [], []
    for fr_rays, ref in zip(rays, references):
        # The pipeline's own method instance (the point's parameters, its maps already loaded), on
        # the pipeline's height field of that material (the same data as the reference's).
        res = pipeline.materials[fr_rays.material]
        hf = res.heightfield
        tr = res.method.trace(hf, fr_rays.uv0, fr_rays.view, num_threads=threads)
        e, o = hit_errors(tr, ref, hf.texel_scale, hf.depth)
        errors.append(e)
        uv_err.append(np.hypot(*((tr.uv - ref.uv) * hf.texel_scale).T))
        over.append(o)
        hits.append(tr.hit)
    errors = np.concatenate(errors) if errors else np.zeros(0)
    over = np.concatenate(over) if over else np.zeros(0, dtype=bool)
    hits = np.concatenate(hits) if hits else np.zeros(0, dtype=bool)
    uv_err = np.concatenate(uv_err) if uv_err else np.zeros(0)
    img = last.srgb8().astype(np.float64) / 255.0
    return {
        "method": point.method,
        "mode": point.mode,
        "knob": point.knob,
        "value": point.value,
        "params": json.dumps(point.params, sort_keys=True),
        "ms_per_frame": float(np.median(total)),
        "ms_min": float(total.min()),
        "ms_max": float(total.max()),
        "ms_parallax": float(np.median(par)),
        "repeat": repeat,
        "threads": threads,
        "rays": int(errors.size),
        "iterations_mean": float(it.mean()) if it.size else 0.0,
        "iterations_p95": _percentile(it, 95),
        "fetches_mean": float(fetch.mean()) if fetch.size else 0.0,
        "fetches_p95": _percentile(fetch, 95),
        "height_fetches_mean": float(hf_.mean()) if hf_.size else 0.0,
        "map_fetches_mean": float(mf.mean()) if mf.size else 0.0,
        "hit_error_mean": float(errors.mean()) if errors.size else 0.0,
        "hit_error_p95": _percentile(errors, 95),
        "uv_error_mean": float(uv_err.mean()) if uv_err.size else 0.0,
        "overshoot_rate": float(over.mean()) if over.size else 0.0,
        "miss_rate": float((~hits).mean()) if hits.size else 0.0,
        "psnr_db": psnr(img, exact_srgb),
        "ssim": ssim(img, exact_srgb),
        "bake_seconds": bake,
        "map_mib": mib,
    }, img


@dataclass
class Reference:
    """What every point of one scene is measured against (:func:`reference`): the pipeline the points
    render through (its method swapped per point, :func:`_use_method`), the frame's rays
    (:func:`frame_rays`), their exact hits (``references``, one :class:`parallax.TraceResult` per
    :class:`FrameRays`) and the exact render's sRGB8 image (``exact_srgb8``, ``uint8``)."""

    pipeline: Pipeline
    rays: list
    references: list
    exact_srgb8: np.ndarray

    @property
    def exact_srgb(self) -> np.ndarray:
        """The exact image as the measures read it: float64 in ``[0, 1]``."""
        return self.exact_srgb8.astype(np.float64) / 255.0


def check_sweepable(scene, scene_path) -> None:
    """A :class:`~renderer.scene.SceneError` unless some material of ``scene`` has parallax."""
    if not any(m.has_parallax for m in scene.materials.values()):
        raise SceneError(f"{scene_path}: materials: no material has a height map and a depth, nothing to sweep")


def exact_pipeline(scene, threads: int) -> Pipeline:
    """The pipeline every point of ``scene`` renders through: every parallax material on ``exact``."""
    return Pipeline(_scene_with(scene, "exact", {}), num_threads=threads)


def reference(scene, threads: int) -> Reference:
    """The :class:`Reference` of ``scene`` (a loaded :class:`~renderer.scene.Scene`): one pipeline
    built with ``exact``, one rasterization for the rays, their exact trace and one exact render."""
    pipe = exact_pipeline(scene, threads)
    rays = frame_rays(pipe)
    references = [pipe.materials[r.material].method.trace(r.heightfield, r.uv0, r.view, num_threads=threads)
                  for r in rays]
    return Reference(pipe, rays, references, pipe.render().srgb8())


def point_row(ref: Reference, point: SweepPoint, scene_name: str, repeat: int, threads: int, exact_srgb=None):
    """One point measured through ``ref``'s pipeline: its CSV row (:data:`COLUMNS` but ``pareto``;
    ``load_avg`` read when its measurement began) and its image.  ``exact_srgb``: ``ref.exact_srgb``
    when the caller keeps it converted."""
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    exact = ref.exact_srgb if exact_srgb is None else exact_srgb
    row, img = measure(ref.pipeline, point, ref.rays, ref.references, exact, repeat, threads)
    return {"scene": scene_name, **row, "load_avg": load}, img


def mark_pareto(rows) -> list:
    """Set each row's ``pareto`` (on the front of mean hit error against ms/frame, :func:`pareto_front`);
    ``rows``."""
    front = pareto_front([r["ms_per_frame"] for r in rows], [r["hit_error_mean"] for r in rows])
    for i, r in enumerate(rows):
        r["pareto"] = i in front
    return rows


def method_names(methods=None) -> list:
    """``methods`` (default: every registered one) checked against the registry, duplicates dropped,
    ``exact`` (the reference) always included and last."""
    names = parallax.methods() if methods is None else list(dict.fromkeys(methods))
    for m in names:
        parallax.method_class(m)  # unknown names fail here, with the known ones
    return [n for n in names if n != "exact"] + ["exact"]


def run_sweep(scene_path, overrides=(), methods=None, repeat: int = 3, threads: int = 2, quick: bool = False,
              map_xy=(256, 256), progress: bool = False, log=None) -> SweepResult:
    """Sweep ``methods`` (default: every registered one) on the scene file ``scene_path``.

    ``exact`` is always measured (it is the reference).  Returns a :class:`SweepResult` whose rows
    follow :data:`COLUMNS`.  (:mod:`renderer.sweep` runs the same steps, :func:`reference` and
    :func:`point_row`, over many scenes, serially or on a dask cluster.)
    """
    t_start = time.perf_counter()
    names = method_names(methods)
    scene = load_scene(scene_path, overrides)
    check_sweepable(scene, scene_path)
    points = sweep_points(names, quick=quick, map_xy=map_xy)
    ref = reference(scene, threads)
    exact_srgb = ref.exact_srgb
    # Every point renders through this one pipeline, its method swapped (:func:`_use_method`).
    rows = [None] * len(points)
    exact_image = None
    for i in tqdm(measurement_order(points), desc=Path(scene_path).name, unit="point",
                  disable=None if progress else True, leave=False):
        point = points[i]
        row, img = point_row(ref, point, Path(scene_path).name, repeat, threads, exact_srgb)
        if point.method == "exact":
            exact_image = img
        rows[i] = row
        if log is not None:
            log(point_line(point, row))
    mark_pareto(rows)
    W, H = ref.pipeline.plan.frame
    return SweepResult(Path(scene_path).name, rows, (W, H), sum(r.uv0.shape[0] for r in ref.rays), threads, repeat,
                       time.perf_counter() - t_start, exact_image)


def point_line(point: SweepPoint, row: dict) -> str:
    """One measured point on one line (the command line's log)."""
    return (f"{point.label:<24} {point.knob}={point.value:<6} {row['ms_per_frame']:8.1f} ms  "
            f"{row['hit_error_mean']:8.3f} texel  {row['psnr_db']:6.2f} dB")


def measurement_order(points) -> list[int]:
    """Indices of ``points`` in the order they are measured: the methods round-robin (the first
    point of each method, then the second of each, ...), so that a machine whose load drifts during
    a sweep biases no method's curve against another's (rows keep :func:`sweep_points`' order)."""
    rank, seen = [], {}
    for i, p in enumerate(points):
        k = seen.get(p.method, 0)
        seen[p.method] = k + 1
        rank.append((k, p.method, i))
    return [i for _, _, i in sorted(rank)]


def pareto_front(cost, error) -> set:
    """Indices of the points no other point beats: none has both ``cost <= `` and ``error <=`` with one
    of the two strictly smaller.  Of exact duplicates, the first is kept."""
    cost = np.asarray(cost, dtype=np.float64)
    error = np.asarray(error, dtype=np.float64)
    order = np.lexsort((np.arange(cost.size), error, cost))  # by cost, then error, then index
    front, best = set(), math.inf
    for i in order:
        if error[i] < best:
            front.add(int(i))
            best = error[i]
    return front


# -- outputs ----------------------------------------------------------------------------------------
def _fmt(v, digits=2):
    if isinstance(v, bool):
        return "yes" if v else ""
    if isinstance(v, float):
        if math.isinf(v):
            return "inf"
        return f"{v:.{digits}f}"
    return str(v)


def csv_text(rows) -> str:
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=COLUMNS, lineterminator="\n")
    w.writeheader()
    for r in rows:
        w.writerow({k: (repr(float(r[k])) if isinstance(r[k], float) else r[k]) for k in COLUMNS})
    return buf.getvalue()


def read_csv(path) -> list[dict]:
    """Rows of a ``tradeoff.csv`` with numbers as numbers (the inverse of :func:`csv_text`)."""
    ints = {"repeat", "threads", "rays"}
    text = {"scene", "method", "mode", "knob", "params"}
    out = []
    with open(path, newline="") as f:
        for r in csv.DictReader(f):
            row = {}
            for k, v in r.items():
                if k in text:
                    row[k] = v
                elif k == "pareto":
                    row[k] = v == "True"
                elif k in ints or (k == "value" and v.lstrip("-").isdigit()):
                    row[k] = int(v)
                else:
                    row[k] = float(v)
            out.append(row)
    return out


def table_markdown(rows, scene: str | None = None) -> str:
    """A Markdown table of every point (the Pareto front's points marked with a star)."""
    head = ("method", "mode", "knob", "value", "ms/frame", "parallax ms", "iter mean", "iter p95", "fetch mean",
            "fetch p95", "error mean (texel)", "error p95", "overshoot %", "PSNR dB", "SSIM", "bake s", "map MiB",
            "front")
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in rows:
        value = r["value"]
        value = f"{value:g}" if isinstance(value, float) else str(value)
        cells = (r["method"], r["mode"] or "-", r["knob"], value, _fmt(r["ms_per_frame"], 1), _fmt(r["ms_parallax"], 1),
                 _fmt(r["iterations_mean"]), _fmt(r["iterations_p95"], 0), _fmt(r["fetches_mean"]),
                 _fmt(r["fetches_p95"], 0), _fmt(r["hit_error_mean"], 3), _fmt(r["hit_error_p95"], 3),
                 _fmt(100 * r["overshoot_rate"], 2), _fmt(r["psnr_db"]), _fmt(r["ssim"], 4),
                 _fmt(r["bake_seconds"], 1), _fmt(r["map_mib"], 1), "★" if r["pareto"] else "")
        lines.append("| " + " | ".join(cells) + " |")
    title = f"Trade-off sweep of `{scene}`" if scene else "Trade-off sweep"
    return f"## {title}\n\n" + "\n".join(lines) + "\n"


#: Floor of the error axis: ``exact`` (error 0) is drawn there.
ERROR_FLOOR = 1e-3


def plot_png(rows, title: str = "") -> bytes:
    """Two panels, log axes: mean hit error against ms/frame (Pareto front marked) and against mean
    fetches per fragment (equal cost); one curve per method/mode."""
    import matplotlib

    matplotlib.use("Agg", force=False)
    from matplotlib.figure import Figure

    fig = Figure(figsize=(13, 5.6), dpi=110)
    ax_t = fig.add_subplot(1, 2, 1)
    ax_f = fig.add_subplot(1, 2, 2)
    curves = {}
    for r in rows:
        curves.setdefault((r["method"], r["mode"]), []).append(r)
    palette = iter(["tab:purple", "tab:brown", "tab:pink", "tab:olive", "tab:cyan"])
    colours = {}
    for (method, mode), pts in curves.items():
        cls = parallax.method_class(method)
        if method not in colours:  # the method's own colour, unless another method took it already
            own = cls.colour
            colours[method] = own if own not in colours.values() else next(palette, "tab:red")
        colour = colours[method]
        marker, linestyle = cls.mode_styles.get(mode, ("o", "-"))
        label = f"{method}/{mode}" if mode else method
        err = [max(p["hit_error_mean"], ERROR_FLOOR) for p in pts]
        for ax, x in ((ax_t, [p["ms_per_frame"] for p in pts]), (ax_f, [max(p["fetches_mean"], 0.5) for p in pts])):
            ax.plot(x, err, linestyle=linestyle, marker=marker, color=colour, label=label,
                    markersize=5, linewidth=1.2, alpha=0.9)
    front = sorted((r for r in rows if r["pareto"]), key=lambda r: r["ms_per_frame"])
    if front:
        ax_t.step([r["ms_per_frame"] for r in front], [max(r["hit_error_mean"], ERROR_FLOOR) for r in front],
                  where="post", color="red", linewidth=2.5, alpha=0.35, label="Pareto front (time)", zorder=0)
        ax_t.scatter([r["ms_per_frame"] for r in front], [max(r["hit_error_mean"], ERROR_FLOOR) for r in front],
                     s=110, facecolors="none", edgecolors="red", linewidths=1.5, zorder=5)
    for ax, xlabel in ((ax_t, "ms per frame (median of full renders)"),
                       (ax_f, "mean fetches per fragment (height + map)")):
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel(xlabel)
        ax.set_ylabel(f"mean hit error against exact (texels; exact drawn at {ERROR_FLOOR:g})")
        ax.grid(True, which="both", alpha=0.25)
        ax.axhline(1.0, color="k", linewidth=0.6, alpha=0.4)
    ax_t.set_title("error against time (front circled)", fontsize=10)
    ax_f.set_title("error against cost", fontsize=10)
    ax_f.legend(fontsize=7, loc="best", ncol=2)
    if title:
        fig.suptitle(title, fontsize=11)
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    return buf.getvalue()


#: The files of :func:`write_outputs`: extension (and :data:`raster.outputs.KINDS` kind), what it is.
OUTPUT_FILES = (("csv", "trade-off CSV"), ("png", "trade-off plot"), ("md", "trade-off table"))


def reserve_outputs(outputs, directory, stem: str = "tradeoff") -> dict:
    """Add ``STEM.csv``, ``STEM.png`` and ``STEM.md`` in ``directory`` (made when written if missing)
    to ``outputs``, an open :class:`raster.outputs.OutputSet`, which checks them now (before a
    sweep); ``{extension: Output}``."""
    d = Path(directory)
    return {ext: outputs.add(d / f"{stem}.{ext}", ext, what, create_parents=True) for ext, what in OUTPUT_FILES}


def write_outputs(result: SweepResult, directory, stem: str = "tradeoff", outputs=None) -> dict:
    """Write ``STEM.csv``, ``STEM.png`` and ``STEM.md`` into ``directory`` (made if missing): all three
    or, on any failure, none (:mod:`raster.outputs`); their paths.  With ``outputs`` (an open
    :class:`raster.outputs.OutputSet`, in which :func:`reserve_outputs` may have reserved them), the
    files are written into it and replaced when the caller's set commits."""
    if outputs is None:
        with OutputSet() as own:
            return write_outputs(result, directory, stem, own)
    d = Path(directory)
    paths = {ext: d / f"{stem}.{ext}" for ext, _ in OUTPUT_FILES}
    files = {ext: outputs.get(paths[ext]) if paths[ext] in outputs else
             outputs.add(paths[ext], ext, what, create_parents=True) for ext, what in OUTPUT_FILES}
    W, H = result.frame
    title = (f"{result.scene}: {W}x{H}, {result.rays} rays, median of {result.repeat} renders, "
             f"{result.threads} threads")
    files["csv"].write(csv_text(result.rows))
    files["png"].write(plot_png(result.rows, title))
    md = table_markdown(result.rows, result.scene) + (
        f"\n{title}; hit error at ray level (float64) on the frame's rays, PSNR/SSIM of the sRGB8 image against "
        f"the `exact` render. ![plot]({paths['png'].name})\n")
    files["md"].write(md)
    return paths
