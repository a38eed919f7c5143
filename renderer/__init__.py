"""Scene files, the render pipeline and the effects a scene may ask for.

This package is the only place (with its command line) that knows both :mod:`raster` (geometry,
fragments, textures) and :mod:`parallax` (height fields and methods)::

    scene file -> renderer.scene.load_scene -> Scene (plain dataclasses)
               -> renderer.pipeline.Pipeline(scene) (only the stages the scene asks for)
               -> Pipeline.render() -> RenderResult (linear image, Counters, per-stage timings)
"""

from .scene import Scene, SceneError, load_scene, parse_scene
from .pipeline import Pipeline, RenderResult, render_scene

__all__ = ["Scene", "SceneError", "load_scene", "parse_scene", "Pipeline", "RenderResult", "render_scene"]
