"""Per-pixel cost counters, pbrt style.

A counter is declared once, by the module that bumps it, with a name of the form ``area/what``::

    FRAGMENTS = declare_counter("raster/fragments", "fragments rasterized at the pixel (overdraw)")

Hot code only adds into a per-pixel ``int64`` array; a report (totals, mean, p50, p95, max) is
assembled afterwards, written as JSON or drawn as a heat map.  A counter that nothing bumped during a
frame is simply absent from that frame's :class:`Counters`: an effect nobody asked for allocates
nothing and reports nothing.
"""

from __future__ import annotations

import json
import re
from dataclasses import dataclass

import numpy as np

from ._scatter import mark, scatter_add
from .io import heatmap_png
from .outputs import write_file
from .threads import resolve_threads

__all__ = ["CounterSpec", "Counters", "declare_counter", "declared_counters"]

_NAME = re.compile(r"^[a-z][a-z0-9_]*/[a-z][a-z0-9_]*$")


@dataclass(frozen=True)
class CounterSpec:
    """A declared counter: ``name`` (``area/what``), what one unit means, and the declaring module."""

    name: str
    description: str
    module: str


_DECLARED: dict[str, CounterSpec] = {}


def declare_counter(name: str, description: str, module: str | None = None) -> str:
    """Declare a per-pixel counter and return its name (use the name as the handle).

    Re-declaring a name from the same module is allowed (module reloads); from a different module
    it is an error, so two pieces of code can never silently share one counter.
    """
    if not _NAME.match(name):
        raise ValueError(f"counter name {name!r} must look like 'area/what' (lower case, digits, '_')")
    module = module or "unknown"
    old = _DECLARED.get(name)
    if old is not None and old.module != module:
        raise ValueError(f"counter {name!r} is already declared by {old.module}")
    _DECLARED[name] = CounterSpec(name, description, module)
    return name


def declared_counters() -> dict[str, CounterSpec]:
    """Every counter declared so far, by name."""
    return dict(_DECLARED)


def _check_declared(name: str) -> None:
    if name not in _DECLARED:
        known = ", ".join(sorted(_DECLARED)) or "none"
        raise KeyError(f"counter {name!r} was never declared (declared: {known})")


class Counters:
    """The counters of one frame: one ``(height, width)`` int64 array per counter that was bumped.

    ``covered`` (a boolean ``(height, width)`` mask, set by the renderer) marks the pixels that had
    a fragment; distributions are taken over those pixels, so a half-empty screen does not halve a
    mean.

    Bumps are kept per fragment and scattered into the per-pixel arrays once, when a counter is
    first read (``counters[name]``, :meth:`stats`, a report): a frame whose counters nobody reads
    (a timed render, a PNG without ``--counters``) never builds a full-frame array, and a frame
    whose counters are read builds each one in a single pass.  The sums are integers, so the
    result does not depend on the order of the bumps.
    """

    def __init__(self, width: int, height: int):
        self.width = int(width)
        self.height = int(height)
        self._arrays: dict[str, np.ndarray] = {}
        self._pending: dict[str, list] = {}  # name -> [(pixel, values, threads)] not yet scattered
        self._covered: np.ndarray | None = None
        self._covered_pending: list = []  # pixel arrays whose pixels are covered, not yet marked
        self._checked_pixel = None  # the last pixel array add_at checked (it is kept, so it cannot change id)

    # -- bumping ------------------------------------------------------------------------------
    def array(self, name: str) -> np.ndarray:
        """The per-pixel array of ``name``, allocated (zeroed) on first use, with every pending bump
        added in; ``name`` must be declared.  Code that bumps it in place (the rasterizer's overdraw)
        writes into this array."""
        arr = self._arrays.get(name)
        if arr is None:
            _check_declared(name)
            arr = np.zeros((self.height, self.width), dtype=np.int64)
            self._arrays[name] = arr
        pending = self._pending.pop(name, None)
        if pending:
            flat = arr.reshape(-1)
            for pixel, values, threads in pending:
                if values.ndim == 0:
                    values = np.full(pixel.shape[0], values, dtype=np.int64)
                scatter_add(pixel, values, flat, threads)
        return arr

    def add_at(self, name: str, pixel: np.ndarray, values, num_threads: int | None = None) -> None:
        """Add per-fragment ``values`` at linear pixel indices ``pixel`` (``y * width + x``);
        repeated pixels add up.  ``values`` may be a scalar.  The arrays are kept, not copied, until
        the counter is read: do not change them afterwards.  Pixels in strictly increasing order (a
        rasterized fragment list) are added in parallel; the result never depends on it."""
        _check_declared(name)
        pixel = np.ascontiguousarray(pixel, dtype=np.int32)
        values = np.asarray(values)
        if values.ndim and values.shape != pixel.shape:
            raise ValueError(f"add_at: {values.shape[0]} values for {pixel.shape[0]} pixels")
        if values.ndim and values.dtype not in (np.int32, np.int64, np.uint8):
            values = values.astype(np.int64)
        if pixel.size and pixel is not self._checked_pixel:  # checked now, so a bad index fails where it was made
            lo, hi = int(pixel.min()), int(pixel.max())
            if lo < 0 or hi >= self.width * self.height:
                bad = lo if lo < 0 else hi
                raise IndexError(f"add_at: pixel index {bad} outside the {self.width}x{self.height} frame")
            self._checked_pixel = pixel  # the next bumps of one fragment list skip the check
        self._pending.setdefault(name, []).append((pixel, np.ascontiguousarray(values) if values.ndim else values,
                                                   resolve_threads(num_threads)))

    def mark_covered(self, pixel: np.ndarray) -> None:
        """Add the pixels ``pixel`` (linear indices) to :attr:`covered` (marked when it is read)."""
        self._covered_pending.append(np.ascontiguousarray(pixel, dtype=np.int32))

    @property
    def covered(self) -> np.ndarray | None:
        """The ``(height, width)`` mask of the pixels that hold a fragment, or ``None`` if unknown."""
        if self._covered_pending:
            mask = (np.zeros((self.height, self.width), dtype=bool) if self._covered is None
                    else np.ascontiguousarray(self._covered, dtype=bool))
            for pixel in self._covered_pending:
                mark(pixel, mask.reshape(-1).view(np.uint8))
            self._covered, self._covered_pending = mask, []
        return self._covered

    @covered.setter
    def covered(self, mask) -> None:
        self._covered, self._covered_pending = mask, []

    def set_covered_pixels(self, pixel: np.ndarray) -> None:
        """:attr:`covered` is exactly the pixels ``pixel`` (marked when it is read)."""
        self._covered, self._covered_pending = None, [np.ascontiguousarray(pixel, dtype=np.int32)]

    # -- reading ------------------------------------------------------------------------------
    def names(self) -> list[str]:
        return sorted(set(self._arrays) | set(self._pending))

    def __contains__(self, name: str) -> bool:
        return name in self._arrays or name in self._pending

    def __getitem__(self, name: str) -> np.ndarray:
        if name not in self:
            raise KeyError(f"counter {name!r} was not bumped in this frame (bumped: {self.names()})")
        return self.array(name)

    def get(self, name: str, default=None):
        return self.array(name) if name in self else default

    def _sample(self, name: str) -> np.ndarray:
        arr = self[name]
        return arr[self.covered] if self.covered is not None else arr.reshape(-1)

    def stats(self, name: str) -> dict:
        """Total, and mean/p50/p95/max over covered pixels, of one counter."""
        values = self._sample(name)
        if values.size == 0:
            return {"total": 0, "pixels": 0, "mean": 0.0, "p50": 0.0, "p95": 0.0, "max": 0}
        p50, p95 = np.percentile(values, [50, 95])
        return {
            "total": int(self[name].sum()),
            "pixels": int(values.size),
            "mean": float(values.mean()),
            "p50": float(p50),
            "p95": float(p95),
            "max": int(values.max()),
        }

    def report(self) -> dict:
        """``{name: stats}`` for every bumped counter, plus the frame size."""
        return {
            "width": self.width,
            "height": self.height,
            "counters": {
                name: {**self.stats(name), "description": _DECLARED[name].description} for name in self.names()
            },
        }

    def json_text(self) -> str:
        """:meth:`report` as indented JSON (what :meth:`to_json` writes)."""
        return json.dumps(self.report(), indent=2) + "\n"

    def to_json(self, path) -> None:
        """Write :meth:`report` as JSON, atomically (:mod:`raster.outputs`; the name must end in ``.json``)."""
        write_file(path, self.json_text(), "json", "counters JSON")

    def heatmap_png(self, name: str, cmap: str = "magma") -> bytes:
        """A heat map of one counter (colour bar, counter name in the title), as PNG bytes."""
        data = self[name].astype(float)
        if self.covered is not None:
            data = np.where(self.covered, data, np.nan)
        return heatmap_png(data, title=f"{name} — {_DECLARED[name].description}", cmap=cmap)

    def heatmap(self, name: str, path, cmap: str = "magma") -> None:
        """Write :meth:`heatmap_png` to ``path``, atomically (the name must end in ``.png``)."""
        write_file(path, self.heatmap_png(name, cmap), "png", "heat map")

    def __repr__(self) -> str:
        return f"Counters({self.width}x{self.height}, {self.names()})"
