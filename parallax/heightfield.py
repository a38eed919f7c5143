"""Height fields: the relief a parallax method traces (conventions: ``docs/conventions.md``).

``h(u, v)`` in ``[0, 1]``; ``1`` is the polygon itself (the outermost point), ``0`` the deepest.
Texel ``(i, j)`` (column ``i``, row ``j``, row 0 = top row of the image) has its centre at
``((i + 0.5) / W, (j + 0.5) / H)``.  The continuous surface is the bilinear interpolation of the
texel heights at the texel centres, with ``repeat`` (wrap) or ``clamp`` (edge texel) addressing.

Heights are stored as float32: exact to 6e-8 for 8- and 16-bit images, and the form every kernel
reads, so the surface the kernels trace and the one :meth:`HeightField.sample` evaluates are the
same surface.
"""

from __future__ import annotations

import hashlib
from pathlib import Path

import numpy as np

from raster import limits
from raster.io import read_image

__all__ = ["HeightField", "ADDRESSING_MODES", "FLAT_RELIEF_TEXELS", "bilinear_sample", "block_grid", "block_maxima"]

ADDRESSING_MODES = ("repeat", "clamp")


#: Most texels a height field may have: the tiled kernels index texels with 32-bit integers (a
#: 2^31-texel map would be 8 GiB of float32 anyway).
MAX_TEXELS = 2**31 - 1

#: A relief shallower than this many texels (``depth * texel_scale``) is flat: every method returns
#: the ``depth = 0`` answer (plain texture mapping, no kernel, no bake).  A billionth of a texel: a
#: ray would have to come within 1e-9 radians of the surface to move a texel through it, and below
#: it the ray's slope ``V.z / depth`` and the bakers' voxel heights ``depth / D`` run into the
#: double range (``depth = 5e-324`` would make them infinite or zero).
FLAT_RELIEF_TEXELS = 1e-9


class HeightField:
    """A height map with its physical relief depth.

    Parameters
    ----------
    heights : array_like, shape (H, W)
        Heights in ``[0, 1]`` (1 = top).  Copied into a read-only float32 C-contiguous array.
    depth : float
        Physical depth of the relief in texture units (``depth = 0.05`` on a texture mapped to a
        1 m square is 5 cm).  ``0`` gives plain texture mapping, and so does a relief shallower
        than :data:`FLAT_RELIEF_TEXELS` (:attr:`flat`).  At most
        :data:`raster.limits.MAX_DEPTH_UV_SCALE` (the relief's depth times its uv scale, and a
        height field has uv scale 1 of its own).
    addressing : {"repeat", "clamp"}
        How uv outside ``[0, 1]`` reads the map.
    name : str, optional
        Where the heights came from (a path), used in error messages and reports.
    """

    def __init__(self, heights, depth: float, addressing: str = "repeat", name: str | None = None):
        label = name or "height field"
        arr = np.asarray(heights)
        if arr.dtype == bool or not (np.issubdtype(arr.dtype, np.floating) or np.issubdtype(arr.dtype, np.integer)):
            raise TypeError(f"{label}: heights must be a real-valued array, got dtype {arr.dtype}")
        if arr.ndim != 2:
            raise ValueError(f"{label}: heights must be 2-D (H, W), got shape {arr.shape}")
        if arr.size == 0:
            raise ValueError(f"{label}: heights are empty (shape {arr.shape})")
        if arr.size > MAX_TEXELS:
            raise ValueError(f"{label}: {arr.shape[1]}x{arr.shape[0]} heights are too many "
                             f"({arr.size} > {MAX_TEXELS} texels; the kernels index them with 32-bit integers)")
        arr = arr.astype(np.float64, copy=False)
        bad = ~np.isfinite(arr)
        if bad.any():
            j, i = np.argwhere(bad)[0]
            raise ValueError(f"{label}: height at texel (column {i}, row {j}) is {arr[j, i]}; heights must be finite")
        lo, hi = float(arr.min()), float(arr.max())
        if lo < 0.0 or hi > 1.0:
            raise ValueError(f"{label}: heights must lie in [0, 1], got range [{lo:g}, {hi:g}]")
        depth = _check_depth(depth, label)
        if addressing not in ADDRESSING_MODES:
            raise ValueError(f"{label}: addressing {addressing!r} is not one of {ADDRESSING_MODES}")
        self._heights = np.ascontiguousarray(arr, dtype=np.float32)
        self._heights.setflags(write=False)
        self.depth = depth
        self.addressing = addressing
        self.name = name
        self._digest = None

    # -- construction -------------------------------------------------------------------------
    @classmethod
    def from_image(cls, path, depth: float, addressing: str = "repeat", invert: bool = False) -> "HeightField":
        """Load an 8- or 16-bit grey (or RGB with equal channels) image; white = high.

        ``invert=True`` reads a depth map (white = deep).  Errors name the file.
        """
        heights = load_height_image(path, invert=invert)
        return cls(heights, depth, addressing, name=str(path))

    def with_depth(self, depth: float) -> "HeightField":
        """The same heights with another relief depth (no copy of the texels)."""
        other = object.__new__(HeightField)
        other._heights = self._heights
        other.depth = _check_depth(depth, self.name or "height field")
        other.addressing = self.addressing
        other.name = self.name
        other._digest = None
        return other

    # -- data ---------------------------------------------------------------------------------
    @property
    def heights(self) -> np.ndarray:
        """``(H, W)`` read-only float32 heights in ``[0, 1]``."""
        return self._heights

    @property
    def shape(self) -> tuple[int, int]:
        """``(H, W)``: rows, columns."""
        return self._heights.shape

    @property
    def texel_scale(self) -> float:
        """Texels per texture unit used for error measures: ``max(W, H)`` (see ``docs/conventions.md``)."""
        return float(max(self.shape))

    @property
    def flat(self) -> bool:
        """True when the relief is flat: ``depth * texel_scale < FLAT_RELIEF_TEXELS`` (``depth = 0``
        included).  Every method then gives the ``depth = 0`` answer."""
        return self.depth * self.texel_scale < FLAT_RELIEF_TEXELS

    def digest(self) -> str:
        """SHA-256 of heights, shape, depth and addressing: the key of every bake cached for it."""
        if self._digest is None:
            h = hashlib.sha256()
            h.update(np.asarray(self.shape, dtype=np.int64).tobytes())
            h.update(self._heights.tobytes())
            h.update(repr((float(self.depth), self.addressing)).encode())
            self._digest = h.hexdigest()
        return self._digest

    def sample(self, uv) -> np.ndarray:
        """Bilinear height at texture coordinates ``uv`` (shape (..., 2)), float64.

        A NumPy reference of the surface every kernel traces (for tests and notebooks).
        """
        return bilinear_sample(self._heights.astype(np.float64), self.addressing, uv)

    def __repr__(self) -> str:
        H, W = self.shape
        src = f", name={self.name!r}" if self.name else ""
        return f"HeightField({W}x{H}, depth={self.depth:g}, addressing={self.addressing!r}{src})"


def bilinear_sample(h: np.ndarray, addressing: str, uv) -> np.ndarray:
    """:meth:`HeightField.sample` on float64 heights ``h`` (H, W): for callers that sample one map
    many times (the bakers, a band of rows at a time) and convert the heights once."""
    uv = np.asarray(uv, dtype=np.float64)
    H, W = h.shape
    x = uv[..., 0] * W - 0.5
    y = uv[..., 1] * H - 0.5
    x0 = np.floor(x)
    y0 = np.floor(y)
    fx = x - x0
    fy = y - y0
    x0 = x0.astype(np.int64)
    y0 = y0.astype(np.int64)
    x1, y1 = x0 + 1, y0 + 1
    if addressing == "repeat":
        x0, x1, y0, y1 = x0 % W, x1 % W, y0 % H, y1 % H
    else:
        x0, x1 = np.clip(x0, 0, W - 1), np.clip(x1, 0, W - 1)
        y0, y1 = np.clip(y0, 0, H - 1), np.clip(y1, 0, H - 1)
    top = h[y0, x0] * (1 - fx) + h[y0, x1] * fx
    bottom = h[y1, x0] * (1 - fx) + h[y1, x1] * fx
    return top * (1 - fy) + bottom * fy


def block_grid(shape, repeat: bool, shift: int):
    """``(cells_x, cells_y, bw, bh)``: the height cells a row and a column of a height map of ``shape``
    ``(H, W)`` (``W`` with ``repeat``, ``W - 1`` with ``clamp``) and the blocks of ``2^shift`` cells a
    side that tile them (:func:`block_maxima`)."""
    H, W = shape
    side = 1 << shift
    cells_x, cells_y = (W, H) if repeat else (W - 1, H - 1)
    return cells_x, cells_y, max(1, -(-cells_x // side)), max(1, -(-cells_y // side))


def block_maxima(heights: np.ndarray, repeat: bool, shift: int) -> np.ndarray:
    """The largest height over each block of ``2^shift x 2^shift`` height cells, float32
    ``(ceil(cells_y / B), ceil(cells_x / B))`` (:func:`block_grid`).

    Cells are the squares between four texel centres, ``[i, i + 1] x [j, j + 1]`` in texel-centre
    space, ``i`` from 0: ``W`` of them a row with ``repeat`` (the last one wraps to texel 0), ``W - 1``
    with ``clamp`` (the tile between its outer texel centres).  Block ``(bx, by)`` holds cells
    ``bx B .. bx B + B - 1`` (fewer in the last one) and its value is the largest texel at their
    corners, ``bx B .. min(bx B + B, cells)`` (wrapped with ``repeat``): the bilinear surface over the
    block is at most that (a bilinear patch is extremal at its corners).  ``shift = 0``: each cell's
    largest corner."""
    h = np.asarray(heights, dtype=np.float32)
    H, W = h.shape
    side = 1 << shift
    cells_x, cells_y, bw, bh = block_grid(h.shape, repeat, shift)
    # corner texels of every block, the last block's missing ones repeating its last corner
    ix = np.minimum(np.arange(bw * side + 1), max(cells_x, 0)) % W
    iy = np.minimum(np.arange(bh * side + 1), max(cells_y, 0)) % H
    corners = h[np.ix_(iy, ix)]
    rows = np.maximum(corners[:-1].reshape(bh, side, -1).max(axis=1), corners[side::side])
    return np.ascontiguousarray(np.maximum(rows[:, :-1].reshape(bh, bw, side).max(axis=2), rows[:, side::side]))


def _check_depth(depth, label: str) -> float:
    try:
        value = float(depth)
    except (TypeError, ValueError, OverflowError):
        raise TypeError(f"{label}: depth must be a number, got {depth!r}") from None
    if not np.isfinite(value) or value < 0.0:
        raise ValueError(f"{label}: depth must be finite and >= 0, got {depth!r}")
    if value > limits.MAX_DEPTH_UV_SCALE:
        raise ValueError(f"{label}: " + limits.limit_error("depth", f"{value:g}", "MAX_DEPTH_UV_SCALE",
                                                           limits.MAX_DEPTH_UV_SCALE))
    return value


def load_height_image(path, invert: bool = False) -> np.ndarray:
    """Read an 8/16-bit grey or RGB(A)-equal image into float64 heights in ``[0, 1]``."""
    path = Path(path)
    img, scale = read_image(path, "height")
    if img.ndim == 3:
        channels = img.shape[2]
        if channels not in (3, 4):
            raise ValueError(f"{path}: height image has {channels} channels; expected grey, RGB or RGBA")
        rgb = img[..., :3]
        if not (np.array_equal(rgb[..., 0], rgb[..., 1]) and np.array_equal(rgb[..., 0], rgb[..., 2])):
            raise ValueError(f"{path}: height image is in colour (R, G, B differ); expected a grey image")
        img = rgb[..., 0]
    elif img.ndim != 2:
        raise ValueError(f"{path}: height image has shape {img.shape}; expected (H, W) or (H, W, 3)")
    heights = img.astype(np.float64) / scale
    return 1.0 - heights if invert else heights
