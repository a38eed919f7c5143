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

from ._scatter import scatter_add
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


class Counters:
    """The counters of one frame: one ``(height, width)`` int64 array per counter that was bumped.

    ``covered`` (a boolean ``(height, width)`` mask, set by the renderer) marks the pixels that had
    a fragment; distributions are taken over those pixels, so a half-empty screen does not halve a
    mean.
    """

    def __init__(self, width: int, height: int):
        self.width = int(width)
        self.height = int(height)
        self.covered: np.ndarray | None = None
        self._arrays: dict[str, np.ndarray] = {}

    # -- bumping ------------------------------------------------------------------------------
    def array(self, name: str) -> np.ndarray:
        """The per-pixel array of ``name``, allocated (zeroed) on first use. ``name`` must be declared."""
        arr = self._arrays.get(name)
        if arr is None:
            if name not in _DECLARED:
                known = ", ".join(sorted(_DECLARED)) or "none"
                raise KeyError(f"counter {name!r} was never declared (declared: {known})")
            arr = np.zeros((self.height, self.width), dtype=np.int64)
            self._arrays[name] = arr
        return arr

    def add_at(self, name: str, pixel: np.ndarray, values, num_threads: int | None = None) -> None:
        """Add per-fragment ``values`` at linear pixel indices ``pixel`` (``y * width + x``);
        repeated pixels add up.  ``values`` may be a scalar.  Pixels in strictly increasing order
        (a rasterized fragment list) are added in parallel; the result never depends on it."""
        pixel = np.ascontiguousarray(pixel, dtype=np.int32)
        values = np.asarray(values)
        if values.ndim == 0:
            values = np.full(pixel.shape[0], values, dtype=np.int64)
        if values.dtype not in (np.int32, np.int64, np.uint8):
            values = values.astype(np.int64)
        scatter_add(pixel, np.ascontiguousarray(values), self.array(name).reshape(-1), resolve_threads(num_threads))

    def merge(self, other: "Counters") -> None:
        """Add every counter of ``other`` (same size) into this one."""
        if (other.width, other.height) != (self.width, self.height):
            raise ValueError("cannot merge counters of frames of different sizes")
        for name, arr in other._arrays.items():
            self.array(name)[...] += arr

    # -- reading ------------------------------------------------------------------------------
    def names(self) -> list[str]:
        return sorted(self._arrays)

    def __contains__(self, name: str) -> bool:
        return name in self._arrays

    def __getitem__(self, name: str) -> np.ndarray:
        try:
            return self._arrays[name]
        except KeyError:
            raise KeyError(f"counter {name!r} was not bumped in this frame (bumped: {self.names()})") from None

    def get(self, name: str, default=None):
        return self._arrays.get(name, default)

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
