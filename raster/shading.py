"""Minimal shading: albedo (texture or colour), optional Lambert with one directional light, and
composition of the shaded fragments into an sRGB 8-bit frame."""

from __future__ import annotations

from dataclasses import dataclass

import math

import numpy as np

from . import _texture
from .fragments import Fragments
from .texture import FILTERS, SRGB8_LUT, Texture
from .threads import resolve_threads

__all__ = ["DirectionalLight", "shade", "compose", "to_srgb8", "encode_srgb8", "albedo_to_srgb8"]


@dataclass(frozen=True)
class DirectionalLight:
    """Light arriving along ``direction`` (world space, from the light towards the scene),
    with linear RGB ``colour`` (an intensity multiplier, may exceed 1)."""

    direction: tuple = (0.0, 0.0, -1.0)
    colour: tuple = (1.0, 1.0, 1.0)

    def unit_direction(self) -> np.ndarray:
        d = np.asarray(self.direction, dtype=np.float64)
        n = np.linalg.norm(d)
        if not np.isfinite(n) or n == 0:
            raise ValueError(f"DirectionalLight: direction {self.direction!r} must be a non-zero finite vector")
        return d / n


def _colour_values(value, what) -> list:
    """The three channels of a colour as Python floats; ValueError naming ``what`` otherwise.

    A list or tuple of numbers is read without NumPy: this runs on every frame, between kernels,
    where each NumPy call costs tens of microseconds with cold caches.  Anything else (an array,
    nested lists) goes through NumPy and is flattened.
    """
    channels = None
    if isinstance(value, (list, tuple)):
        try:
            channels = [float(c) for c in value]
        except (TypeError, ValueError):
            channels = None
    if channels is None:
        try:
            channels = [float(c) for c in np.asarray(value, dtype=np.float64).reshape(-1)]
        except (TypeError, ValueError):
            channels = []
    if len(channels) != 3 or not all(math.isfinite(c) and c >= 0.0 for c in channels):
        raise ValueError(f"{what} must be 3 finite non-negative numbers, got {value!r}")
    return channels


def _colour3(value, what) -> np.ndarray:
    return np.array(_colour_values(value, what))


def shade(fragments: Fragments, albedo, light: DirectionalLight | None = None, ambient: float = 0.1,
          filter: str = "bilinear", uv=None, normal=None, num_threads=None) -> np.ndarray:
    """Linear RGB (N, 3) float32 colour of each fragment.

    ``albedo``: a :class:`~raster.Texture` sampled at ``uv`` (default ``fragments.uv``) or an RGB
    colour.  With ``light``, Lambert: ``albedo * (ambient + max(0, N . -L) * light.colour)`` with
    ``normal`` (default ``fragments.normal``, which then must have been rasterized).
    """
    n = fragments.count
    if isinstance(albedo, Texture):
        uv = fragments.uv if uv is None else uv
        if uv is None:
            raise ValueError("shade: a textured albedo needs the fragments' 'uv' attribute")
        colour = albedo.sample(uv, filter=filter, duv_dx=fragments.duv_dx, duv_dy=fragments.duv_dy,
                               num_threads=num_threads)
        if colour.shape[1] == 1:
            colour = np.repeat(colour, 3, axis=1)
        elif colour.shape[1] == 2:
            colour = np.repeat(colour[:, :1], 3, axis=1)
        else:
            colour = np.ascontiguousarray(colour[:, :3])
    else:
        colour = np.broadcast_to(_colour3(albedo, "shade: albedo colour").astype(np.float32), (n, 3)).copy()
    if light is not None:
        normal = fragments.normal if normal is None else normal
        if normal is None:
            raise ValueError("shade: Lambert lighting needs the fragments' 'normal' attribute")
        lam = np.clip(-(np.asarray(normal, dtype=np.float32) @ light.unit_direction().astype(np.float32)), 0.0, None)
        factor = float(ambient) + lam[:, None] * _colour3(light.colour, "shade: light colour").astype(np.float32)
        colour *= factor.astype(np.float32)
    return colour


def compose(fragments: Fragments, colours: np.ndarray, background=(0.0, 0.0, 0.0), num_threads=None) -> np.ndarray:
    """(H, W, 3) float32 linear image: ``colours`` at the fragments' pixels, ``background`` elsewhere."""
    bg = _colour3(background, "compose: background").astype(np.float32)
    colours = np.ascontiguousarray(colours, dtype=np.float32)
    if colours.shape != (fragments.count, 3):
        raise ValueError(f"compose: expected ({fragments.count}, 3) colours, got {colours.shape}")
    image = np.empty((fragments.height * fragments.width, 3), dtype=np.float32)
    _texture.compose_scatter(fragments.pixel, colours, bg, image, resolve_threads(num_threads))
    return image.reshape(fragments.height, fragments.width, 3)


def encode_srgb8(image: np.ndarray, num_threads=None) -> np.ndarray:
    """Linear float image (H, W, C) to sRGB uint8 (clamped to [0, 1]; NaN becomes 0)."""
    image = np.ascontiguousarray(image, dtype=np.float32)
    H, W = image.shape[:2]
    flat = image.reshape(H * W, -1)
    out = np.empty(flat.shape, dtype=np.uint8)
    _texture.encode_scatter(np.arange(H * W, dtype=np.int32), flat, SRGB8_LUT, np.zeros(0, np.uint8), out,
                            resolve_threads(num_threads))
    return out.reshape(image.shape)


def to_srgb8(fragments: Fragments, colours: np.ndarray, background=(0.0, 0.0, 0.0), num_threads=None) -> np.ndarray:
    """:func:`compose` and :func:`encode_srgb8` in one pass: an (H, W, 3) uint8 sRGB frame."""
    bg8 = _background8(background)
    image = np.empty((fragments.height * fragments.width, 3), dtype=np.uint8)
    colours = np.ascontiguousarray(colours, dtype=np.float32)
    _texture.encode_scatter(fragments.pixel, colours, SRGB8_LUT, bg8, image, resolve_threads(num_threads))
    return image.reshape(fragments.height, fragments.width, 3)


def albedo_to_srgb8(fragments: Fragments, albedo: Texture, filter: str = "bilinear", background=(0.0, 0.0, 0.0),
                    uv=None, num_threads=None) -> np.ndarray:
    """The unlit frame in one pass: ``to_srgb8(fragments, shade(fragments, albedo))`` without the
    intermediate colour buffer (same filters, same encoding, identical bytes)."""
    uv = fragments.uv if uv is None else uv
    if uv is None:
        raise ValueError("albedo_to_srgb8: a textured albedo needs the fragments' 'uv' attribute")
    if albedo.channels < 3:
        return to_srgb8(fragments, shade(fragments, albedo, filter=filter, uv=uv, num_threads=num_threads),
                        background, num_threads)
    uv, dx, dy, kernel_inputs = albedo.kernel_inputs(uv, filter, fragments.duv_dx, fragments.duv_dy,
                                                     dtype=np.float32)
    image = np.empty((fragments.height * fragments.width, 3), dtype=np.uint8)
    _texture.sample_encode(*kernel_inputs, fragments.pixel, uv, dx, dy, FILTERS[filter],
                           albedo.addressing == "repeat", SRGB8_LUT, _background8(background), image,
                           resolve_threads(num_threads))
    return image.reshape(fragments.height, fragments.width, 3)


def _background8(background) -> np.ndarray:
    """The background's three sRGB bytes, encoded as the kernels encode (``SRGB8_LUT``)."""
    top = len(SRGB8_LUT) - 1
    return SRGB8_LUT[[int(min(c, 1.0) * top + 0.5) for c in _colour_values(background, "background")]]
