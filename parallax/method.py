"""The plug-in contract every parallax method implements, and the two ways in to one kernel.

A method is a :class:`ParallaxMethod` subclass with a parameters dataclass ``Params`` and one kernel,
reached through :meth:`ParallaxMethod.run`.  The base class gives every method the same two entry
points, both of which call that one kernel:

* :meth:`ParallaxMethod.trace` — ray level: ``uv0`` (N, 2), ``view`` (N, 3) in float64, returns a
  :class:`TraceResult` (and, with ``record=True``, every sample point of every ray, for notebooks);
* :meth:`ParallaxMethod.resolve` — fragment level: resolves a :class:`raster.Fragments` buffer in
  place (float32), and bumps the per-pixel counters declared below.

Ray model (``docs/conventions.md``): a ray enters the relief volume at ``(u0, v0, w=1)`` and moves,
per unit of physical length ``t``, by ``(V.x, V.y, V.z / depth)`` with ``|V| = 1`` (the kernel
normalises ``view``).  Solid is ``w <= h(u, v)``; the first hit is the smallest ``t >= 0`` in the
solid.  A ray that never descends (``V.z >= 0``, a zero vector) hits at ``t = 0`` if ``h(uv0) = 1``
and otherwise misses; a miss returns ``hit = False`` with ``uv = uv0``, ``w = 1``, ``t = 0`` (the
fragment falls back to plain texture mapping, or is discarded by the ``silhouette`` effect).
``depth = 0`` is the identity for every method and costs nothing (no kernel runs); so is a relief
too shallow to matter, :attr:`HeightField.flat` (``depth * texel_scale`` below
:data:`~parallax.heightfield.FLAT_RELIEF_TEXELS`, a billionth of a texel: the flat answer, rather
than ray slopes of ``V.z / depth`` that overflow).

Hostile input: both entry points refuse ``uv`` or ``view`` values that are NaN or infinite with a
``ValueError`` (one vectorised check per buffer), and every kernel clamps each coordinate before
converting it to an index, so even an unchecked value cannot read outside a buffer.  A finite view
of any magnitude (``[1e-200, 0, -1e-200]``, ``[1e200, 0, -1e200]``) is the direction of its unit
vector: the kernels divide by its largest component before normalising when its squared norm would
under- or overflow.

Parameters dataclass fields may carry ``metadata`` checked generically by :meth:`from_params`:
``choices`` (allowed values), ``min`` / ``max`` (inclusive bounds), ``gt`` (exclusive lower bound),
``limit`` (``(NAME, value)``: an inclusive upper bound that is a documented resource limit of
:mod:`raster.limits`, named in the error), ``validate`` (a function that returns the checked value
or raises ``ValueError``).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from raster import limits
from raster._scatter import count_nonfinite
from raster.counters import declare_counter
from raster.threads import resolve_threads

from .errors import ParameterError, did_you_mean
from .heightfield import HeightField

__all__ = ["ParallaxMethod", "TraceResult", "RayBuffers", "SweepPoint", "ITERATIONS", "HEIGHT_FETCHES", "MAP_FETCHES"]

ITERATIONS = declare_counter(
    "parallax/iterations", "iterations of the method's main loop for the fragment's ray", __name__
)
HEIGHT_FETCHES = declare_counter(
    "parallax/height_fetches", "bilinear height-map reads (4 texels each) for the fragment's ray", __name__
)
MAP_FETCHES = declare_counter(
    "parallax/map_fetches", "distance-map reads (a safe map's: one voxel, nearest; a textbook map's: eight, trilinear; the distance finish's block maxima: one value) for the fragment's ray", __name__
)
MISSES = declare_counter("parallax/misses", "1 where the fragment's ray found no surface", __name__)


@dataclass(frozen=True)
class SweepPoint:
    """One setting of a method's quality knob, as a trade-off sweeps it: ``mode`` names its curve
    (``"linear"``, ``"fixed"``, ``""`` for a method with one curve), ``knob`` the parameter that
    varies along it and ``value`` its value here; ``params`` are the method's parameters."""

    method: str
    mode: str
    knob: str
    value: float
    params: dict = dataclasses.field(default_factory=dict)

    @property
    def label(self) -> str:
        return f"{self.method}/{self.mode}" if self.mode else self.method


@dataclass
class TraceResult:
    """What tracing ``N`` rays found.

    ``uv`` (N, 2) texture coordinates of the hit; ``w`` (N,) height of the hit in ``[0, 1]``;
    ``t`` (N,) physical distance from the entry point (texture units); ``hit`` (N,) bool;
    ``iterations``, ``height_fetches``, ``map_fetches`` and ``fetches`` (their sum) (N,) int32;
    ``path``: with ``record=True`` a list of ``(k_i, 3)`` float64 arrays of the ``(u, v, w)``
    points each ray sampled, in order (else ``None``).
    """

    uv: np.ndarray
    w: np.ndarray
    t: np.ndarray
    hit: np.ndarray
    iterations: np.ndarray
    height_fetches: np.ndarray
    map_fetches: np.ndarray
    path: list | None = None

    @property
    def fetches(self) -> np.ndarray:
        return self.height_fetches + self.map_fetches

    def point(self) -> np.ndarray:
        """(N, 3) hit points ``(u, v, w)``."""
        return np.column_stack([self.uv, self.w])

    def __len__(self) -> int:
        return int(self.t.shape[0])


@dataclass
class RayBuffers:
    """Inputs and outputs of one kernel call, all C-contiguous, one dtype (float32 or float64).

    ``uv0`` (N, 2), ``view`` (N, 3) in; ``uv`` (N, 2), ``w``, ``t`` (N,), ``hit`` (N,) uint8,
    ``iterations``, ``height_fetches``, ``map_fetches`` (N,) int32 out.  With recording,
    ``path`` (N, K, 3) float64 and ``path_len`` (N,) int32 receive at most ``K`` samples per ray.
    Every Cython kernel takes this object itself, as its first argument (the entry contract of
    ``parallax/methods/_ray_common.pxd``), and refuses any array that breaks these rules.

    ``unread`` names outputs among ``t``, ``iterations``, ``height_fetches``, ``map_fetches``,
    ``w`` and ``hit`` that the caller will not read (``resolve`` never reads ``t``, nor the counts
    without counters, nor ``w`` and ``hit`` for a caller that asks for no answers): a kernel may
    leave them unwritten, which saves a frame's kernel up to 16 bytes of stores a ray; every other
    output it writes as always.  A kernel that ignores it is correct.
    """

    uv0: np.ndarray
    view: np.ndarray
    uv: np.ndarray
    w: np.ndarray
    t: np.ndarray
    hit: np.ndarray
    iterations: np.ndarray
    height_fetches: np.ndarray
    map_fetches: np.ndarray
    path: np.ndarray | None = None
    path_len: np.ndarray | None = None
    unread: frozenset = frozenset()

    @classmethod
    def allocate(cls, uv0: np.ndarray, view: np.ndarray, record_capacity: int = 0, uv: np.ndarray | None = None,
                 zero_counts: bool = True) -> "RayBuffers":
        """Outputs for the rays ``uv0``, ``view``: ``uv`` is written into the given array when one is
        passed (it may be ``uv0`` itself, for a kernel that allows it: ``ParallaxMethod.uv_in_place``);
        the counts start at zero unless ``zero_counts`` is false (then their contents are undefined:
        only for a kernel that assigns them and a caller that reads none)."""
        n = uv0.shape[0]
        dtype = uv0.dtype
        path = path_len = None
        if record_capacity > 0:
            path = np.zeros((n, record_capacity, 3), dtype=np.float64)
            path_len = np.zeros(n, dtype=np.int32)
        counts = np.zeros if zero_counts else np.empty
        return cls(
            uv0=uv0,
            view=view,
            uv=np.empty((n, 2), dtype=dtype) if uv is None else uv,
            w=np.empty(n, dtype=dtype),
            t=np.empty(n, dtype=dtype),
            hit=np.empty(n, dtype=np.uint8),
            iterations=counts(n, dtype=np.int32),
            height_fetches=counts(n, dtype=np.int32),
            map_fetches=counts(n, dtype=np.int32),
            path=path,
            path_len=path_len,
        )


class ParallaxMethod:
    """Base class of every parallax method (built-in or user-registered).

    A subclass sets ``Params`` (a dataclass) and implements :meth:`run`; it may override
    :meth:`prepare` (bake maps; the base caches the result per height field) and
    :meth:`record_capacity`.
    """

    name: ClassVar[str] = ""
    #: How reports and plots name the method, and the matplotlib colour of its curves.
    display_name: ClassVar[str] = ""
    colour: ClassVar[str] = "tab:red"
    #: Per sweep mode (a curve of :meth:`sweep`): its matplotlib ``(marker, linestyle)``.
    mode_styles: ClassVar[dict] = {}
    #: Parameters that make the method cheap enough for the benchmarks' smoke runs (tiny frames).
    smoke_params: ClassVar[dict] = {}
    #: The kernel reads each ray's ``uv0`` before it writes that ray's ``uv`` and reads no other
    #: ray's: :meth:`resolve` then lets it write the hits over the fragments' uv (no output buffer,
    #: no copy back).  Off unless a method states it.
    uv_in_place: ClassVar[bool] = False
    #: The kernel assigns (never reads or increments) every count it reports: :meth:`resolve`
    #: without counters then leaves the count buffers unzeroed (their contents are never read).
    counts_assigned: ClassVar[bool] = False

    @dataclass(frozen=True)
    class Params:
        pass

    @classmethod
    def sweep(cls, quick: bool = False, map_xy=(256, 256)) -> list[SweepPoint]:
        """The settings a trade-off sweeps (``raster tradeoff``, ``docs/tradeoff.md``): one point at
        the defaults unless the method says more.  ``quick``: at most two points per curve;
        ``map_xy``: texels per layer of any textbook maps the sweep includes."""
        return [SweepPoint(cls.name, "", "default", 0, {})]

    def __init__(self, params=None):
        self.params = params if params is not None else self.Params()
        self._prepared: dict[str, object] = {}

    # -- construction -------------------------------------------------------------------------
    @classmethod
    def parameter_names(cls) -> list[str]:
        return [f.name for f in dataclasses.fields(cls.Params)]

    @classmethod
    def from_params(cls, /, **params) -> "ParallaxMethod":
        """Build from keyword parameters; unknown names, wrong types and bad values are rejected."""
        valid = cls.parameter_names()
        for key in params:
            if key not in valid:
                raise ParameterError(
                    f"method {cls.name!r}: unknown parameter {key!r}{did_you_mean(key, valid)}; "
                    f"valid parameters: {', '.join(valid) or 'none'}"
                )
        checked = {}
        for f in dataclasses.fields(cls.Params):
            if f.name in params:
                checked[f.name] = _check_value(cls.name, f, params[f.name])
        try:
            p = cls.Params(**checked)
        except (TypeError, ValueError) as exc:
            raise ParameterError(f"method {cls.name!r}: {exc}") from None
        return cls(p)

    def __repr__(self) -> str:
        fields = ", ".join(f"{f.name}={getattr(self.params, f.name)!r}" for f in dataclasses.fields(self.params))
        return f"{type(self).__name__}({self.name!r}, {fields})"

    # -- what a subclass provides -------------------------------------------------------------
    def prepare(self, heightfield: HeightField):
        """Per-height-field data the kernel needs (a baked map, ...); ``None`` by default."""
        return None

    def record_capacity(self, heightfield: HeightField) -> int:
        """Most samples one ray can record (``record=True``); a bound, not a typical count."""
        return 64

    def run(self, prepared, heightfield: HeightField, rays: RayBuffers, num_threads: int) -> None:
        """The method's one kernel: fill ``rays``' outputs from ``rays.uv0`` and ``rays.view``."""
        raise NotImplementedError(f"{type(self).__name__} does not implement run()")

    # -- the two entry points -----------------------------------------------------------------
    def prepared(self, heightfield: HeightField):
        """:meth:`prepare` for ``heightfield``, computed once per height field and kept."""
        key = heightfield.digest()
        if key not in self._prepared:
            self._prepared[key] = self.prepare(heightfield)
        return self._prepared[key]

    def trace(self, heightfield: HeightField, uv0, view, record: bool = False, num_threads=None) -> TraceResult:
        """Trace rays entering at ``uv0`` (N, 2) along tangent-space ``view`` (N, 3); float64."""
        if not isinstance(heightfield, HeightField):
            raise TypeError(f"trace: expected a parallax.HeightField, got {type(heightfield).__name__}")
        uv0 = _rays_array(uv0, 2, "uv0")
        view = _rays_array(view, 3, "view")
        if uv0.shape[0] != view.shape[0]:
            raise ValueError(f"trace: uv0 has {uv0.shape[0]} rays but view has {view.shape[0]}")
        threads = resolve_threads(num_threads)
        _check_finite(uv0, "uv0", "trace", "ray", threads)
        _check_finite(view, "view", "trace", "ray", threads)
        capacity = self.record_capacity(heightfield) if record else 0
        rays = RayBuffers.allocate(uv0, view, capacity)
        if heightfield.flat:
            _identity(rays)
        else:
            self.run(self.prepared(heightfield), heightfield, rays, threads)
        path = None
        if record:
            path = [rays.path[i, : rays.path_len[i]].copy() for i in range(uv0.shape[0])]
        return TraceResult(
            uv=rays.uv,
            w=rays.w,
            t=rays.t,
            hit=rays.hit.astype(bool),
            iterations=rays.iterations,
            height_fetches=rays.height_fetches,
            map_fetches=rays.map_fetches,
            path=path,
        )

    def resolve(self, fragments, heightfield: HeightField, counters=None, num_threads=None, select=None,
                finite=frozenset(), answers=True):
        """Resolve ``fragments`` in place: ``fragments.uv`` becomes the hit's uv.

        ``fragments`` must carry ``uv`` and ``view``.  ``select`` (an index array) restricts the
        work to some fragments (one object's).  Returns ``(w, hit)`` per resolved fragment, or
        ``(None, None)`` when ``answers`` is false (a caller that reads neither: the kernel may then
        leave them unwritten, ``RayBuffers.unread``).
        Bumps ``parallax/iterations``, ``parallax/height_fetches``, ``parallax/map_fetches`` and
        ``parallax/misses`` in ``counters`` when given.  ``finite``: the fields among ``uv`` and
        ``view`` the caller knows to be finite (``fragments.finite``, which the rasterizer sets as
        it writes them and the pipeline passes on), whose check pass is then skipped; every other
        field is checked.  ``"uv"`` leaves ``fragments.finite`` once the hits are written.
        """
        if not isinstance(heightfield, HeightField):
            raise TypeError(f"resolve: expected a parallax.HeightField, got {type(heightfield).__name__}")
        if fragments.uv is None or fragments.view is None:
            raise ValueError("resolve: fragments need the 'uv' and 'view' attributes")
        if select is None:
            uv0, view, pixel = fragments.uv, fragments.view, fragments.pixel
        else:
            uv0, view, pixel = fragments.uv[select], fragments.view[select], fragments.pixel[select]
        uv0, view = np.ascontiguousarray(uv0), np.ascontiguousarray(view)
        if uv0.ndim != 2 or uv0.shape[1] != 2 or view.ndim != 2 or view.shape[1] != 3 or len(uv0) != len(view):
            raise ValueError(f"resolve: fragments' uv must be (N, 2) and view (N, 3), got {uv0.shape} and {view.shape}")
        threads = resolve_threads(num_threads)
        if "uv" not in finite:
            _check_finite(uv0, "uv", "resolve", "fragment", threads)
        if "view" not in finite:
            _check_finite(view, "view", "resolve", "fragment", threads)
        # The hits go straight into the fragments' uv when the kernel allows it and uv0 is that
        # buffer itself (no selection, and already C-contiguous: ascontiguousarray returned it).
        in_place = self.uv_in_place and uv0 is fragments.uv and uv0.flags.writeable
        rays = RayBuffers.allocate(uv0, view, uv=uv0 if in_place else None,
                                   zero_counts=counters is not None or not self.counts_assigned)
        rays.unread = _UNREAD_WITH_COUNTERS if counters is not None else _UNREAD_WITHOUT_COUNTERS
        if not answers:  # the misses counter reads hit
            rays.unread = rays.unread | ({"w"} if counters is not None else {"w", "hit"})
        if heightfield.flat:
            _identity(rays)
        else:
            self.run(self.prepared(heightfield), heightfield, rays, threads)
        if not in_place:
            if select is None:
                fragments.uv[...] = rays.uv
            else:
                fragments.uv[select] = rays.uv
        if "uv" in getattr(fragments, "finite", ()):  # the rasterizer's values are gone
            fragments.finite = fragments.finite - {"uv"}
        if counters is not None:
            for name, values in (
                (ITERATIONS, rays.iterations),
                (HEIGHT_FETCHES, rays.height_fetches),
                (MAP_FETCHES, rays.map_fetches),
            ):
                # Counts are >= 0: a maximum of 0 means none (max is one vectorised pass; any()
                # converts the int32 buffer to bool first).
                if name in counters or (len(values) and values.max() > 0):
                    counters.add_at(name, pixel, values, num_threads=threads)
            if len(rays.hit) and rays.hit.min() == 0:
                counters.add_at(MISSES, pixel, (rays.hit == 0).view(np.uint8), num_threads=threads)
        if not answers:
            return None, None
        return rays.w, rays.hit.view(bool)  # the kernels store 0 or 1: a bool view, not a copy


#: What ``resolve`` does not read of a kernel's outputs (``RayBuffers.unread``).
_UNREAD_WITH_COUNTERS = frozenset({"t"})
_UNREAD_WITHOUT_COUNTERS = frozenset({"t", "iterations", "height_fetches", "map_fetches"})


def _identity(rays: RayBuffers) -> None:
    """``depth = 0``: the ray stops where it enters; plain texture mapping, no fetch."""
    rays.uv[...] = rays.uv0
    rays.w[...] = 1.0
    rays.t[...] = 0.0
    rays.hit[...] = 1
    if rays.path is not None:
        rays.path[:, 0, :2] = rays.uv0
        rays.path[:, 0, 2] = 1.0
        rays.path_len[...] = 1


def _rays_array(a, columns: int, label: str) -> np.ndarray:
    arr = np.asarray(a, dtype=np.float64)
    if arr.ndim == 1 and arr.shape[0] == columns:
        arr = arr[None, :]
    if arr.ndim != 2 or arr.shape[1] != columns:
        raise ValueError(f"trace: {label} must have shape (N, {columns}), got {np.shape(a)}")
    return np.ascontiguousarray(arr)


def _check_finite(arr: np.ndarray, label: str, where: str, item: str, num_threads: int = 1) -> None:
    """``ValueError`` naming the first ray (fragment) whose ``label`` is NaN or infinite.

    One parallel pass per buffer over the values' bits (:func:`raster._scatter.count_nonfinite`;
    ``arr`` is C-contiguous float32 or float64).  The search for the culprit runs only when the
    test fails.
    """
    if arr.dtype in (np.float32, np.float64):
        if count_nonfinite(arr.reshape(-1), num_threads) == 0:
            return
    elif np.isfinite(arr).all():  # another dtype (the kernel's entry check refuses it afterwards)
        return
    i = int(np.flatnonzero(~np.isfinite(arr).all(axis=1))[0])
    bad = int((~np.isfinite(arr).all(axis=1)).sum())
    values = ", ".join(f"{float(x):g}" for x in arr[i])
    raise ValueError(f"{where}: {label} holds NaN or infinite values ({bad} of {len(arr)} {item}s, the first "
                     f"{item} {i}: ({values})); {label} must be finite")


def _check_value(method: str, f: dataclasses.Field, value):
    """Type- and range-check one parameter against its field's default type and metadata."""
    where = f"method {method!r}: parameter {f.name!r}"
    validate = f.metadata.get("validate")
    if validate is not None:  # a parameter of its own shape (a size, a vector): its own check
        try:
            return validate(value)
        except (TypeError, ValueError) as exc:
            raise ParameterError(f"{where}: {exc}") from None
    default = f.default if f.default is not dataclasses.MISSING else None
    if isinstance(default, bool):
        if not isinstance(value, (bool, np.bool_)):
            raise ParameterError(f"{where} must be true or false, got {value!r}")
        value = bool(value)
    elif isinstance(default, int):
        if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
            raise ParameterError(f"{where} must be an integer, got {value!r}")
        value = int(value)
    elif isinstance(default, float):
        if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
            raise ParameterError(f"{where} must be a number, got {value!r}")
        value = float(value)
        if not math.isfinite(value):
            raise ParameterError(f"{where} must be finite, got {value!r}")
    elif isinstance(default, str) and "choices" not in f.metadata:
        if not isinstance(value, str):
            raise ParameterError(f"{where} must be a string, got {value!r}")
    choices = f.metadata.get("choices")
    if choices is not None and value not in choices:
        raise ParameterError(
            f"{where} is {value!r}{did_you_mean(value, choices)}; choose one of {', '.join(map(repr, choices))}"
        )
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        lo, hi, gt = f.metadata.get("min"), f.metadata.get("max"), f.metadata.get("gt")
        limit = f.metadata.get("limit")
        if lo is not None and value < lo:
            raise ParameterError(f"{where} must be >= {lo}, got {value!r}")
        if limit is not None and value > limit[1]:
            raise ParameterError(limits.limit_error(where, value, *limit))
        if hi is not None and value > hi:
            raise ParameterError(f"{where} must be <= {hi}, got {value!r}")
        if gt is not None and not value > gt:
            raise ParameterError(f"{where} must be > {gt}, got {value!r}")
    return value
