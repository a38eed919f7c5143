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

import math
import time
from contextlib import contextmanager
from dataclasses import dataclass, fields

import numpy as np

import parallax
from raster import Camera, Counters, Fragments, Mesh, MeshError, Texture, compose, encode_srgb8, rasterize, to_srgb8
from raster import transform as tf

from .effects import depth_offset as fx_depth
from .effects import lighting as fx_light
from .effects import mipmap as fx_mip
from .effects import self_shadow as fx_shadow
from .effects import silhouette as fx_sil
from .effects import supersample as fx_ss
from .scene import Scene, SceneError

__all__ = ["Plan", "plan", "Pipeline", "RenderResult", "render_scene", "STAGES"]

#: Every stage a pipeline may hold, in the order they run.
STAGES = ("raster", "parallax", "silhouette", "depth_offset", "albedo", "lighting", "self_shadow", "compose",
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
    stages.append("albedo")
    if lighting:
        stages.append("lighting")
    if shadow:
        stages.append("self_shadow")
    stages.append("compose")
    k = scene.output.supersampling
    if k > 1:
        stages.append("supersample")
    attrs = []
    if traced or any(m.albedo is not None for m in mats) or (lighting and any(m.normal_map is not None for m in mats)):
        attrs.append("uv")
    mipmap = "mipmap" in fx and any(m.albedo is not None for m in mats)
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

    @property
    def image(self) -> np.ndarray:
        if self.linear is None:
            self.linear = compose(self.fragments, self.colour, background=self.background)
        return self.linear

    def srgb8(self, num_threads=None) -> np.ndarray:
        return self.frame8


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
    """The stages a scene asks for, with the resources they read loaded once (renders may repeat)."""

    def __init__(self, scene: Scene, num_threads: int | None = None):
        self.scene = scene
        self.plan = plan(scene)
        self.num_threads = num_threads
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
                raise SceneError(f"{file}: {where}.{key}: {_one_line(exc)}") from None
            self.materials.append(res)
        index = {n: i for i, n in enumerate(self.material_names)}
        self.object_material = np.array([index[o.material] for o in scene.objects], dtype=np.int32)
        self.items = []
        self.texture_scale = []
        for i, obj in enumerate(scene.objects):
            try:
                mesh = _build_mesh(obj)
                matrix = _model_matrix(obj)
                if self.plan.per_object_raster:
                    su, sv = scene.materials[obj.material].uv_scale
                    world = mesh.transformed(matrix)
                    self.texture_scale.append(fx_depth.triangle_texture_scale(world, (su, sv)).astype(np.float64))
            except (MeshError, ValueError, OSError) as exc:
                raise SceneError(f"{file}: objects[{i}]{'.obj' if obj.obj else ''}: {_one_line(exc)}") from None
            self.items.append((mesh, matrix))
        c = scene.camera
        W, H = self.plan.frame
        try:
            self.camera = Camera(eye=c.eye, target=c.target, up=c.up, fov_y=c.fov_y, aspect=W / H, near=c.near, far=c.far)
        except ValueError as exc:
            raise SceneError(f"{file}: camera: {_one_line(exc)}") from None

    # -- rendering ------------------------------------------------------------------------------
    def render(self, progress: bool = False) -> RenderResult:
        from tqdm import tqdm

        scene, pl, threads = self.scene, self.plan, self.num_threads
        fx = scene.effects
        W, H = pl.frame
        counters = Counters(W, H)
        timings = {s: 0.0 for s in pl.stages}
        bar = tqdm(total=len(pl.stages), desc=scene.path.name, unit="stage", leave=False,
                   disable=None if progress else True)

        @contextmanager
        def stage(name):
            t0 = time.perf_counter()
            yield
            timings[name] += 1e3 * (time.perf_counter() - t0)

        t_start = time.perf_counter()
        cull = scene.output.cull_backfaces
        parts = []
        with stage("raster"):
            if pl.per_object_raster:
                for i, item in enumerate(self.items):
                    fr = rasterize(item, self.camera, W, H, attributes=pl.attributes, cull_backfaces=cull,
                                   counters=counters, num_threads=threads)
                    fr.object_id = np.full(fr.count, i, dtype=np.int32)  # rasterized alone: object i
                    parts.append(fr)
            else:
                parts.append(rasterize(self.items, self.camera, W, H, attributes=pl.attributes, cull_backfaces=cull,
                                       counters=counters, num_threads=threads))
        bar.update(1)

        # Surface stages, per rasterized buffer: uv scale, parallax, silhouette, depth offset.
        kept = []
        for fr in parts:
            n = fr.count
            if fr.object_id is not None:
                mat = self.object_material[fr.object_id]
            else:
                mat = np.zeros(n, dtype=np.int32)
            w = np.ones(n, dtype=np.float32)
            hit = np.ones(n, dtype=bool)
            groups = self._groups(mat)
            for m, sel in groups:
                res = self.materials[m]
                su, sv = res.spec.uv_scale
                if fr.uv is not None and (su, sv) != (1.0, 1.0):
                    scale = np.array([su, sv], dtype=np.float32)
                    for arr in (fr.uv, fr.duv_dx, fr.duv_dy):
                        if arr is not None:
                            if sel is None:
                                arr *= scale
                            else:
                                arr[sel] *= scale
                if res.method is not None:
                    with stage("parallax"):
                        wm, hm = res.method.resolve(fr, res.heightfield, counters=counters, num_threads=threads,
                                                    select=sel)
                        if sel is None:
                            w[...], hit[...] = wm, hm
                        else:
                            w[sel], hit[sel] = wm, hm
            keep = None
            if "silhouette" in pl.stages:
                with stage("silhouette"):
                    keep = np.ones(n, dtype=bool)
                    for m, sel in groups:
                        res = self.materials[m]
                        if res.method is None:
                            continue
                        idx = np.arange(n) if sel is None else sel
                        keep[idx] = fx_sil.keep_mask(fr.uv[idx], hit[idx], res.spec.addressing, fr.pixel[idx], counters)
            eye_depth = None
            if "depth_offset" in pl.stages:
                with stage("depth_offset"):
                    i = int(fr.object_id[0]) if n else 0
                    res = self.materials[self.object_material[i]] if n else None
                    dist = np.zeros(n)
                    if res is not None and res.method is not None:
                        k = self.texture_scale[i][fr.triangle_id]
                        dist = fx_depth.hit_distance(w, fr.view, res.heightfield.depth) / k
                    eye_depth = fx_depth.offset_eye_depth(fr.position, self.camera.eye, self._forward(), dist)
            kept.append((fr, mat, w, hit, eye_depth, keep))
        bar.update(sum(s in pl.stages for s in ("parallax", "silhouette", "depth_offset")))

        fr, mat, w, hit = self._merge(kept, counters, stage)
        n = fr.count

        # Shading.
        lighting = fx.get("lighting")
        shadow = fx.get("self_shadow")
        groups = self._groups(mat)
        # One group covering every fragment (selection None) shades in place; otherwise scatter per group.
        every = len(groups) == 1 and groups[0][1] is None
        colour = None if every else np.empty((n, 3), dtype=np.float32)
        for m, sel in groups:
            res = self.materials[m]
            # A basic slice when one material covers everything: views, not fancy-index copies.
            idx = slice(None) if sel is None else sel
            pixel = fr.pixel[idx]
            with stage("albedo"):
                albedo = self._albedo(res, fr, idx, pixel, counters)
            if lighting is None:
                if colour is None:  # one material: its albedo is the colour buffer, no copy
                    colour = np.ascontiguousarray(albedo, dtype=np.float32)
                else:
                    colour[idx] = albedo
                continue
            with stage("lighting"):
                uv = fr.uv[idx] if fr.uv is not None else None
                if res.normal_map is not None:
                    nt = fx_light.normals_from_map(res.normal_map, uv, pixel, counters, threads)
                elif res.height_texture is not None:
                    nt = fx_light.normals_from_height(res.height_texture, res.heightfield.depth, uv, pixel, counters,
                                                      threads)
                else:
                    nt = None
                T, B, N = fr.tangent[idx], fr.bitangent[idx], fr.normal[idx]
                normal = N if nt is None else fx_light.to_world(nt, T, B, N)
                position = fr.position[idx]
            shadows = None
            if shadow is not None and res.method is not None:
                with stage("self_shadow"):
                    shadows = []
                    for light in scene.lights:
                        L, _ = fx_light.light_vectors(light, position)
                        Lt = np.column_stack([np.sum(L * T, 1), np.sum(L * B, 1), np.sum(L * N, 1)])
                        Lt /= np.linalg.norm(Lt, axis=1, keepdims=True).clip(1e-12)
                        shadows.append(fx_shadow.visibility(res.method, res.heightfield, uv, w[idx], Lt, shadow, pixel,
                                                            counters, threads))
            with stage("lighting"):
                shaded = fx_light.shade(albedo, normal, position, self.camera.eye, scene.lights, res.spec.specular,
                                        res.spec.shininess, lighting.ambient, shadows)
                if colour is None:
                    colour = np.ascontiguousarray(shaded, dtype=np.float32)
                else:
                    colour[idx] = shaded
        if colour is None:  # no fragments at all
            colour = np.zeros((n, 3), dtype=np.float32)
        bar.update(sum(s in pl.stages for s in ("albedo", "lighting", "self_shadow")))
        background = scene.output.background
        k = pl.supersampling
        with stage("compose"):
            counters.covered = fr.covered()
            if k > 1:  # supersampled: filter the linear frame down, then encode
                linear = compose(fr, colour, background=background, num_threads=threads)
            else:  # straight to the encoded frame, in one pass; the linear one only on demand
                frame8 = to_srgb8(fr, colour, background=background, num_threads=threads)
        bar.update(1)
        if k > 1:
            with stage("supersample"):
                linear = fx_ss.downsample(linear, k)
                counters = fx_ss.downsample_counters(counters, k)
                frame8 = encode_srgb8(linear, num_threads=threads)
            bar.update(1)
        bar.close()
        timings["total"] = 1e3 * (time.perf_counter() - t_start)
        return RenderResult(counters, timings, pl, fr, mat, self.material_names, frame8,
                            colour=colour if k == 1 else None, background=tuple(background),
                            linear=linear if k > 1 else None)

    # -- helpers --------------------------------------------------------------------------------
    def _forward(self):
        f = self.camera.target - self.camera.eye
        return f / np.linalg.norm(f)

    def _groups(self, mat):
        """``(material index, selection)`` per material present; selection None = every fragment."""
        if len(self.materials) == 1:
            return [(0, None)]
        out = []
        for m in range(len(self.materials)):
            sel = np.flatnonzero(mat == m)
            if sel.size:
                out.append((m, sel.astype(np.intp)))
        return out

    def _merge(self, kept, counters, stage):
        """One fragment buffer: the kept fragments, nearest per pixel when rasterized per object."""
        if len(kept) == 1 and kept[0][4] is None:
            fr, mat, w, hit, _, keep = kept[0]
            if keep is not None and not keep.all():
                fr, mat, w, hit = fr.subset(keep), mat[keep], w[keep], hit[keep]
            return fr, mat, w, hit
        with stage("depth_offset"):
            sel = [np.flatnonzero(k) if k is not None else np.arange(f.count) for f, _, _, _, _, k in kept]
            pixel = np.concatenate([f.pixel[s] for (f, *_), s in zip(kept, sel)])
            depth = np.concatenate([e[s] for (_, _, _, _, e, _), s in zip(kept, sel)])
            order = fx_depth.nearest(pixel, depth, counters)
            base = kept[0][0]
            kwargs = {}
            for f in fields(Fragments):
                v = getattr(base, f.name)
                if isinstance(v, np.ndarray):
                    v = np.ascontiguousarray(np.concatenate([getattr(p, f.name)[s] for (p, *_), s in zip(kept, sel)])[order])
                kwargs[f.name] = v
            fr = Fragments(**kwargs)
            # The merged buffer's depth is the offset depth, as window depth in [0, 1].
            n_, f_ = self.camera.near, self.camera.far
            e = depth[order]
            fr.depth = np.clip(f_ * (e - n_) / ((f_ - n_) * np.maximum(e, 1e-30)), 0.0, 1.0).astype(np.float32)
            cat = lambda j: np.concatenate([x[j][s] for x, s in zip(kept, sel)])[order]  # noqa: E731
            return fr, cat(1), cat(2), cat(3)

    def _albedo(self, res, fr, idx, pixel, counters):  # idx: a slice or an index array
        tex = res.albedo
        if tex is None:
            return np.broadcast_to(np.asarray(res.spec.colour, dtype=np.float32), (len(pixel), 3))
        uv = fr.uv[idx]
        if self.plan.albedo_filter == "trilinear":
            c = fx_mip.sample_albedo(tex, uv, fr.duv_dx[idx], fr.duv_dy[idx], pixel, counters, self.num_threads)
        else:
            c = tex.sample(uv, filter="bilinear", num_threads=self.num_threads)
        if c.shape[1] < 3:
            c = np.repeat(c[:, :1], 3, axis=1)
        return np.ascontiguousarray(c[:, :3])


def _one_line(exc) -> str:
    return " ".join(str(exc).split())


def render_scene(path, overrides=(), method=None, num_threads=None, progress=False) -> RenderResult:
    """Load, plan and render the scene file ``path`` once."""
    from .scene import load_scene

    return Pipeline(load_scene(path, overrides, method), num_threads=num_threads).render(progress=progress)


