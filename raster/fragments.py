"""The rasterizer's output: one fragment per covered pixel, as a struct of arrays.

The rasterizer resolves visibility first (a z-buffer with the triangle id of the nearest surface at
each pixel centre), then interpolates, for the visible fragment of each covered pixel only, the
attributes the caller asked for.  Fragments are stored in screen order (row by row, left to right)
so that neighbouring fragments read neighbouring texels.

Fields (``N`` = number of fragments; optional fields are ``None`` unless asked for):

==================  ============  =======  =====================================================
field               shape         dtype    meaning, units
==================  ============  =======  =====================================================
``pixel``           (N,)          int32    linear pixel index ``y * width + x`` (row 0 = top)
``depth``           (N,)          float32  window depth in [0, 1] (0 = near plane, 1 = far plane)
                                           (``"depth"``)
``uv``              (N, 2)        float32  texture coordinates (``"uv"``), perspective-correct
``duv_dx``          (N, 2)        float32  d(uv)/d(pixel x) (``"uv_derivatives"``), analytic
``duv_dy``          (N, 2)        float32  d(uv)/d(pixel y) (``"uv_derivatives"``), analytic
``view``            (N, 3)        float32  unit tangent-space view vector, eye -> fragment
                                           (``"view"``); a visible front face has ``view.z < 0``
``normal``          (N, 3)        float32  world-space unit normal (``"normal"`` or ``"frame"``)
``tangent``         (N, 3)        float32  world-space unit tangent T = dP/du (``"frame"``)
``bitangent``       (N, 3)        float32  world-space unit bitangent B = dP/dv (``"frame"``)
``position``        (N, 3)        float32  world-space position (``"position"``), scene units
``object_id``       (N,)          int32    index of the mesh in the list passed to ``rasterize``
``triangle_id``     (N,)          int32    triangle index within that mesh
==================  ============  =======  =====================================================

``finite`` names the fields whose every value the rasterizer found finite as it wrote them (``uv``
and ``view``; counted while they were still in cache).  It describes the values as written:
code that writes into such a field in place removes its name (``Fragments.finite - {"uv"}``), and a
consumer that relies on it (``ParallaxMethod.resolve(..., finite=...)``) is told so explicitly.
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields

import numpy as np

from . import _scatter

__all__ = ["Fragments", "ATTRIBUTES"]

#: Attribute groups a caller may ask ``rasterize`` for, and the fields each one fills.
ATTRIBUTES = {
    "depth": ("depth",),
    "uv": ("uv",),
    "uv_derivatives": ("duv_dx", "duv_dy"),
    "view": ("view",),
    "normal": ("normal",),
    "frame": ("normal", "tangent", "bitangent"),
    "position": ("position",),
    "object_id": ("object_id",),
    "triangle_id": ("triangle_id",),
}


@dataclass
class Fragments:
    """Struct of arrays of the visible fragments of one frame (see the module docstring)."""

    width: int
    height: int
    pixel: np.ndarray
    depth: np.ndarray | None = None
    uv: np.ndarray | None = None
    duv_dx: np.ndarray | None = None
    duv_dy: np.ndarray | None = None
    view: np.ndarray | None = None
    normal: np.ndarray | None = None
    tangent: np.ndarray | None = None
    bitangent: np.ndarray | None = None
    position: np.ndarray | None = None
    object_id: np.ndarray | None = None
    triangle_id: np.ndarray | None = None
    #: Which attribute groups were interpolated.
    attributes: tuple = field(default=())
    #: Fields known to hold only finite values (see the module docstring).
    finite: frozenset = field(default=frozenset())

    @property
    def count(self) -> int:
        """Number of fragments."""
        return int(self.pixel.shape[0])

    def __len__(self) -> int:
        return self.count

    @property
    def x(self) -> np.ndarray:
        """Pixel column of each fragment (int32)."""
        return (self.pixel % self.width).astype(np.int32)

    @property
    def y(self) -> np.ndarray:
        """Pixel row of each fragment (int32, row 0 at the top)."""
        return (self.pixel // self.width).astype(np.int32)

    def covered(self) -> np.ndarray:
        """``(height, width)`` bool mask of the pixels that hold a fragment."""
        mask = np.zeros(self.height * self.width, dtype=bool)
        _scatter.mark(np.ascontiguousarray(self.pixel, dtype=np.int32), mask.view(np.uint8))
        return mask.reshape(self.height, self.width)

    def to_image(self, values: np.ndarray, background=0.0) -> np.ndarray:
        """Scatter per-fragment ``values`` ((N,) or (N, C)) into a ``(height, width[, C])`` image."""
        values = np.asarray(values)
        if values.shape[0] != self.count:
            raise ValueError(f"to_image: {values.shape[0]} values for {self.count} fragments")
        out = np.full((self.height * self.width,) + values.shape[1:], background, dtype=values.dtype)
        out[self.pixel] = values
        return out.reshape((self.height, self.width) + values.shape[1:])

    def subset(self, index) -> "Fragments":
        """The fragments selected by a boolean mask or an index array (a new, independent buffer)."""
        kwargs = {}
        for f in fields(self):
            value = getattr(self, f.name)
            if isinstance(value, np.ndarray):
                value = np.ascontiguousarray(value[index])
            kwargs[f.name] = value
        return Fragments(**kwargs)

    def nbytes(self) -> int:
        """Bytes held by the fragment arrays."""
        return sum(getattr(self, f.name).nbytes for f in fields(self) if isinstance(getattr(self, f.name), np.ndarray))

    def __repr__(self) -> str:
        present = [f.name for f in fields(self) if isinstance(getattr(self, f.name), np.ndarray)]
        return f"Fragments({self.width}x{self.height}, {self.count} fragments, fields={present})"
