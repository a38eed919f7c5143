"""The baked distance map: one 3-D array over the relief volume and what it was baked from.

Layout (both kinds, ``docs/conventions.md`` "Distance maps"): ``values[k, j, i]`` is voxel
``(i, j, k)`` of a ``(D, H, W)`` grid over ``(w, v, u)``; its centre is
``((i + 0.5) / W, (j + 0.5) / H, (k + 0.5) / D)`` in ``(u, v, w)``.  A stored value ``x`` means the
physical distance ``x * scale`` in texture units (``w`` spans ``depth``).  ``float32`` maps store
the distance itself (``scale = 1``); ``uint8`` maps store ``q = floor(255 * sqrt(min(dist / range, 1)))``
and mean ``q^2 * scale`` with ``scale = range / 255^2`` — rounded *down*, so quantisation never
overstates a distance.  The square-root code spends its 256 levels where a sphere tracer needs them:
its steps are a fixed fraction of the distance, so the relative precision matters (about ``2 / q``:
0.1 texel at one texel from the surface of an 82-texel relief, against 0.3 for a linear code), and a
bin map, whose range is 16 depths, keeps small distances (a linear code would store 0 below five
texels).  The kernels read ``q`` and square it.
"""

from __future__ import annotations

import hashlib
import io
import json
import math
import os
import zipfile
from dataclasses import dataclass, field

import numpy as np
from numpy.lib import format as npy

from raster import limits
from raster.io import atomic_write_bytes
from raster.threads import resolve_threads

from ._box_distance import quantise_sqrt_u8

__all__ = ["DistanceMap", "quantise", "FORMAT_VERSION", "STORAGES", "KINDS"]

#: Bumped whenever a bake's construction or the file layout changes: old cache entries go stale.
FORMAT_VERSION = 6
STORAGES = ("float32", "uint8")
#: What a map can be: Donnelly's Euclidean map, the paper's refined map, a direction bin's map, a
#: cone map of cone step mapping (``parallax/bakers/cone_step.py``: one ratio per region, not a distance).
KINDS = ("euclidean", "refined", "cone", "cone_step")


def _check_archive(data: bytes) -> None:
    """Refuse an archive whose arrays would be too large before any of them is decompressed: each
    member's uncompressed size (zip directory) and the size its ``.npy`` header declares must stay
    within :data:`raster.limits.MAX_MAP_ARRAY_BYTES` (so a zip bomb or a header that claims a huge
    shape costs nothing).  Unreadable archives are left to ``np.load`` (it says why)."""
    try:
        zf = zipfile.ZipFile(io.BytesIO(data))
    except (zipfile.BadZipFile, OSError, ValueError):
        return
    with zf:
        for info in zf.infolist():
            if info.file_size > limits.MAX_MAP_ARRAY_BYTES:
                raise ValueError(limits.limit_error(f"the distance map's array {info.filename!r}",
                                                    f"{info.file_size} bytes uncompressed", "MAX_MAP_ARRAY_BYTES",
                                                    limits.MAX_MAP_ARRAY_BYTES))
            if not info.filename.endswith(".npy"):
                continue
            try:
                with zf.open(info) as f:
                    version = npy.read_magic(f)
                    read = npy.read_array_header_1_0 if version == (1, 0) else npy.read_array_header_2_0
                    shape, _, dtype = read(f)
            except Exception:  # a damaged header: np.load reports it
                continue
            declared = math.prod(shape) * dtype.itemsize
            if declared > limits.MAX_MAP_ARRAY_BYTES or declared > info.file_size:
                raise ValueError(f"the distance map's array {info.filename!r} declares shape {shape} of {dtype} "
                                 f"({declared} bytes) but holds {info.file_size} bytes (the limit is "
                                 f"MAX_MAP_ARRAY_BYTES = {limits.MAX_MAP_ARRAY_BYTES}, raster/limits.py)")


def quantise(dist: np.ndarray, storage: str, value_range: float) -> tuple[np.ndarray, float]:
    """``(values, scale)`` storing ``dist`` (texture units, >= 0; float32 or float64) as ``storage``,
    never overstating.

    ``float32``: the distance rounded toward zero to float32, ``scale = 1``.
    ``uint8``: ``q = floor(255 * sqrt(min(dist / value_range, 1)))``, meaning ``q^2 * scale`` with
    ``scale = value_range / 255^2`` (module docstring).
    """
    dist = np.asarray(dist)
    if dist.dtype != np.float32 or storage != "uint8":  # the uint8 code reads float32 as it is
        dist = dist.astype(np.float64, copy=False)
    if storage == "float32":
        values = dist.astype(np.float32)
        # float32 rounding to nearest may round up: step down one ulp where it did.
        over = values.astype(np.float64) > dist
        values[over] = np.nextafter(values[over], np.float32(0))
        return np.ascontiguousarray(values), 1.0
    if storage == "uint8":
        if not value_range > 0:
            raise ValueError(f"uint8 storage needs a positive value range, got {value_range!r}")
        flat = np.ascontiguousarray(dist).reshape(-1)
        values = np.empty(flat.shape, dtype=np.uint8)
        scale = quantise_sqrt_u8(flat, float(value_range), values, resolve_threads(None))
        return values.reshape(dist.shape), scale
    raise ValueError(f"storage must be one of {STORAGES}, got {storage!r}")


@dataclass
class DistanceMap:
    """A baked distance map.

    ``values`` (D, H, W) float32 or uint8; ``kind`` ``"euclidean"``, ``"refined"`` (the paper's),
    ``"cone"`` (a direction bin) or ``"cone_step"`` (a cone map's ratios, ``cone_step.py``); ``params`` the
    bake parameters (JSON-able dict, part of the cache key); ``scale`` texture units per stored unit;
    ``bake_seconds`` wall time of the bake; ``heightfield_digest`` the :meth:`HeightField.digest`
    it was baked from; ``extra`` derived numbers the tracer needs (JSON-able, e.g. the refined map's
    ``max_slope``).
    """

    values: np.ndarray
    kind: str
    params: dict
    scale: float
    bake_seconds: float
    heightfield_digest: str
    extra: dict = field(default_factory=dict)

    @property
    def nbytes(self) -> int:
        return int(self.values.nbytes)

    @property
    def shape(self) -> tuple[int, int, int]:
        """``(D, H, W)``."""
        return tuple(self.values.shape)

    def distances(self) -> np.ndarray:
        """The stored distances in texture units, float64 (``values * scale``; uint8 ``values^2 * scale``)."""
        v = self.values.astype(np.float64)
        return (v * v if self.values.dtype == np.uint8 else v) * self.scale

    def metadata(self) -> dict:
        return {
            "format": FORMAT_VERSION,
            "kind": self.kind,
            "params": self.params,
            "scale": self.scale,
            "bake_seconds": self.bake_seconds,
            "heightfield_digest": self.heightfield_digest,
            "extra": self.extra,
            "dtype": str(self.values.dtype),
            "shape": list(self.values.shape),
        }

    def checksum(self) -> str:
        """SHA-256 of the values and the metadata (what a load verifies)."""
        h = hashlib.sha256()
        h.update(json.dumps(self.metadata(), sort_keys=True).encode())
        h.update(np.ascontiguousarray(self.values).tobytes())
        return h.hexdigest()

    # -- files ---------------------------------------------------------------------------------
    def to_bytes(self) -> bytes:
        meta = self.metadata()
        meta["checksum"] = self.checksum()
        buf = io.BytesIO()
        np.savez(buf, values=self.values, meta=np.frombuffer(json.dumps(meta, sort_keys=True).encode(), dtype=np.uint8))
        return buf.getvalue()

    @classmethod
    def from_bytes(cls, data: bytes) -> "DistanceMap":
        """Parse and verify; any damage raises ``ValueError``.

        Verified: the archive's two arrays (their declared sizes checked against
        :data:`raster.limits.MAX_MAP_ARRAY_BYTES` from the zip directory and the ``.npy`` headers
        before anything is decompressed), the format version, the checksum, and then the data
        themselves (:meth:`validate`): a file with a valid checksum may still hold NaN.
        """
        _check_archive(data)
        try:
            with np.load(io.BytesIO(data), allow_pickle=False) as z:
                values = np.ascontiguousarray(z["values"])
                meta = json.loads(z["meta"].tobytes().decode())
        except Exception as exc:  # zipfile, numpy and json each raise their own types
            raise ValueError(f"unreadable distance map ({type(exc).__name__}: {exc})") from None
        if not isinstance(meta, dict):
            raise ValueError("unreadable distance map (its metadata is not a JSON object)")
        if meta.get("format") != FORMAT_VERSION:
            raise ValueError(f"distance map format {meta.get('format')!r}, expected {FORMAT_VERSION}")
        try:
            dm = cls(
                values=values,
                kind=meta["kind"],
                params=meta["params"],
                scale=float(meta["scale"]),
                bake_seconds=float(meta["bake_seconds"]),
                heightfield_digest=meta["heightfield_digest"],
                extra=meta.get("extra", {}),
            )
        except (KeyError, TypeError, ValueError, OverflowError) as exc:
            raise ValueError(f"unreadable distance map metadata ({type(exc).__name__}: {exc})") from None
        if dm.checksum() != meta.get("checksum"):
            raise ValueError("distance map checksum mismatch (corrupt file)")
        dm.validate()
        return dm

    def validate(self) -> "DistanceMap":
        """Check that the map is one the tracer may read; ``ValueError`` says what is wrong.

        ``values`` (D, H, W) non-empty, ``float32`` or ``uint8`` (the storage its parameters name),
        every distance finite and >= 0, ``scale`` finite and positive, the shape the one its
        parameters name (``map_size`` ``[W, H, D]``), ``kind`` a known kind and ``extra["read"]``
        ``"nearest"`` or ``"trilinear"``.  The checksum only proves that a file is the one written;
        this proves that what was written is a distance map.
        """
        v = self.values
        if not isinstance(v, np.ndarray) or v.ndim != 3 or v.size == 0:
            raise ValueError(f"distance map values must be a non-empty (D, H, W) array, got shape {np.shape(v)}")
        if v.dtype not in (np.dtype(np.float32), np.dtype(np.uint8)):
            raise ValueError(f"distance map values must be float32 or uint8, got {v.dtype}")
        if v.size > limits.MAX_BAKE_VOXELS:
            D, H, W = v.shape
            raise ValueError(limits.limit_error(f"the distance map's voxel count ({W}x{H}x{D})", v.size,
                                                "MAX_BAKE_VOXELS", limits.MAX_BAKE_VOXELS))
        if self.kind not in KINDS:
            raise ValueError(f"distance map kind {self.kind!r} is not one of {KINDS}")
        if not isinstance(self.params, dict) or not isinstance(self.extra, dict):
            raise ValueError("distance map parameters and extra figures must be JSON objects")
        if not (math.isfinite(self.scale) and self.scale > 0):
            raise ValueError(f"distance map scale must be finite and positive, got {self.scale!r}")
        if v.dtype == np.float32:
            bad = ~np.isfinite(v) | (v < 0)
            if bad.any():
                k, j, i = (int(x) for x in np.argwhere(bad)[0])
                raise ValueError(f"distance map holds {int(bad.sum())} distances that are NaN, infinite or negative "
                                 f"(the first at voxel (u {i}, v {j}, w {k}): {float(v[k, j, i])!r}); distances must be "
                                 "finite and >= 0")
        storage = self.params.get("storage")
        if storage is not None and storage != str(v.dtype):
            raise ValueError(f"distance map values are {v.dtype} but its parameters say storage {storage!r}")
        size = self.params.get("map_size")
        D, H, W = v.shape
        if size is not None and list(size) != [W, H, D]:
            raise ValueError(f"distance map values are {W}x{H}x{D} voxels but its parameters say map_size {size!r}")
        if self.extra.get("read", "nearest") not in ("nearest", "trilinear"):
            raise ValueError(f"distance map read mode {self.extra.get('read')!r} is not 'nearest' or 'trilinear'")
        return self

    def save(self, path) -> None:
        """Write atomically (temporary file in the same folder, then ``os.replace``)."""
        atomic_write_bytes(path, self.to_bytes())

    @classmethod
    def load(cls, path) -> "DistanceMap":
        """Read and verify (:meth:`from_bytes`) a map file; a file over
        :data:`raster.limits.MAX_MAP_FILE_BYTES` is refused before it is read."""
        with open(path, "rb") as f:
            size = os.fstat(f.fileno()).st_size
            if size > limits.MAX_MAP_FILE_BYTES:
                raise ValueError(limits.limit_error("the distance map file's size", f"{size} bytes",
                                                    "MAX_MAP_FILE_BYTES", limits.MAX_MAP_FILE_BYTES))
            return cls.from_bytes(f.read(limits.MAX_MAP_FILE_BYTES + 1))

    def __repr__(self) -> str:
        D, H, W = self.shape
        return (
            f"DistanceMap({self.kind}, {W}x{H}x{D}, {self.values.dtype}, scale={self.scale:.3g}, "
            f"{self.nbytes / 2**20:.2f} MiB, baked in {self.bake_seconds:.2f} s)"
        )
