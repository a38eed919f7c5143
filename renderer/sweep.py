"""Trade-off sweeps over many height maps (``raster sweep``): serially, or on a dask cluster.

A sweep is the trade-off of :mod:`renderer.tradeoff` (every point of every method's knob against
``exact``: time, cost, hit error, PSNR/SSIM) run on several **cases**: a case is one scene file, or
one height map laid on the bench view's plane (:data:`MAP_SCENE`, the map as its own albedo), seen
from one view angle.  Per case it writes the same ``STEM.csv``, ``.png`` and ``.md`` as
``raster tradeoff`` (:func:`renderer.tradeoff.write_outputs`); across cases, ``sweep.csv``,
``sweep.png`` and ``sweep.md`` (:func:`aggregate`): each method's Pareto front of error against
time aggregated over the maps of one view angle (the front of the per-point medians) with the spread
(minimum and maximum over the maps), and in how many maps each of those points is on that method's
own front.

Tasks (:func:`prepare_task`, :func:`point_task`): per case, one **prepare** task renders the
reference (:func:`renderer.tradeoff.reference`: the frame's rays, their exact hits, the exact
image) and loads or bakes every distance map any of the case's points reads, into the distance-map
cache (:mod:`parallax.bakers.cache`); then one task per **point** renders and measures it, reading
the reference (sent as the prepare task's result) and the maps (from the cache, which the workers
must share: a point task refuses to run, naming the file, when a map the prepare task put there is
missing, rather than bake it a second time).  The serial sweep runs exactly these functions in this
process, case by case, its points in :func:`renderer.tradeoff.measurement_order`; so the accuracy
columns of any run are the serial run's, bit for bit (every kernel gives the same result for any
thread count, and no measure depends on where it ran).

Timing (:func:`open_client`): every task asks for one unit of the worker resource
:data:`RESOURCE`, and the workers of ``--workers N`` (a ``dask.distributed.LocalCluster``) have one
task slot and one unit each, so a worker runs one task at a time: a point's timed renders run on a
worker doing nothing else, with the kernels' own thread count (``--threads``, the ``threads``
column).  A worker on a shared machine still shares its cores with the other workers: N workers of T
threads on fewer than N x T cores time a loaded machine (the command says so when it starts; the
``load_avg`` column is read on the worker when each point began).  With ``--scheduler ADDRESS`` the
workers are the cluster's: start them with ``--nthreads 1 --resources sweep=1``; a cluster with no
such worker is refused before anything is sent.

Resume: each finished point is written at once, atomically, to ``DIR/journal/KEY.json``
(:class:`Journal`), ``KEY`` a SHA-256 of the point's whole configuration (:func:`point_key`: the
case's scene text, ``--set`` overrides, view angle and the bytes of every image it reads; the
point's method and parameters; ``repeat`` and ``threads``).  A sweep started again on the same
folder measures only the points with no entry (a changed map or setting changes the key, so the old
entry is simply not used); ``--fresh`` ignores the journal.  What the key cannot see is the code: a
rebuilt kernel should be swept into a fresh folder.
"""

from __future__ import annotations

import datetime
import hashlib
import io
import json
import logging
import math
import os
import platform
import socket
import time
import uuid
from contextlib import contextmanager
from dataclasses import dataclass, field, fields, replace
from pathlib import Path

import numpy as np
from tqdm import tqdm

import parallax
from parallax.bakers.cache import cache_dir, cache_path
from raster.outputs import OutputSet
from raster.text import did_you_mean, one_line

from . import tradeoff
from .scene import load_scene, parse_scene

__all__ = ["Case", "KnobFilter", "Journal", "CaseResult", "SweepError", "map_case", "scene_case", "cases_from_inputs",
           "parse_knob", "plan_points", "point_key", "prepare_task", "point_task", "run", "open_client",
           "aggregate", "write_outputs", "reserve_outputs", "RESOURCE", "AGGREGATE_COLUMNS", "MAP_SCENE", "Prepared",
           "combined_markdown", "combined_png", "machine", "load_average", "CONNECT_TIMEOUT", "IMAGE_SUFFIXES",
           "COMBINED"]

#: The worker resource every task asks one unit of (workers: ``--resources sweep=1 --nthreads 1``).
RESOURCE = "sweep"
#: Seconds to wait for ``--scheduler`` to answer.
CONNECT_TIMEOUT = 10
#: Height images a folder input contributes (by extension, case-insensitive).
IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".tif", ".tiff")
#: The combined report's file stem (a case may not take it).
COMBINED = "sweep"
#: The bench view's camera distance (``scenes/bench.toml``: the plane fills the width at its centre).
VIEW_DISTANCE = 1.0496392896287468
DEFAULT_ANGLE = 60.0
DEFAULT_DEPTH = 0.08

#: A height map's scene: the bench view (1280 x 720, fov 30 degrees, unit plane) at ``angle`` from
#: the normal, the map as height and as albedo (unlit, so that the image shows where the rays land).
MAP_SCENE = """format = 1
description = "a height map on the bench view's plane, {angle:g} degrees from the normal"
[output]
width = 1280
height = 720
[camera]
eye = {eye}
target = [0.0, 0.0, 0.0]
up = [0.0, 0.0, 1.0]
fov_y = 30.0
[materials.map]
albedo = {path}
height = {path}
depth = {depth!r}
method = "layered"
[[objects]]
shape = "plane"
size = 1.0
material = "map"
"""

log = logging.getLogger(__name__)


class SweepError(ValueError):
    """Bad sweep input or set-up (one line naming the file, key or value)."""


# -- cases ------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Case:
    """One scene of a sweep: ``name`` its output stem, ``label`` its ``scene`` column, ``source`` the
    file the user named, ``text`` the scene's TOML (relative paths from ``base``), ``overrides``
    (``--set``), ``repeat`` timed renders a point, ``angle`` the view angle (degrees from the
    plane's normal; ``None``: the scene's own camera), ``digest`` the identity of all of it and of
    the images it reads (:func:`_case_digest`)."""

    name: str
    label: str
    source: str
    text: str
    base: str
    overrides: tuple = ()
    repeat: int = 3
    angle: float | None = None
    digest: str = ""

    def scene(self):
        return parse_scene(self.text, file=self.source, base=self.base, overrides=self.overrides)

    @property
    def view(self) -> str:
        """The view group of the combined report."""
        return "the scene's own camera" if self.angle is None else f"{self.angle:g} degrees from the normal"


def _eye(angle: float, distance: float = VIEW_DISTANCE, azimuth: float = -90.0, target=(0.0, 0.0, 0.0)) -> list:
    a, z = math.radians(angle), math.radians(azimuth)
    r = distance * math.sin(a)
    return [target[0] + r * math.cos(z), target[1] + r * math.sin(z), target[2] + distance * math.cos(a)]


def _file_sha(path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def _case_digest(case: Case, scene) -> str:
    """SHA-256 of the case's name, scene text, overrides, angle and repeat, and of the bytes of every
    image its materials read."""
    files = {}
    for mat in scene.materials.values():
        for path in (mat.albedo, mat.height, mat.normal_map):
            if path is not None:
                files[str(path)] = _file_sha(path)
    blob = json.dumps({"name": case.name, "label": case.label, "text": case.text, "overrides": list(case.overrides),
                       "angle": case.angle, "repeat": case.repeat, "files": files}, sort_keys=True)
    return hashlib.sha256(blob.encode()).hexdigest()


def _finish(case: Case) -> Case:
    scene = case.scene()  # the scene's own errors, with its file named, before any work
    tradeoff.check_sweepable(scene, case.source)
    for mat in scene.materials.values():
        if mat.has_parallax:
            parallax.HeightField.from_image(mat.height, mat.depth)  # a file that is no image fails here
    return replace(case, digest=_case_digest(case, scene))


def _suffix(angle) -> str:
    return "" if angle is None else f"@{angle:g}"


def map_case(path, angle: float | None = None, depth: float = DEFAULT_DEPTH, overrides=(), repeat: int = 3) -> Case:
    """The case of the height image ``path`` on :data:`MAP_SCENE` at ``angle`` (default 60 degrees,
    the bench view's)."""
    path = Path(path)
    if not path.exists():
        raise SweepError(f"{path}: height map not found")
    a = DEFAULT_ANGLE if angle is None else float(angle)
    text = MAP_SCENE.format(angle=a, eye=json.dumps(_eye(a)), path=json.dumps(str(path.resolve())), depth=float(depth))
    case = Case(path.stem + _suffix(angle), path.name + _suffix(angle), str(path), text, str(path.resolve().parent),
                tuple(overrides), repeat, a)
    return _finish(case)


def scene_case(path, angle: float | None = None, overrides=(), repeat: int = 3, name: str | None = None) -> Case:
    """The case of the scene file ``path``; with ``angle``, its camera turned about its target to
    that angle from the ``+z`` normal (distance and azimuth kept)."""
    path = Path(path)
    scene = load_scene(path, overrides)  # its own errors (not found, not TOML, bad keys), naming it
    overrides = tuple(overrides)
    if angle is not None:
        eye, target = np.asarray(scene.camera.eye, float), np.asarray(scene.camera.target, float)
        d = eye - target
        dist = float(np.linalg.norm(d))
        azimuth = math.degrees(math.atan2(d[1], d[0])) if abs(d[0]) + abs(d[1]) > 0 else -90.0
        overrides += (("camera.eye", json.dumps(_eye(float(angle), dist, azimuth, tuple(target)))),)
    stem = (name or path.stem) + _suffix(angle)
    case = Case(stem, path.name + _suffix(angle), str(path), path.read_text(encoding="utf-8").removeprefix("\ufeff"),
                str(path.resolve().parent), overrides, repeat, None if angle is None else float(angle))
    return _finish(case)


def report_case(path, angle: float | None = None, overrides=(), repeat: int = 3) -> Case:
    """A case of the report's list (``tradeoff_report.REPORT_SCENES``): a scene file, or a height
    image on :data:`MAP_SCENE` (its overrides then set its material ``map`` and the frame)."""
    path = Path(path)
    if path.suffix.lower() == ".toml":
        return scene_case(path, angle, overrides, repeat)
    return map_case(path, angle, DEFAULT_DEPTH, overrides, repeat)


def cases_from_inputs(inputs, angles=(None,), depth: float = DEFAULT_DEPTH, overrides=(), repeat: int = 3,
                      scenes=()) -> list:
    """The cases of ``inputs`` (height images, folders of them, scene ``.toml`` files) and of
    ``scenes`` (``(path, overrides, repeat)``, the bundled set: :func:`report_case`), at each of
    ``angles``.  Case
    names must differ (two maps both named ``h.png`` are refused)."""
    files = []
    for item in inputs:
        item = Path(item)
        if item.is_dir():
            found = sorted(p for p in item.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES and p.is_file())
            if not found:
                raise SweepError(f"{item}: no height images ({', '.join(IMAGE_SUFFIXES)}) in this folder")
            files += found
        elif not item.exists():
            raise SweepError(f"{item}: height map or scene file not found")
        else:
            files.append(item)
    out = []
    for angle in angles:
        for path, own, rep in scenes:
            out.append(report_case(path, angle, tuple(own) + tuple(overrides), rep if repeat is None else repeat))
        for path in files:
            rep = 3 if repeat is None else repeat
            if path.suffix.lower() == ".toml":
                out.append(scene_case(path, angle, overrides, rep))
            else:
                out.append(map_case(path, angle, depth, overrides, rep))
    seen = {COMBINED: "the combined report"}
    for c in out:
        if c.name in seen:
            raise SweepError(f"{c.source}: its outputs would be named {c.name}.*, as those of {seen[c.name]}; "
                             "rename one of them")
        seen[c.name] = c.source
    return out


# -- points and knobs -------------------------------------------------------------------------------
@dataclass(frozen=True)
class KnobFilter:
    """``--knob METHOD[/MODE].KNOB=V1,V2``: of ``method``'s declared points (its full sweep), only those
    whose knob is ``knob`` (on the curve ``mode`` if given) at one of ``values``."""

    method: str
    mode: str | None
    knob: str
    values: tuple
    text: str

    def matches(self, point) -> bool:
        return (point.method == self.method and point.knob == self.knob
                and (self.mode is None or point.mode == self.mode)
                and any(float(point.value) == v for v in self.values))


def parse_knob(text: str) -> KnobFilter:
    """A :class:`KnobFilter` from ``METHOD[/MODE].KNOB=V1,V2,...`` (syntax checked here; names and values
    against the registry in :func:`plan_points`)."""
    target, sep, values = text.partition("=")
    head, dot, knob = target.strip().rpartition(".")
    if not sep or not dot or not head or not knob.strip():
        raise SweepError(f"--knob {text!r}: not METHOD[/MODE].KNOB=V1,V2 (e.g. layered.max_layers=8,32)")
    method, _, mode = head.partition("/")
    parsed = []
    for v in values.split(","):
        try:
            number = float(v)
        except ValueError:
            raise SweepError(f"--knob {text!r}: value {v.strip()!r} is not a number") from None
        if not math.isfinite(number):
            raise SweepError(f"--knob {text!r}: value {v.strip()!r} is not a finite number")
        parsed.append(number)
    return KnobFilter(method.strip(), mode.strip() or None, knob.strip(), tuple(parsed), text)


def plan_points(methods=None, knobs=(), quick: bool = False, map_xy=(256, 256)) -> list:
    """The points every case is measured at: each of ``methods`` (default: every registered one;
    ``exact`` always) as it declares its sweep (:func:`renderer.tradeoff.sweep_points`), or, for a
    method named by ``knobs`` (:class:`KnobFilter`), only the declared points they pick."""
    names = tradeoff.method_names(methods)
    for f in knobs:
        if f.method not in names:
            parallax.method_class(f.method)  # an unknown name fails here, with the known ones
            raise SweepError(f"--knob {f.text!r}: method {f.method!r} is not among the swept methods "
                             f"({', '.join(names)})")
    out = []
    for name in names:
        mine = [f for f in knobs if f.method == name]
        if not mine:
            out += tradeoff.sweep_points([name], quick=quick, map_xy=map_xy)
            continue
        full = tradeoff.sweep_points([name], quick=False, map_xy=map_xy)
        for f in mine:
            modes = list(dict.fromkeys(p.mode for p in full))
            if f.mode is not None and f.mode not in modes:
                raise SweepError(f"--knob {f.text!r}: {name} has no curve {f.mode!r}{did_you_mean(f.mode, modes)} "
                                 f"(its curves: {', '.join(m or '-' for m in modes)})")
            curve = [p for p in full if f.mode is None or p.mode == f.mode]
            knob_names = list(dict.fromkeys(p.knob for p in curve))
            if f.knob not in knob_names:
                raise SweepError(f"--knob {f.text!r}: {name} sweeps no knob {f.knob!r}{did_you_mean(f.knob, knob_names)} "
                                 f"(it sweeps: {', '.join(knob_names)})")
            declared = sorted({float(p.value) for p in curve if p.knob == f.knob})
            for v in f.values:
                if v not in declared:
                    raise SweepError(f"--knob {f.text!r}: {v:g} is not a value {name} sweeps for {f.knob} "
                                     f"(declared: {', '.join(f'{d:g}' for d in declared)})")
        out += [p for p in full if any(f.matches(p) for f in mine)]
    return out


def point_key(case: Case, point, threads: int) -> str:
    """SHA-256 of everything a point's row depends on but the code: the case (:attr:`Case.digest`),
    the point's method, curve, knob, value and parameters, the case's ``repeat`` and ``threads``."""
    blob = json.dumps({"case": case.digest, "method": point.method, "mode": point.mode, "knob": point.knob,
                       "value": point.value, "params": point.params, "repeat": case.repeat, "threads": threads},
                      sort_keys=True)
    return hashlib.sha256(blob.encode()).hexdigest()


# -- the tasks --------------------------------------------------------------------------------------
@dataclass
class Prepared:
    """What a case's prepare task sends its point tasks: the frame, the frame's rays (their height
    fields left out: each worker has its own) and exact hits, the exact image (sRGB8), and per point
    key the ``(height field digest, kind, parameters)`` of the maps it reads (in the cache)."""

    digest: str
    frame: tuple
    rays: list
    references: list
    exact_srgb8: np.ndarray
    maps: dict
    seconds: float
    worker: str
    prepare_id: str


#: This process's :class:`~renderer.tradeoff.Reference` of the case it measured last (one: a
#: pipeline keeps a case's textures and its last point's maps in memory).
_MEMO: dict = {}


def _worker() -> str:
    return f"{socket.gethostname()}:{os.getpid()}"


def prepare_task(case: Case, points, keys, threads: int) -> Prepared:
    """Render ``case``'s reference and load or bake, into the cache, every map ``points`` read."""
    t0 = time.perf_counter()
    scene = case.scene()
    tradeoff.check_sweepable(scene, case.source)
    ref = tradeoff.reference(scene, threads)
    _MEMO.clear()
    _MEMO[(case.digest, threads)] = (ref, ref.exact_srgb)
    views = {}
    for r in ref.rays:
        views.setdefault(r.material, []).append(r.view)
    views = {m: np.concatenate(v) for m, v in views.items()}
    maps = {}
    for key, point in zip(keys, points):
        method = parallax.get(point.method, **point.params)
        used = []
        for m, res in enumerate(ref.pipeline.materials):
            if res.method is None:
                continue
            for dm in tradeoff.distance_maps_used(method, res.heightfield, views.get(m), threads) or ():
                used.append((dm.heightfield_digest, dm.kind, dm.params))
        maps[key] = used
    rays = [replace(r, heightfield=None) for r in ref.rays]
    return Prepared(case.digest, tuple(ref.pipeline.plan.frame), rays, ref.references, ref.exact_srgb8, maps,
                    time.perf_counter() - t0, _worker(), uuid.uuid4().hex)


def _reference_for(case: Case, prepared: Prepared, threads: int):
    memo = _MEMO.get((case.digest, threads))
    if memo is not None:
        return memo
    pipe = tradeoff.exact_pipeline(case.scene(), threads)
    if tuple(pipe.plan.frame) != tuple(prepared.frame):
        raise SweepError(f"{case.source}: this worker's frame {pipe.plan.frame} is not the prepare task's "
                         f"{prepared.frame}")
    # Arrays that came over the network may sit at any offset of a received frame: the kernels take
    # C-contiguous, aligned arrays only, so those (and read-only ones) are copied: the same bits.
    rays = [replace(r, uv0=_aligned(r.uv0), view=_aligned(r.view)) for r in prepared.rays]
    references = [replace(t, **{f.name: _aligned(getattr(t, f.name)) for f in fields(t)
                                if isinstance(getattr(t, f.name), np.ndarray)}) for t in prepared.references]
    ref = tradeoff.Reference(pipe, rays, references, _aligned(prepared.exact_srgb8))
    _MEMO.clear()
    _MEMO[(case.digest, threads)] = (ref, ref.exact_srgb)
    return _MEMO[(case.digest, threads)]


def _aligned(a: np.ndarray) -> np.ndarray:
    return np.require(a, requirements=("C", "A", "W"))


def point_task(case: Case, point, key: str, prepared: Prepared, threads: int) -> dict:
    """Measure one point of ``case`` (:func:`renderer.tradeoff.point_row`) on this process's pipeline
    of the case; its journal record (:class:`Journal`)."""
    for digest, kind, params in prepared.maps.get(key, ()):
        path = cache_path(digest, kind, params)
        if not path.exists():
            raise SweepError(f"{path}: distance map baked by {prepared.worker} is not in the cache folder of "
                             f"{_worker()} ({cache_dir()}); the workers must share one cache folder "
                             "(RASTER_CACHE_DIR)")
    ref, exact = _reference_for(case, prepared, threads)
    t0 = time.perf_counter()
    row, _ = tradeoff.point_row(ref, point, case.label, case.repeat, threads, exact)
    return {"key": key, "case": case.name, "row": row, "frame": list(prepared.frame),
            "rays": int(sum(r.uv0.shape[0] for r in prepared.rays)), "worker": _worker(),
            "cpu_count": os.cpu_count(), "threads": threads, "seconds": time.perf_counter() - t0,
            "prepare_id": prepared.prepare_id, "prepare_seconds": prepared.seconds,
            "finished": datetime.datetime.now().isoformat(timespec="seconds")}


# -- the journal ------------------------------------------------------------------------------------
#: What a journal entry must hold to be used (:func:`point_task`'s record).
RECORD_KEYS = ("key", "case", "row", "frame", "rays", "worker", "seconds", "prepare_id", "prepare_seconds")


class Journal:
    """``DIR/journal/``: one JSON file per finished point, named by its :func:`point_key`, each written
    whole and atomically (:mod:`raster.outputs`) the moment the point is done.  ``None``: no journal."""

    def __init__(self, directory):
        self.folder = None if directory is None else Path(directory) / "journal"

    def path(self, key: str) -> Path:
        return self.folder / f"{key[:40]}.json"

    def load(self) -> dict:
        """``{key: record}`` of the readable entries (an unreadable one is left and measured again)."""
        out = {}
        if self.folder is None or not self.folder.is_dir():
            return out
        for path in sorted(self.folder.glob("*.json")):
            try:
                record = json.loads(path.read_text(encoding="utf-8"))
                key = record["key"]
                missing = [k for k in RECORD_KEYS if k not in record]
                if missing or not isinstance(record["row"], dict) or path.name != self.path(key).name:
                    raise ValueError(f"not an entry of this journal (missing: {', '.join(missing) or 'none'})")
            except (OSError, ValueError, KeyError, TypeError) as exc:
                log.warning("sweep journal entry %s ignored (%s)", path, one_line(exc))
                continue
            out[key] = record
        return out

    def write(self, record: dict) -> None:
        if self.folder is None:
            return
        with OutputSet() as out:
            out.add(self.path(record["key"]), "json", "sweep journal entry", create_parents=True).write(
                json.dumps(record, sort_keys=True) + "\n")


# -- running ----------------------------------------------------------------------------------------
@dataclass
class CaseResult:
    """One case's rows (:data:`renderer.tradeoff.COLUMNS`, sweep order, Pareto marked), its frame and
    ray count, and the worker seconds its prepare task(s) and points took."""

    case: Case
    rows: list
    frame: tuple
    rays: int
    seconds: float
    workers: list = field(default_factory=list)

    def result(self, threads: int) -> tradeoff.SweepResult:
        return tradeoff.SweepResult(self.case.label, self.rows, tuple(self.frame), self.rays, threads,
                                    self.case.repeat, self.seconds)


def run(cases, points, threads: int = 2, directory=None, client=None, resume: bool = True, progress: bool = False,
        log_line=None, stats=None) -> list:
    """Measure every point of every case; a :class:`CaseResult` per case.

    ``directory``: the journal's folder (``None``: no journal); ``resume``: skip the points it holds.
    ``client``: a ``dask.distributed.Client`` (``None``: serially, in this process).  ``stats``, a
    dict, receives ``measured`` and ``resumed`` (points measured now, points taken from the journal).
    """
    journal = Journal(directory)
    records = journal.load() if resume else {}
    keys = {c.name: [point_key(c, p, threads) for p in points] for c in cases}
    pending = []
    for c in cases:
        todo = [i for i, k in enumerate(keys[c.name]) if k not in records]
        if todo:
            pending.append((c, [points[i] for i in todo], [keys[c.name][i] for i in todo]))
    total = len(cases) * len(points)
    left = sum(len(p) for _, p, _ in pending)
    if stats is not None:
        stats.update(measured=left, resumed=total - left)
    bar = tqdm(total=total, initial=total - left, desc="sweep", unit="point", disable=None if progress else True,
               leave=False)

    def done(record, point):
        journal.write(record)
        records[record["key"]] = record
        bar.update(1)
        if log_line is not None:
            log_line(f"{record['case']:<16} " + tradeoff.point_line(point, record["row"]))

    try:
        if client is None:
            for case, pts, ks in pending:
                prepared = prepare_task(case, pts, ks, threads)
                for i in tradeoff.measurement_order(pts):
                    done(point_task(case, pts[i], ks[i], prepared, threads), pts[i])
        else:
            _run_distributed(client, pending, threads, done)
    finally:
        bar.close()
    out = []
    for c in cases:
        recs = [records[k] for k in keys[c.name]]
        rows = tradeoff.mark_pareto([dict(r["row"]) for r in recs])
        prepares = {r["prepare_id"]: r["prepare_seconds"] for r in recs}
        seconds = sum(r["seconds"] for r in recs) + sum(prepares.values())
        out.append(CaseResult(c, rows, tuple(recs[0]["frame"]), recs[0]["rays"], seconds,
                              sorted({r["worker"] for r in recs})))
    return out


def _run_distributed(client, pending, threads, done) -> None:
    from distributed import as_completed  # an optional extra (pip install .[sweep])

    futures, point_of = [], {}
    for case, pts, ks in pending:
        prepared = client.submit(prepare_task, case, pts, ks, threads, resources={RESOURCE: 1}, pure=False,
                                 key=f"prepare-{case.name}-{uuid.uuid4().hex[:8]}")
        for i in tradeoff.measurement_order(pts):
            f = client.submit(point_task, case, pts[i], ks[i], prepared, threads, resources={RESOURCE: 1},
                              pure=False, key=f"point-{case.name}-{ks[i][:12]}")
            futures.append(f)
            point_of[f.key] = pts[i]
    try:
        for f in as_completed(futures):
            done(f.result(), point_of[f.key])  # a task's exception is raised here, as it was raised there
    finally:
        client.cancel(futures)


@contextmanager
def open_client(workers: int | None = None, scheduler: str | None = None, threads: int = 2, note=None):
    """``None`` (serial), a ``LocalCluster`` of ``workers`` one-slot workers with one :data:`RESOURCE`
    each, or a client of the cluster at ``scheduler`` (connected within :data:`CONNECT_TIMEOUT`
    seconds, and refused unless some worker has the resource)."""
    if not workers and not scheduler:
        yield None
        return
    option = "--scheduler" if scheduler else "--workers"
    try:
        import distributed  # an optional extra (pip install .[sweep])
    except ImportError:
        raise SweepError(f"{option} needs dask.distributed, an optional extra: pip install '.[sweep]'") from None
    cluster = None
    if scheduler:
        try:
            client = distributed.Client(scheduler, timeout=f"{CONNECT_TIMEOUT}s")
        except (OSError, ValueError, TypeError, TimeoutError) as exc:
            raise SweepError(f"--scheduler {scheduler}: cannot connect ({one_line(exc)})") from None
        try:
            info = client.scheduler_info()["workers"]
            ok = [w for w in info.values() if w.get("resources", {}).get(RESOURCE, 0) >= 1]
            if not ok:
                raise SweepError(f"--scheduler {scheduler}: none of its {len(info)} workers has the resource "
                                 f"{RESOURCE!r}; start them with: dask worker {scheduler} --nthreads 1 "
                                 f"--resources {RESOURCE}=1")
        except BaseException:
            client.close()
            raise
        if note is not None:
            note(f"sweep: {len(ok)} workers of {scheduler}, {threads} kernel threads each")
    else:
        cluster = distributed.LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                                           dashboard_address=None, resources={RESOURCE: 1},
                                           silence_logs=logging.CRITICAL)  # a task's error is raised here
        client = distributed.Client(cluster)
        cores = os.cpu_count() or 1
        if note is not None:
            load = "" if workers * threads <= cores else (
                f"; {workers} x {threads} threads > {cores} cores: the timed renders share cores, "
                "so times are those of a loaded machine (accuracy is not affected)")
            note(f"sweep: a local cluster of {workers} workers, {threads} kernel threads each{load}")
    try:
        yield client
    finally:
        client.close()
        if cluster is not None:
            cluster.close()


# -- the combined report ----------------------------------------------------------------------------
#: Columns of ``sweep.csv``: per view, method and point, its figures over the maps (median, minimum,
#: maximum), in how many maps it is on the method's own front, and whether its medians are on the
#: method's aggregated front and on the front of every method's.
AGGREGATE_COLUMNS = (
    "view", "method", "mode", "knob", "value", "maps", "front_maps",
    "ms_median", "ms_min", "ms_max", "error_median", "error_min", "error_max", "error_p95_median",
    "fetches_median", "psnr_median", "psnr_min", "psnr_max", "method_front", "overall_front",
)


def _config(r) -> tuple:
    return (r["method"], r["mode"], r["knob"], float(r["value"]))


def aggregate(results) -> list:
    """The rows of ``sweep.csv`` (:data:`AGGREGATE_COLUMNS`) from :class:`CaseResult` s."""
    out = []
    for view in dict.fromkeys(r.case.view for r in results):
        group = [r for r in results if r.case.view == view]
        per_config, on_front = {}, {}
        for res in group:
            for method in dict.fromkeys(r["method"] for r in res.rows):
                mine = [r for r in res.rows if r["method"] == method]
                for i in tradeoff.pareto_front([r["ms_per_frame"] for r in mine], [r["hit_error_mean"] for r in mine]):
                    on_front[_config(mine[i])] = on_front.get(_config(mine[i]), 0) + 1
            for r in res.rows:
                per_config.setdefault(_config(r), []).append(r)
        rows = []
        for cfg, rs in per_config.items():
            ms = np.array([r["ms_per_frame"] for r in rs])
            err = np.array([r["hit_error_mean"] for r in rs])
            psnr = np.array([r["psnr_db"] for r in rs])
            rows.append({"view": view, "method": cfg[0], "mode": cfg[1], "knob": cfg[2], "value": rs[0]["value"],
                         "maps": len(rs), "front_maps": on_front.get(cfg, 0),
                         "ms_median": float(np.median(ms)), "ms_min": float(ms.min()), "ms_max": float(ms.max()),
                         "error_median": float(np.median(err)), "error_min": float(err.min()),
                         "error_max": float(err.max()),
                         "error_p95_median": float(np.median([r["hit_error_p95"] for r in rs])),
                         "fetches_median": float(np.median([r["fetches_mean"] for r in rs])),
                         "psnr_median": float(np.median(psnr)), "psnr_min": float(psnr.min()),
                         "psnr_max": float(psnr.max())})
        overall = tradeoff.pareto_front([r["ms_median"] for r in rows], [r["error_median"] for r in rows])
        for i, r in enumerate(rows):
            r["overall_front"] = i in overall
            r["method_front"] = False
        for method in dict.fromkeys(r["method"] for r in rows):
            idx = [i for i, r in enumerate(rows) if r["method"] == method]
            for j in tradeoff.pareto_front([rows[i]["ms_median"] for i in idx], [rows[i]["error_median"] for i in idx]):
                rows[idx[j]]["method_front"] = True
        out += rows
    return out


def _csv(rows, columns) -> str:
    lines = [",".join(columns)]
    for r in rows:
        cells = []
        for k in columns:
            v = r[k]
            cells.append(repr(float(v)) if isinstance(v, float) else str(v))
        lines.append(",".join(f'"{c}"' if "," in c else c for c in cells))
    return "\n".join(lines) + "\n"


def _f(v, d=1) -> str:
    if isinstance(v, float) and math.isinf(v):
        return "inf"
    return f"{v:.{d}f}"


def _value(v) -> str:
    return f"{v:g}" if isinstance(v, float) else str(v)


def _spread(r, key, d) -> str:
    return f"{_f(r[key + '_median'], d)} ({_f(r[key + '_min'], d)}–{_f(r[key + '_max'], d)})"


def combined_markdown(results, agg, meta) -> str:
    """``sweep.md``: how it ran, the cases, and per view the methods' aggregated fronts with their
    spread and the overall front."""
    lines = [f"# Trade-off sweep over {len({r.case.source for r in results})} inputs", "",
             f"Run {meta['date']} on {meta['machine']}: {meta['execution']}; {meta['threads']} kernel threads a "
             f"point; wall time {meta['seconds']:.0f} s ({meta['measured']} points measured in this run, "
             f"{meta['resumed']} taken from the journal); load average (1 min) {meta['load_before']} before, "
             f"{meta['load_after']} after. Times: median of each case's timed renders, measured on the worker "
             "that ran the point (one task at a time per worker). Hit error: mean over the frame's rays, "
             "texels, against `exact`.", "",
             "| case | input | view | frame | rays | points | worker seconds |", "|---|---|---|---|---|---|---|"]
    for r in results:
        lines.append(f"| [{r.case.name}]({r.case.name}.md) | `{r.case.source}` | {r.case.view} | "
                     f"{r.frame[0]}×{r.frame[1]} | {r.rays} | {len(r.rows)} | {r.seconds:.0f} |")
    for view in dict.fromkeys(r["view"] for r in agg):
        rows = [r for r in agg if r["view"] == view]
        n = max(r["maps"] for r in rows)
        lines += ["", f"## View: {view} ({n} maps)", "",
                  "Each method's Pareto front of the medians over the maps (median ms/frame against median mean "
                  "hit error), with the spread over the maps (minimum–maximum) and the number of maps in which "
                  "the point is on that method's own front. ★: on the front of every method's medians.", "",
                  "| method | point | on its front in | ms/frame median (min–max) | error median (min–max) "
                  "| PSNR dB median (min–max) | overall |", "|---|---|---|---|---|---|---|"]
        for r in sorted((r for r in rows if r["method_front"]), key=lambda r: (r["method"], r["ms_median"])):
            point = f"{r['mode'] + ' ' if r['mode'] else ''}{r['knob']}={_value(r['value'])}"
            lines.append(f"| {r['method']} | {point} | {r['front_maps']} of {r['maps']} | {_spread(r, 'ms', 1)} "
                         f"| {_spread(r, 'error', 3)} | {_spread(r, 'psnr', 1)} | {'★' if r['overall_front'] else ''} |")
    lines += ["", "Every point of every method, aggregated: `sweep.csv`; each case's own table and plot: "
              "`CASE.md`, `CASE.png`. ![plot](sweep.png)", ""]
    return "\n".join(lines)


def combined_png(agg) -> bytes:
    """One panel per view: each method's aggregated front (medians), error bars to the minimum and
    maximum over the maps, log axes."""
    import matplotlib

    matplotlib.use("Agg", force=False)
    from matplotlib.figure import Figure

    views = list(dict.fromkeys(r["view"] for r in agg))
    fig = Figure(figsize=(6.5 * len(views), 5.4), dpi=100)
    for k, view in enumerate(views):
        ax = fig.add_subplot(1, len(views), k + 1)
        rows = [r for r in agg if r["view"] == view and r["method_front"]]
        for method in dict.fromkeys(r["method"] for r in rows):
            pts = sorted((r for r in rows if r["method"] == method), key=lambda r: r["ms_median"])
            x = np.array([r["ms_median"] for r in pts])
            y = np.array([max(r["error_median"], tradeoff.ERROR_FLOOR) for r in pts])
            xerr = [x - [r["ms_min"] for r in pts], np.array([r["ms_max"] for r in pts]) - x]
            ylo = np.array([max(r["error_min"], tradeoff.ERROR_FLOOR) for r in pts])
            yhi = np.array([max(r["error_max"], tradeoff.ERROR_FLOOR) for r in pts])
            ax.errorbar(x, y, xerr=xerr, yerr=[y - ylo, yhi - y], marker="o", markersize=4, capsize=2,
                        linewidth=1.2, color=parallax.method_class(method).colour, label=method, alpha=0.85)
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel("ms per frame (median over maps; bars: min-max)")
        ax.set_ylabel(f"mean hit error, texels (exact drawn at {tradeoff.ERROR_FLOOR:g})")
        ax.set_title(view, fontsize=10)
        ax.grid(True, which="both", alpha=0.25)
        ax.legend(fontsize=7)
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    return buf.getvalue()


def reserve_outputs(outputs, directory, cases) -> None:
    """Reserve every case's three files and the combined report's in ``outputs`` (an open
    :class:`raster.outputs.OutputSet`): checked now, before the sweep."""
    for c in cases:
        tradeoff.reserve_outputs(outputs, directory, stem=c.name)
    tradeoff.reserve_outputs(outputs, directory, stem=COMBINED)


def write_outputs(results, directory, threads: int, meta: dict, outputs=None) -> dict:
    """Each case's ``STEM.csv``, ``.png``, ``.md`` and the combined ``sweep.csv``, ``.png``, ``.md``;
    all or none (one :class:`raster.outputs.OutputSet`, the caller's if given)."""
    if outputs is None:
        with OutputSet() as own:
            return write_outputs(results, directory, threads, meta, own)
    for r in results:
        tradeoff.write_outputs(r.result(threads), directory, stem=r.case.name, outputs=outputs)
    agg = aggregate(results)
    d = Path(directory)
    files = {ext: (outputs.get(d / f"{COMBINED}.{ext}") if d / f"{COMBINED}.{ext}" in outputs else
                   outputs.add(d / f"{COMBINED}.{ext}", ext, f"combined {what}", create_parents=True))
             for ext, what in tradeoff.OUTPUT_FILES}
    files["csv"].write(_csv(agg, AGGREGATE_COLUMNS))
    files["png"].write(combined_png(agg))
    files["md"].write(combined_markdown(results, agg, meta))
    return {ext: d / f"{COMBINED}.{ext}" for ext in files}


def machine() -> str:
    return f"{platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}"


def load_average() -> str:
    try:
        return f"{os.getloadavg()[0]:.2f}"
    except (OSError, AttributeError):
        return "?"
