"""What ``donnelly`` and ``refined`` share: parameter checks, baking through the cache, the kernel call."""

from __future__ import annotations


import numpy as np

from ..bakers.cache import cached_bake
from ..bakers.euclidean import bake_euclidean, euclidean_params, resolve_map_size
from ..heightfield import HeightField
from ..method import ParallaxMethod, RayBuffers
from ._distance_trace import distance_trace

STOP_MODES = ("fixed", "adaptive")
STORAGES = ("float32", "uint8")


def normalise_map_size(value):
    """``"match"`` or a tuple of three positive ints (a TOML list is accepted); else ``ValueError``."""
    if isinstance(value, str):
        if value != "match":
            raise ValueError(f"map_size must be 'match' or [W, H, D], got {value!r}")
        return value
    if not isinstance(value, (list, tuple)) or len(value) != 3:
        raise ValueError(f"map_size must be 'match' or three positive integers [W, H, D], got {value!r}")
    out = []
    for x in value:
        if isinstance(x, (bool, np.bool_)) or not isinstance(x, (int, np.integer)) or x < 1:
            raise ValueError(f"map_size must be 'match' or three positive integers [W, H, D], got {value!r}")
        out.append(int(x))
    if out[0] * out[1] * out[2] > 2**28:
        raise ValueError(f"map_size {out} has more than 2^28 voxels")
    return tuple(out)


def check_common(params) -> None:
    object.__setattr__(params, "map_size", normalise_map_size(params.map_size))
    if params.stop not in STOP_MODES:
        raise ValueError(f"stop must be one of {STOP_MODES}, got {params.stop!r}")
    if params.storage not in STORAGES:
        raise ValueError(f"storage must be one of {STORAGES}, got {params.storage!r}")


def kernel_maps(primary, fallback=None):
    """What :meth:`run` needs: the maps stacked ``(M, D, H, W)`` (primary first, then the fallback if
    any), their scales ``(M,)``, and (for the caller) nothing else — one array, so the kernel picks a
    ray's map by an offset."""
    maps = [primary] if fallback is None else [primary, fallback]
    if any(m.values.shape != primary.values.shape or m.values.dtype != primary.values.dtype for m in maps):
        raise ValueError("primary and fallback maps must have the same shape and storage")
    shape = (len(maps),) + primary.values.shape
    # 4 spare bytes after the data: the kernel reads uint8 voxels through 32-bit loads
    flat = np.zeros(int(np.prod(shape)) * primary.values.itemsize + 4, dtype=np.uint8)
    values = flat[: flat.size - 4].view(primary.values.dtype).reshape(shape)
    for k, m in enumerate(maps):
        values[k] = m.values
    scales = np.array([m.scale for m in maps], dtype=np.float64)
    return values, scales


class DistanceMapMethod(ParallaxMethod):
    """Base of the two distance-map methods; :meth:`prepare` returns ``(maps, scales, max_slope)``
    (see :func:`kernel_maps`)."""

    def euclidean_map(self, heightfield: HeightField):
        p = self.params
        size = resolve_map_size(heightfield, p.map_size)
        key = euclidean_params(size, p.storage, p.safe)
        return cached_bake(heightfield, "euclidean", key, lambda: bake_euclidean(heightfield, size, p.storage, p.safe))

    def record_capacity(self, heightfield: HeightField) -> int:
        """Every sampled point plus the answer."""
        return self.params.iterations + 2

    def run(self, prepared, heightfield: HeightField, rays: RayBuffers, num_threads: int) -> None:
        maps, scales, max_slope = prepared
        p = self.params
        distance_trace(
            rays.uv0,
            rays.view,
            rays.uv,
            rays.w,
            rays.t,
            rays.hit,
            rays.iterations,
            rays.height_fetches,
            rays.map_fetches,
            heightfield.heights,
            heightfield.addressing == "repeat",
            float(heightfield.depth),
            float(heightfield.texel_scale),
            maps,
            scales,
            float(max_slope),
            int(p.iterations),
            p.stop == "adaptive",
            float(p.tolerance),
            rays.path,
            rays.path_len,
            int(num_threads),
        )
