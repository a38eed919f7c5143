"""From a validated :class:`~renderer.scene.Scene` to an sRGB8 frame, its counters and its timings.

:func:`plan` decides, from the scene alone, which stages exist and which fragment attributes the
rasterizer interpolates; :class:`Pipeline` loads only the resources those stages read (textures,
height fields, methods) and :meth:`Pipeline.render` runs them::

    rasterize (one pass, or one per object with depth_offset)
      -> uv scale -> parallax (per material: method.resolve(select=that material's fragments))
      -> silhouette -> depth_offset (per-pixel depth test on the relief)
      -> albedo (bilinear, or trilinear with mipmap) -> lighting (+ self_shadow)
      -> compose (straight to the sRGB8 frame; with supersampling, to a linear frame that the
         supersample box filter reduces before encoding)

A stage the scene does not ask for is not in the plan: its attributes are not interpolated, its
resources are not loaded, and its counters are never bumped.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
from tqdm import tqdm

import parallax
from raster import Camera, Counters, Fragments, Mesh, MeshError, Texture, compose
from raster import transform as tf
from raster.text import one_line

from . import stages
from .effects import depth_offset as fx_depth
from .scene import Scene, SceneError, load_scene

__all__ = ["Plan", "plan", "Pipeline", "RenderResult", "render_scene", "STAGES"]

#: Every stage a pipeline may hold, in the order they run.
STAGES = ("raster", "parallax", "silhouette", "depth_offset", "albedo", "lighting", "self_shadow", "compose",
          "albedo_compose",
          "supersample")


@dataclass(frozen=True)
class Plan:
    """What a scene's pipeline holds: printable, and the thing tests inspect."""

    stages: tuple  # the stages built, in order (a subset of STAGES)
    attributes: tuple  # fragment attribute groups the rasterizer interpolates
    per_object_raster: bool  # one rasterization per object (depth_offset)
    parallax_materials: tuple  # materials whose fragments a method resolves
    albedo_filter: str  # "bilinear" or "trilinear"
    frame: tuple  # (width, height) rendered, before the supersampling box filter
    supersampling: int


def plan(scene: Scene) -> Plan:
    fx = scene.effects
    used = [scene.materials[o.material] for o in scene.objects]
    names = list(dict.fromkeys(m.name for m in used))
    mats = [scene.materials[n] for n in names]
    traced = tuple(m.name for m in mats if m.has_parallax)
    lighting = "lighting" in fx
    shadow = "self_shadow" in fx and bool(traced)
    depth = "depth_offset" in fx and bool(traced)
    silhouette = "silhouette" in fx and bool(traced)
    stages = ["raster"]
    if traced:
        stages.append("parallax")
    if silhouette:
        stages.append("silhouette")
    if depth:
        stages.append("depth_offset")
    k = scene.output.supersampling
    mipmap = "mipmap" in fx and any(m.albedo is not None for m in mats)
    # One pass can sample the albedo and encode it straight into the frame: one material, unlit,
    # a bilinear texture, no supersampling (the colour buffer a frame would otherwise write and
    # read back is then never built; RenderResult.image computes the colours if asked).
    fused = len(mats) == 1 and mats[0].albedo is not None and not lighting and not mipmap and k == 1
    if fused:
        stages.append("albedo_compose")
    else:
        stages.append("albedo")
        if lighting:
            stages.append("lighting")
        if shadow:
            stages.append("self_shadow")
        stages.append("compose")
    if k > 1:
        stages.append("supersample")
    attrs = []
    if traced or any(m.albedo is not None for m in mats) or (lighting and any(m.normal_map is not None for m in mats)):
        attrs.append("uv")
    if mipmap:
        attrs.append("uv_derivatives")
    if traced:
        attrs.append("view")
    if lighting:
        attrs += ["frame", "position"]
    if depth:
        attrs += ["position", "triangle_id"]
    if len(names) > 1 and not depth:
        attrs.append("object_id")
    return Plan(
        stages=tuple(stages),
        attributes=tuple(dict.fromkeys(attrs)),
        per_object_raster=depth,
        parallax_materials=traced,
        albedo_filter="trilinear" if mipmap else "bilinear",
        frame=(scene.output.width * k, scene.output.height * k),
        supersampling=k,
    )


@dataclass
class RenderResult:
    """The rendered frame: ``srgb8()`` (H, W, 3) uint8, the output, encoded by the timed ``compose``
    (or ``supersample``) stage; ``image`` (H, W, 3) float32 linear RGB at the output size, composed
    on first use from the fragments' linear colours (a frame that only goes to a PNG never builds
    it); ``counters`` per output pixel; ``timings`` milliseconds per stage (plus ``total``);
    ``fragments`` the visible fragments of the rendered frame (supersampled size), with
    ``material`` (N,) their material index into ``material_names``."""

    counters: Counters
    timings: dict
    plan: Plan
    fragments: Fragments
    material: np.ndarray
    material_names: tuple
    frame8: np.ndarray  # the sRGB8 frame
    colour: np.ndarray | None = None  # (N, 3) linear colours of ``fragments`` (no supersampling)
    background: tuple = (0.0, 0.0, 0.0)
    linear: np.ndarray | None = None  # the linear frame, once composed
    colour_source: object = None  # computes ``colour`` when the frame was encoded without it

    @property
    def image(self) -> np.ndarray:
        if self.linear is None:
            if self.colour is None and self.colour_source is not None:
                self.colour = self.colour_source()
            self.linear = compose(self.fragments, self.colour, background=self.background)
        return self.linear

    def srgb8(self) -> np.ndarray:
        """The sRGB8 frame (H, W, 3) uint8, as the render encoded it."""
        return self.frame8


class _NoBar:
    """The progress bar of a render that shows none."""

    def update(self, n=1):
        pass

    def close(self):
        pass


_NO_BAR = _NoBar()


@dataclass
class _Material:
    spec: object
    albedo: Texture | None = None
    heightfield: parallax.HeightField | None = None
    height_texture: Texture | None = None
    normal_map: Texture | None = None
    method: parallax.ParallaxMethod | None = None


def _model_matrix(obj) -> np.ndarray:
    rx, ry, rz = obj.rotate
    sx, sy, sz = obj.scale
    return tf.translate(*obj.translate) @ tf.rotate("z", rz) @ tf.rotate("y", ry) @ tf.rotate("x", rx) @ tf.scale(sx, sy, sz)


def _build_mesh(obj) -> Mesh:
    p = obj.params
    if obj.shape == "plane":
        return Mesh.plane(size=p["size"], tiles=p["tiles"], subdivisions=p["subdivisions"], name=obj.name)
    if obj.shape == "cube":
        return Mesh.cube(size=p["size"], name=obj.name)
    if obj.shape == "sphere":
        return Mesh.uv_sphere(radius=p["radius"], segments=p["segments"], rings=p["rings"], name=obj.name)
    if obj.shape == "cylinder":
        return Mesh.cylinder(radius=p["radius"], height=p["height"], segments=p["segments"], name=obj.name)
    return Mesh.from_obj(obj.obj, name=obj.name)


class Pipeline:
    """The stages a scene asks for, with the resources they read loaded once (renders may repeat).

    ``counters``: bump the per-pixel cost counters (``RenderResult.counters``).  Without them a
    render allocates no per-pixel counter arrays and keeps no per-fragment counts (the command line
    counts only for ``--counters`` and ``--heatmap``); the result's counters then hold no counter,
    only the covered pixels.  ``counting`` holds the choice and may be changed between renders.
    """

    def __init__(self, scene: Scene, num_threads: int | None = None, counters: bool = True):
        self.scene = scene
        self.plan = plan(scene)
        self.num_threads = num_threads
        self.counting = bool(counters)
        file = str(scene.path)
        fx = scene.effects
        lighting = "lighting" in fx
        self.material_names = tuple(dict.fromkeys(o.material for o in scene.objects))
        self.materials: list[_Material] = []
        for name in self.material_names:
            spec = scene.materials[name]
            res = _Material(spec)
            where = f"materials.{name}"
            try:
                if spec.albedo is not None:
                    key = "albedo"
                    res.albedo = Texture.from_image(spec.albedo, addressing=spec.addressing)
                needs_height = spec.has_parallax or (lighting and spec.height is not None and spec.normal_map is None)
                if needs_height:
                    key = "height"
                    res.heightfield = parallax.HeightField.from_image(spec.height, spec.depth, spec.addressing,
                                                                      invert=spec.invert)
                if lighting and spec.normal_map is not None:
                    key = "normal_map"
                    res.normal_map = Texture.from_image(spec.normal_map, addressing=spec.addressing, colorspace="linear")
                    if res.normal_map.channels < 3:
                        raise ValueError(f"{spec.normal_map}: a normal map needs RGB (x, y, z) channels, this image "
                                         f"has {res.normal_map.channels} ({'grey' if res.normal_map.channels == 1 else 'grey+alpha'})")
                elif lighting and res.heightfield is not None:
                    res.height_texture = Texture(res.heightfield.heights, addressing=spec.addressing)
                if spec.has_parallax:
                    key = "method"
                    res.method = parallax.get(spec.method.name, **spec.method.params)
            except (OSError, ValueError, TypeError) as exc:
                raise SceneError(f"{file}: {where}.{key}: {one_line(exc)}") from None
            self.materials.append(res)
        index = {n: i for i, n in enumerate(self.material_names)}
        self.object_material = np.array([index[o.material] for o in scene.objects], dtype=np.int32)
        self.items = []
        self.texture_scale = []
        for i, obj in enumerate(scene.objects):
            try:
                # In world space once: the rasterizer would otherwise transform the mesh again for
                # every frame (a few small NumPy calls, 0.4 ms of serial time right after the
                # previous frame's kernels have emptied the caches).
                world = _build_mesh(obj).transformed(_model_matrix(obj))
                if self.plan.per_object_raster:
                    su, sv = scene.materials[obj.material].uv_scale
                    self.texture_scale.append(fx_depth.triangle_texture_scale(world, (su, sv)).astype(np.float64))
            except (MeshError, ValueError, OSError) as exc:
                raise SceneError(f"{file}: objects[{i}]{'.obj' if obj.obj else ''}: {one_line(exc)}") from None
            self.items.append((world, None))
        c = scene.camera
        W, H = self.plan.frame
        try:
            self.camera = Camera(eye=c.eye, target=c.target, up=c.up, fov_y=c.fov_y, aspect=W / H, near=c.near, far=c.far)
        except ValueError as exc:
            raise SceneError(f"{file}: camera: {one_line(exc)}") from None
        self.resources = stages.Resources(scene, self.materials, self.items, self.object_material, self.texture_scale,
                                          self.camera)

    # -- rendering ------------------------------------------------------------------------------
    def render(self, progress: bool = False) -> RenderResult:
        """Run the plan's stages once (:mod:`renderer.stages`); ``progress`` shows a bar per stage."""
        plan, res = self.plan, self.resources
        frame = stages.Frame(plan, Counters(*plan.frame), self.num_threads, {s: 0.0 for s in plan.stages},
                             counting=self.counting)
        # A bar only when shown: building even a disabled one costs a frame tens of microseconds.
        bar = (tqdm(total=len(plan.stages), desc=self.scene.path.name, unit="stage", leave=False, disable=None)
               if progress else _NO_BAR)
        t_start = time.perf_counter()
        parts = stages.rasterize(frame, res)
        bar.update(1)
        buffers = [stages.resolve_surface(frame, res, fr) for fr in parts]
        bar.update(sum(s in plan.stages for s in ("parallax", "silhouette", "depth_offset")))
        surface = stages.merge_surfaces(frame, res, buffers)
        background = self.scene.output.background
        if "albedo_compose" in plan.stages:
            composed = stages.albedo_compose(frame, res, surface, background)
            colour = None
        else:
            colour = stages.shade(frame, res, surface)
            bar.update(sum(s in plan.stages for s in ("albedo", "lighting", "self_shadow")))
            composed = stages.compose_frame(frame, surface, colour, background)
        bar.update(1 + (plan.supersampling > 1))
        bar.close()
        frame.timings["total"] = 1e3 * (time.perf_counter() - t_start)
        result = RenderResult(composed.counters, frame.timings, plan, surface.fragments, surface.material,
                              self.material_names, composed.frame8, colour=colour if composed.linear is None else None,
                              background=tuple(background), linear=composed.linear)
        if colour is None and composed.linear is None:  # the fused pass: the colours only if asked for
            result.colour_source = lambda: stages.shade(stages.Frame(plan, Counters(*plan.frame), self.num_threads),
                                                        res, surface)
        return result


def render_scene(path, overrides=(), method=None, num_threads=None, progress=False, counters=True) -> RenderResult:
    """Load, plan and render the scene file ``path`` once (``counters``: as :class:`Pipeline`'s)."""
    return Pipeline(load_scene(path, overrides, method), num_threads=num_threads,
                    counters=counters).render(progress=progress)


