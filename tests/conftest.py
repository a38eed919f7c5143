"""Shared fixtures: the project root, the bundled textures, and a private bake cache per test run."""

from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
TEXTURES = ROOT / "scenes" / "textures"


@pytest.fixture(scope="session")
def textures_dir() -> Path:
    return TEXTURES


@pytest.fixture(autouse=True, scope="session")
def _private_cache(tmp_path_factory):
    """Bakes made by the tests go to a throw-away cache, never the user's."""
    import os

    path = tmp_path_factory.mktemp("bake-cache")
    old = os.environ.get("RASTER_CACHE_DIR")
    os.environ["RASTER_CACHE_DIR"] = str(path)
    yield path
    if old is None:
        os.environ.pop("RASTER_CACHE_DIR", None)
    else:
        os.environ["RASTER_CACHE_DIR"] = old
