"""Textures: images loaded through imageio, sampled nearest / bilinear / trilinear.

Conventions (``docs/conventions.md``): ``u`` grows with the column, ``v`` with the row (row 0 is
the top row of the file); texel ``(i, j)`` has its centre at ``((i + 0.5)/W, (j + 0.5)/H)``.
Bilinear interpolation is between texel centres; ``repeat`` wraps, ``clamp`` holds the edge texel.
Colour images are decoded from sRGB to linear on load (``colorspace="srgb"``, the default for 8-bit
colour images); 16-bit and grey data default to linear.  Alpha is always linear.  The mip pyramid
(for ``trilinear``) is built on first use by 2x2 box filtering in linear space.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from . import _texture
from .io import read_image
from .threads import resolve_threads

__all__ = ["Texture", "FILTERS", "ADDRESSING", "srgb_to_linear", "linear_to_srgb", "SRGB8_LUT"]

FILTERS = {"nearest": 0, "bilinear": 1, "trilinear": 2}
ADDRESSING = ("repeat", "clamp")


def srgb_to_linear(c):
    """The sRGB electro-optical transfer function (IEC 61966-2-1), ``c`` in [0, 1]."""
    c = np.asarray(c, dtype=np.float64)
    return np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)


def linear_to_srgb(c):
    """Inverse of :func:`srgb_to_linear`, ``c`` in [0, 1]."""
    c = np.clip(np.asarray(c, dtype=np.float64), 0.0, 1.0)
    return np.where(c <= 0.0031308, c * 12.92, 1.055 * c ** (1 / 2.4) - 0.055)


#: Linear intensity (quantised to 1/65535) to 8-bit sRGB, for the encode kernel.
SRGB8_LUT = np.round(linear_to_srgb(np.arange(65536) / 65535.0) * 255.0).astype(np.uint8)


class Texture:
    """A float32 texture with a lazily built mip pyramid.

    Parameters
    ----------
    data : array_like, shape (H, W) or (H, W, C), C in 1..4
        Linear texel values (any real dtype; stored as float32).
    addressing : {"repeat", "clamp"}
    name : str, optional
        Source, used in error messages.
    """

    def __init__(self, data, addressing: str = "repeat", name: str | None = None):
        label = name or "texture"
        arr = np.asarray(data)
        if arr.dtype == bool or not (np.issubdtype(arr.dtype, np.floating) or np.issubdtype(arr.dtype, np.integer)):
            raise TypeError(f"{label}: texture data must be numeric, got {arr.dtype}")
        if arr.ndim == 2:
            arr = arr[:, :, None]
        if arr.ndim != 3 or not 1 <= arr.shape[2] <= 4 or arr.shape[0] == 0 or arr.shape[1] == 0:
            raise ValueError(f"{label}: texture must be (H, W) or (H, W, 1..4) and non-empty, got {np.shape(data)}")
        if not np.isfinite(arr).all():
            raise ValueError(f"{label}: texture holds NaN or infinite values")
        if addressing not in ADDRESSING:
            raise ValueError(f"{label}: addressing {addressing!r} is not one of {ADDRESSING}")
        self.addressing = addressing
        self.name = name
        self._channels = arr.shape[2]
        # Stored RGBA-padded (4 floats a texel) so that the kernels' channel loop is one vector op.
        padded = np.zeros(arr.shape[:2] + (4,), dtype=np.float32)
        padded[..., : self._channels] = arr
        self._levels = [padded]
        self._packed = None

    @classmethod
    def from_image(cls, path, addressing: str = "repeat", colorspace: str | None = None) -> "Texture":
        """Load an 8/16-bit grey, grey+alpha, RGB or RGBA image.

        ``colorspace``: ``"srgb"`` (decode colour channels to linear) or ``"linear"``; default
        ``"srgb"`` for 8-bit images, ``"linear"`` for 16-bit ones.
        """
        path = Path(path)
        img, scale = read_image(path, "texture")
        if colorspace is None:
            colorspace = "srgb" if img.dtype == np.uint8 else "linear"
        if colorspace not in ("srgb", "linear"):
            raise ValueError(f"{path}: colorspace {colorspace!r} is not 'srgb' or 'linear'")
        data = img.astype(np.float32) / np.float32(scale)
        if colorspace == "srgb":
            channels = 1 if data.ndim == 2 else data.shape[2]
            colour = channels if channels in (1, 3) else channels - 1  # the last of 2 or 4 is alpha
            if data.ndim == 2:
                data = srgb_to_linear(data).astype(np.float32)
            else:
                data[..., :colour] = srgb_to_linear(data[..., :colour])
        return cls(data, addressing=addressing, name=str(path))

    # -- properties ---------------------------------------------------------------------------
    @property
    def data(self) -> np.ndarray:
        """Level 0, (H, W, C) float32 (a view)."""
        return self._levels[0][..., : self._channels]

    @property
    def shape(self):
        """(H, W, C)."""
        return self._levels[0].shape[:2] + (self._channels,)

    @property
    def channels(self) -> int:
        return self._channels

    def mip_levels(self) -> list[np.ndarray]:
        """The mip pyramid (level 0 first, each (h, w, C)), built on first use: 2x2 box filter to 1x1.

        An odd dimension averages its pairs and folds the last texel into the last pair (weights
        1/4, 1/4, 1/2), so the size is halved rounding down and no texel is dropped.
        """
        while max(self._levels[-1].shape[:2]) > 1:
            self._levels.append(_downsample(self._levels[-1]))
            self._packed = None
        return [lv[..., : self._channels] for lv in self._levels]

    def _pack(self, levels: int):
        if self._packed is None or self._packed[0] < levels:
            use = self._levels[:levels]
            sizes = [lv.size for lv in use]
            offsets = np.concatenate([[0], np.cumsum(sizes)[:-1]]).astype(np.int64)
            packed = np.concatenate([lv.reshape(-1) for lv in use]).astype(np.float32)
            self._packed = (levels, packed, offsets,
                            np.array([lv.shape[1] for lv in use], dtype=np.int32),
                            np.array([lv.shape[0] for lv in use], dtype=np.int32))
        return self._packed[1:]

    # -- sampling -----------------------------------------------------------------------------
    def sample(self, uv, filter: str = "bilinear", duv_dx=None, duv_dy=None, num_threads=None) -> np.ndarray:
        """Filtered texel values at ``uv`` (N, 2): an (N, C) float32 array.

        ``trilinear`` needs ``duv_dx`` and ``duv_dy`` (N, 2): the screen derivatives of uv per pixel.
        """
        uv, dx, dy, kernel_inputs = self.kernel_inputs(uv, filter, duv_dx, duv_dy)
        out = np.empty((uv.shape[0], self.channels), dtype=np.float32)
        _texture.sample(*kernel_inputs, uv, dx, dy, out, FILTERS[filter], self.addressing == "repeat",
                        resolve_threads(num_threads))
        return out

    def kernel_inputs(self, uv, filter: str, duv_dx=None, duv_dy=None, dtype=None):
        """Checked ``(uv, duv_dx, duv_dy)`` arrays and the packed pyramid ``(texels, level offsets,
        level widths, level heights)`` that the sampling kernels take."""
        if filter not in FILTERS:
            raise ValueError(f"unknown texture filter {filter!r}; choose one of {', '.join(FILTERS)}")
        uv = np.asarray(uv)
        if dtype is None:
            dtype = np.float32 if uv.dtype == np.float32 else np.float64
        uv = np.ascontiguousarray(uv, dtype=dtype)
        if uv.ndim != 2 or uv.shape[1] != 2:
            raise ValueError(f"Texture.sample: uv must have shape (N, 2), got {uv.shape}")
        if filter == "trilinear":
            if duv_dx is None or duv_dy is None:
                raise ValueError("Texture.sample: trilinear filtering needs duv_dx and duv_dy")
            self.mip_levels()
            levels = len(self._levels)
            dx = np.ascontiguousarray(duv_dx, dtype=dtype)
            dy = np.ascontiguousarray(duv_dy, dtype=dtype)
            if dx.shape != uv.shape or dy.shape != uv.shape:
                raise ValueError("Texture.sample: duv_dx and duv_dy must have the shape of uv")
        else:
            levels = 1
            dx = dy = np.zeros((0, 2), dtype=dtype)
        return uv, dx, dy, self._pack(levels)

    def __repr__(self) -> str:
        H, W, C = self.shape
        src = f", name={self.name!r}" if self.name else ""
        return f"Texture({W}x{H}x{C}, addressing={self.addressing!r}{src})"


def _halve(a: np.ndarray, axis: int) -> np.ndarray:
    n = a.shape[axis]
    if n == 1:
        return a
    even = n - (n % 2)
    first = np.take(a, np.arange(0, even, 2), axis=axis)
    second = np.take(a, np.arange(1, even, 2), axis=axis)
    out = 0.5 * (first + second)
    if n % 2:
        last = np.take(a, [n - 1], axis=axis)
        tail = np.take(out, [out.shape[axis] - 1], axis=axis)
        idx = [slice(None)] * a.ndim
        idx[axis] = slice(out.shape[axis] - 1, out.shape[axis])
        out[tuple(idx)] = 0.5 * tail + 0.5 * last
    return out


def _downsample(level: np.ndarray) -> np.ndarray:
    return np.ascontiguousarray(_halve(_halve(level.astype(np.float64), 0), 1), dtype=np.float32)
