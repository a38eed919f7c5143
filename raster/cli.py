"""The ``raster`` command line lives in :mod:`renderer.cli` (the layer that knows both ``raster`` and
``parallax``); this module keeps the ``raster.cli:main`` entry point and ``python -m raster``."""

from renderer.cli import UsageError, build_parser, bundled_scenes_dir, main

__all__ = ["main", "build_parser", "bundled_scenes_dir", "UsageError"]
