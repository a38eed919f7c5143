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
from dataclasses import dataclass, field

import numpy as np

from raster.threads import resolve_threads

from ._box_distance import quantise_sqrt_u8

__all__ = ["DistanceMap", "quantise", "FORMAT_VERSION", "STORAGES"]

#: Bumped whenever a bake's construction or the file layout changes: old cache entries go stale.
FORMAT_VERSION = 6
STORAGES = ("float32", "uint8")


def quantise(dist: np.ndarray, storage: str, value_range: float) -> tuple[np.ndarray, float]:
    """``(values, scale)`` storing ``dist`` (texture units, >= 0) as ``storage``, never overstating.

    ``float32``: the distance rounded toward zero to float32, ``scale = 1``.
    ``uint8``: ``q = floor(255 * sqrt(min(dist / value_range, 1)))``, meaning ``q^2 * scale`` with
    ``scale = value_range / 255^2`` (module docstring).
    """
    dist = np.asarray(dist, dtype=np.float64)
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

    ``values`` (D, H, W) float32 or uint8; ``kind`` ``"euclidean"``, ``"refined"`` (the paper's) or
    ``"cone"`` (a direction bin); ``params`` the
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
        """Parse and verify; any damage raises ``ValueError``."""
        try:
            with np.load(io.BytesIO(data), allow_pickle=False) as z:
                values = np.ascontiguousarray(z["values"])
                meta = json.loads(z["meta"].tobytes().decode())
        except Exception as exc:  # zipfile, numpy and json each raise their own types
            raise ValueError(f"unreadable distance map ({type(exc).__name__}: {exc})") from None
        if meta.get("format") != FORMAT_VERSION:
            raise ValueError(f"distance map format {meta.get('format')!r}, expected {FORMAT_VERSION}")
        dm = cls(
            values=values,
            kind=meta["kind"],
            params=meta["params"],
            scale=float(meta["scale"]),
            bake_seconds=float(meta["bake_seconds"]),
            heightfield_digest=meta["heightfield_digest"],
            extra=meta.get("extra", {}),
        )
        if dm.checksum() != meta.get("checksum"):
            raise ValueError("distance map checksum mismatch (corrupt file)")
        return dm

    def save(self, path) -> None:
        """Write atomically (temporary file in the same folder, then ``os.replace``)."""
        from raster.io import atomic_write_bytes

        atomic_write_bytes(path, self.to_bytes())

    @classmethod
    def load(cls, path) -> "DistanceMap":
        with open(path, "rb") as f:
            return cls.from_bytes(f.read())

    def __repr__(self) -> str:
        D, H, W = self.shape
        return (
            f"DistanceMap({self.kind}, {W}x{H}x{D}, {self.values.dtype}, scale={self.scale:.3g}, "
            f"{self.nbytes / 2**20:.2f} MiB, baked in {self.bake_seconds:.2f} s)"
        )
