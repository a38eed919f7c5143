"""Supersampling (``output.supersampling = k``): render at ``k`` times the size, box-filter in
linear space, then encode.  Counters are summed over each output pixel's ``k x k`` samples (the
cost of the pixel), and a pixel counts as covered when any of its samples is."""

from __future__ import annotations

import numpy as np

from raster import Counters

__all__ = ["downsample", "downsample_counters"]


def downsample(image: np.ndarray, k: int) -> np.ndarray:
    """Box filter of ``k x k`` blocks of an (kH, kW, C) linear image."""
    if k == 1:
        return image
    H, W = image.shape[0] // k, image.shape[1] // k
    return image.reshape(H, k, W, k, -1).mean(axis=(1, 3), dtype=np.float64).astype(np.float32)


def downsample_counters(counters: Counters, k: int) -> Counters:
    if k == 1:
        return counters
    W, H = counters.width // k, counters.height // k
    out = Counters(W, H)
    for name in counters.names():
        out.array(name)[...] = counters[name].reshape(H, k, W, k).sum(axis=(1, 3))
    if counters.covered is not None:
        out.covered = counters.covered.reshape(H, k, W, k).any(axis=(1, 3))
    return out
