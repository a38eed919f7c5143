"""On-disk cache of baked distance maps.

Key: SHA-256 of the height field's :meth:`~parallax.HeightField.digest`, the map kind, every bake
parameter and the format version (:data:`~parallax.bakers.distance_map.FORMAT_VERSION`).  Folder:
``$RASTER_CACHE_DIR`` if set, else ``~/.cache/parallax-raster``.  Files are written atomically
(temporary file in the same folder, then ``os.replace``), carry a checksum of their data and
metadata, and are verified on load: an unreadable, truncated, corrupt or stale entry (one whose
metadata does not match the request) is reported through :mod:`logging` (not ``warnings``: a
rebuilt cache entry is not the caller's problem) and rebuilt, never trusted.
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
from pathlib import Path

from .distance_map import FORMAT_VERSION, DistanceMap

__all__ = ["cache_dir", "cache_key", "cache_path", "cached_bake"]

log = logging.getLogger(__name__)


def cache_dir() -> Path:
    """``$RASTER_CACHE_DIR`` or ``~/.cache/parallax-raster``."""
    env = os.environ.get("RASTER_CACHE_DIR")
    return Path(env) if env else Path.home() / ".cache" / "parallax-raster"


def cache_key(digest: str, kind: str, params: dict) -> str:
    blob = json.dumps({"format": FORMAT_VERSION, "digest": digest, "kind": kind, "params": params}, sort_keys=True)
    return hashlib.sha256(blob.encode()).hexdigest()


def cache_path(digest: str, kind: str, params: dict) -> Path:
    return cache_dir() / f"{kind}-{cache_key(digest, kind, params)[:32]}.npz"


def cached_bake(heightfield, kind: str, params: dict, bake, use_cache: bool = True) -> DistanceMap:
    """The map ``bake()`` returns for ``(heightfield, kind, params)``, from the cache when valid."""
    digest = heightfield.digest()
    if not use_cache:
        return bake()
    path = cache_path(digest, kind, params)
    if path.exists():
        try:
            dm = DistanceMap.load(path)
            if dm.kind != kind or dm.heightfield_digest != digest or dm.params != params:
                raise ValueError("stale entry (baked for another height field or other parameters)")
            log.debug("distance-map cache hit: %s", path)
            return dm
        except (OSError, ValueError) as exc:
            log.warning("distance-map cache entry %s rejected (%s); rebuilding", path, exc)
    dm = bake()
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        dm.save(path)
    except OSError as exc:  # a read-only cache is not fatal: the bake is still good
        log.warning("cannot write distance-map cache entry %s (%s)", path, exc)
    return dm
