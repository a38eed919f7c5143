"""The stages of one frame, each a function from one dataclass to the next.

::

    rasterize(frame, resources)                  -> [Fragments]        one buffer, or one per object
    resolve_surface(frame, resources, fragments) -> SurfaceBuffer      uv scale, parallax, silhouette,
                                                                       depth offset (per buffer)
    merge_surfaces(frame, resources, buffers)    -> Surface            the kept, nearest fragments
    shade(frame, resources, surface)             -> colours (N, 3)     albedo, lighting, self-shadow
    compose_frame(frame, surface, colours)       -> Composed           sRGB8 frame (and the linear
                                                                       one with supersampling)
    albedo_compose(frame, resources, surface)    -> Composed           shade + compose in one pass,
                                                                       when the plan allows it

A :class:`Frame` carries what every stage of one render shares: the plan, the counters, the per-stage
timer and the thread count.  :class:`Resources` is what :class:`~renderer.pipeline.Pipeline` loaded
once (materials, meshes, camera).  An effect touches one stage: silhouette and depth offset the
surface, lighting and self-shadow the shading, supersampling the composition.
"""

from __future__ import annotations

import time
from contextlib import contextmanager
from dataclasses import dataclass, field, fields

import numpy as np

from raster import Counters, Fragments, albedo_to_srgb8, compose, encode_srgb8, to_srgb8
from raster import rasterize as raster_rasterize

from .effects import depth_offset as fx_depth
from .effects import lighting as fx_light
from .effects import mipmap as fx_mip
from .effects import self_shadow as fx_shadow
from .effects import silhouette as fx_sil
from .effects import supersample as fx_ss

__all__ = ["Frame", "Resources", "SurfaceBuffer", "Surface", "Composed", "rasterize", "resolve_surface",
           "merge_surfaces", "shade", "compose_frame", "albedo_compose", "material_groups"]


@dataclass
class Frame:
    """What the stages of one render share."""

    plan: object  # renderer.pipeline.Plan
    counters: Counters
    num_threads: int | None
    timings: dict = field(default_factory=dict)  # milliseconds per stage
    counting: bool = True  # bump the per-pixel cost counters (a run that reads none skips them)

    @property
    def bumps(self) -> Counters | None:
        """The counters the stages bump, or ``None`` when the run asked for none (the stages then
        allocate no per-pixel arrays and keep no per-fragment counts; ``counters`` still gets the
        covered pixels)."""
        return self.counters if self.counting else None

    @contextmanager
    def stage(self, name: str):
        """Time the block into ``timings[name]`` (stages may be entered several times per frame)."""
        t0 = time.perf_counter()
        try:
            yield
        finally:
            self.timings[name] = self.timings.get(name, 0.0) + 1e3 * (time.perf_counter() - t0)


@dataclass
class Resources:
    """What a pipeline loads once for every render of a scene."""

    scene: object  # renderer.scene.Scene
    materials: list  # per material index: renderer.pipeline._Material
    items: list  # (world-space Mesh, None) per object: the rasterizer's items
    object_material: np.ndarray  # (objects,) int32 material index of each object
    texture_scale: list  # per object: (triangles,) texture units per world unit (depth_offset only)
    camera: object  # raster.Camera

    def forward(self) -> np.ndarray:
        f = self.camera.target - self.camera.eye
        return f / np.linalg.norm(f)


@dataclass
class SurfaceBuffer:
    """One rasterized buffer after the surface stages: its fragments and, per fragment, the material
    index, the parallax answer ``w`` (ray parameter of the hit, 0 without parallax) and ``hit`` (both
    None when no stage of the plan reads them: silhouette, depth_offset, self_shadow), the offset eye
    depth (depth_offset only) and the silhouette's keep mask (silhouette only)."""

    fragments: Fragments
    material: np.ndarray
    w: np.ndarray
    hit: np.ndarray
    eye_depth: np.ndarray | None = None
    keep: np.ndarray | None = None


@dataclass
class Surface:
    """The visible fragments of the frame, one per covered pixel, with their material and parallax answer
    (``w``, ``hit``: None when no stage reads them, as in ``SurfaceBuffer``)."""

    fragments: Fragments
    material: np.ndarray
    w: np.ndarray
    hit: np.ndarray


@dataclass
class Composed:
    """The encoded frame (output size) and, with supersampling, the linear frame and the filtered counters."""

    frame8: np.ndarray
    linear: np.ndarray | None
    counters: Counters


def material_groups(resources: Resources, material: np.ndarray) -> list:
    """``(material index, selection)`` per material present; selection None = every fragment (one
    material: kernels then read whole buffers, with no fancy-index copies)."""
    if len(resources.materials) == 1:
        return [(0, None)]
    out = []
    for m in range(len(resources.materials)):
        sel = np.flatnonzero(material == m)
        if sel.size:
            out.append((m, sel.astype(np.intp)))
    return out


# -- rasterize ----------------------------------------------------------------------------------------
def rasterize(frame: Frame, resources: Resources) -> list:
    """The visible fragments: one buffer for the scene, or one per object when depth_offset must
    compare offset depths across objects (each buffer then carries its object id)."""
    plan = frame.plan
    W, H = plan.frame
    cull = resources.scene.output.cull_backfaces
    with frame.stage("raster"):
        if not plan.per_object_raster:
            return [raster_rasterize(resources.items, resources.camera, W, H, attributes=plan.attributes,
                                     cull_backfaces=cull, counters=frame.bumps, num_threads=frame.num_threads)]
        parts = []
        for i, item in enumerate(resources.items):
            fr = raster_rasterize(item, resources.camera, W, H, attributes=plan.attributes, cull_backfaces=cull,
                                  counters=frame.bumps, num_threads=frame.num_threads)
            fr.object_id = np.full(fr.count, i, dtype=np.int32)  # rasterized alone: object i
            parts.append(fr)
        return parts


# -- surface: uv scale, parallax, silhouette, depth offset --------------------------------------------
def resolve_surface(frame: Frame, resources: Resources, fr: Fragments) -> SurfaceBuffer:
    n = fr.count
    # Only silhouette, depth offset and self-shadow read the parallax answers (w, hit); without
    # them the buffer holds none and a kernel need not write them (RayBuffers.unread).
    answers = any(s in frame.plan.stages for s in ("silhouette", "depth_offset", "self_shadow"))
    # One material without object ids: every fragment's index is 0, a read-only broadcast view
    # (no 4-byte-a-fragment buffer to fill).
    material = (resources.object_material[fr.object_id] if fr.object_id is not None
                else np.broadcast_to(np.int32(0), (n,)))
    w = hit = None
    groups = material_groups(resources, material)
    for m, sel in groups:
        res = resources.materials[m]
        _scale_uv(fr, res.spec.uv_scale, sel)
        if res.method is not None:
            with frame.stage("parallax"):
                # The rasterizer's uv and view need no second finiteness pass (Fragments.finite).
                wm, hm = res.method.resolve(fr, res.heightfield, counters=frame.bumps,
                                            num_threads=frame.num_threads, select=sel, finite=fr.finite,
                                            answers=answers)
                if answers and sel is None:  # every fragment: the method's own buffers, no copy
                    w, hit = wm, hm
                elif answers:
                    if w is None:
                        w, hit = np.ones(n, dtype=np.float32), np.ones(n, dtype=bool)
                    w[sel], hit[sel] = wm, hm
    if w is None and answers:  # no parallax: every fragment at the polygon, a hit
        w, hit = np.ones(n, dtype=np.float32), np.ones(n, dtype=bool)
    buffer = SurfaceBuffer(fr, material, w, hit)
    if "silhouette" in frame.plan.stages:
        with frame.stage("silhouette"):
            buffer.keep = _silhouette_keep(frame, resources, buffer, groups)
    if "depth_offset" in frame.plan.stages:
        with frame.stage("depth_offset"):
            buffer.eye_depth = _offset_eye_depth(resources, buffer)
    return buffer


def _scale_uv(fr: Fragments, uv_scale, sel) -> None:
    """Texture coordinates (and their derivatives) times the material's ``uv_scale``, in place."""
    su, sv = uv_scale
    if fr.uv is None or (su, sv) == (1.0, 1.0):
        return
    scale = np.array([su, sv], dtype=np.float32)
    fr.finite = fr.finite - {"uv"}  # a product may overflow: checked again where it matters
    for arr in (fr.uv, fr.duv_dx, fr.duv_dy):
        if arr is not None:
            if sel is None:
                arr *= scale
            else:
                arr[sel] *= scale


def _silhouette_keep(frame: Frame, resources: Resources, buffer: SurfaceBuffer, groups) -> np.ndarray:
    fr, n = buffer.fragments, buffer.fragments.count
    keep = np.ones(n, dtype=bool)
    for m, sel in groups:
        res = resources.materials[m]
        if res.method is None:
            continue
        idx = np.arange(n) if sel is None else sel
        keep[idx] = fx_sil.keep_mask(fr.uv[idx], buffer.hit[idx], res.spec.addressing, fr.pixel[idx], frame.bumps)
    return keep


def _offset_eye_depth(resources: Resources, buffer: SurfaceBuffer) -> np.ndarray:
    """Eye depth of each fragment moved to its parallax hit (a buffer holds one object)."""
    fr, n = buffer.fragments, buffer.fragments.count
    i = int(fr.object_id[0]) if n else 0
    res = resources.materials[resources.object_material[i]] if n else None
    dist = np.zeros(n)
    if res is not None and res.method is not None:
        k = resources.texture_scale[i][fr.triangle_id]
        dist = fx_depth.hit_distance(buffer.w, fr.view, res.heightfield.depth) / k
    return fx_depth.offset_eye_depth(fr.position, resources.camera.eye, resources.forward(), dist)


# -- merge ------------------------------------------------------------------------------------------
def merge_surfaces(frame: Frame, resources: Resources, buffers: list) -> Surface:
    """One buffer of visible fragments: the silhouette's kept ones and, with one buffer per object,
    the nearest offset depth per pixel."""
    if len(buffers) == 1 and buffers[0].eye_depth is None:
        b = buffers[0]
        if b.keep is not None and not b.keep.all():
            return Surface(b.fragments.subset(b.keep), b.material[b.keep], b.w[b.keep], b.hit[b.keep])
        return Surface(b.fragments, b.material, b.w, b.hit)
    with frame.stage("depth_offset"):
        kept = [np.flatnonzero(b.keep) if b.keep is not None else np.arange(b.fragments.count) for b in buffers]
        pixel = np.concatenate([b.fragments.pixel[s] for b, s in zip(buffers, kept)])
        depth = np.concatenate([b.eye_depth[s] for b, s in zip(buffers, kept)])
        order = fx_depth.nearest(pixel, depth, frame.bumps)

        def gather(arrays):
            return np.concatenate([a[s] for a, s in zip(arrays, kept)])[order]

        columns = {}
        for f in fields(Fragments):
            value = getattr(buffers[0].fragments, f.name)
            if isinstance(value, np.ndarray):
                value = np.ascontiguousarray(gather([getattr(b.fragments, f.name) for b in buffers]))
            columns[f.name] = value
        columns["finite"] = frozenset.intersection(*(b.fragments.finite for b in buffers))
        fr = Fragments(**columns)
        # The merged buffer's depth is the offset depth, as window depth in [0, 1].
        near, far = resources.camera.near, resources.camera.far
        e = depth[order]
        fr.depth = np.clip(far * (e - near) / ((far - near) * np.maximum(e, 1e-30)), 0.0, 1.0).astype(np.float32)
        return Surface(fr, gather([b.material for b in buffers]), gather([b.w for b in buffers]),
                       gather([b.hit for b in buffers]))


# -- shade: albedo, lighting, self-shadow ------------------------------------------------------------
def shade(frame: Frame, resources: Resources, surface: Surface) -> np.ndarray:
    """(N, 3) float32 linear colour of every visible fragment."""
    fr, n = surface.fragments, surface.fragments.count
    lighting = resources.scene.effects.get("lighting")
    groups = material_groups(resources, surface.material)
    # One group covering every fragment shades in place; otherwise each group scatters into the buffer.
    every = len(groups) == 1 and groups[0][1] is None
    colour = None if every else np.empty((n, 3), dtype=np.float32)
    for m, sel in groups:
        res = resources.materials[m]
        idx = slice(None) if sel is None else sel  # a basic slice: views, not fancy-index copies
        pixel = fr.pixel[idx]
        with frame.stage("albedo"):
            group_colour = _albedo(frame, res, fr, idx, pixel)
        if lighting is not None:
            group_colour = _lit(frame, resources, surface, res, idx, pixel, group_colour, lighting)
        if colour is None:  # one material: its colour is the frame's colour buffer, no copy
            colour = np.ascontiguousarray(group_colour, dtype=np.float32)
        else:
            colour[idx] = group_colour
    return colour if colour is not None else np.zeros((n, 3), dtype=np.float32)  # no fragments at all


def _albedo(frame: Frame, res, fr: Fragments, idx, pixel) -> np.ndarray:
    tex = res.albedo
    if tex is None:
        return np.broadcast_to(np.asarray(res.spec.colour, dtype=np.float32), (len(pixel), 3))
    uv = fr.uv[idx]
    if frame.plan.albedo_filter == "trilinear":
        c = fx_mip.sample_albedo(tex, uv, fr.duv_dx[idx], fr.duv_dy[idx], pixel, frame.bumps, frame.num_threads)
    else:
        c = tex.sample(uv, filter="bilinear", num_threads=frame.num_threads)
    if c.shape[1] < 3:
        c = np.repeat(c[:, :1], 3, axis=1)
    return np.ascontiguousarray(c[:, :3])


def _lit(frame: Frame, resources: Resources, surface: Surface, res, idx, pixel, albedo, lighting) -> np.ndarray:
    """``albedo`` lit by the scene's lights through the relief normal, with self-shadows if asked."""
    fr, threads = surface.fragments, frame.num_threads
    with frame.stage("lighting"):
        uv = fr.uv[idx] if fr.uv is not None else None
        if res.normal_map is not None:
            nt = fx_light.normals_from_map(res.normal_map, uv, pixel, frame.bumps, threads)
        elif res.height_texture is not None:
            nt = fx_light.normals_from_height(res.height_texture, res.heightfield.depth, uv, pixel, frame.bumps,
                                              threads)
        else:
            nt = None
        T, B, N = fr.tangent[idx], fr.bitangent[idx], fr.normal[idx]
        normal = N if nt is None else fx_light.to_world(nt, T, B, N)
        position = fr.position[idx]
    shadows = None
    shadow_params = resources.scene.effects.get("self_shadow")
    if shadow_params is not None and res.method is not None:
        with frame.stage("self_shadow"):
            shadows = []
            for light in resources.scene.lights:
                L, _ = fx_light.light_vectors(light, position)
                Lt = np.column_stack([np.sum(L * T, 1), np.sum(L * B, 1), np.sum(L * N, 1)])
                Lt /= np.linalg.norm(Lt, axis=1, keepdims=True).clip(1e-12)
                shadows.append(fx_shadow.visibility(res.method, res.heightfield, uv, surface.w[idx], Lt, shadow_params,
                                                    pixel, frame.bumps, threads))
    with frame.stage("lighting"):
        spec = res.spec
        return fx_light.shade(albedo, normal, position, resources.camera.eye, resources.scene.lights, spec.specular,
                              spec.shininess, lighting.ambient, shadows)


# -- compose ------------------------------------------------------------------------------------------
def albedo_compose(frame: Frame, resources: Resources, surface: Surface, background) -> Composed:
    """The fused unlit pass (the plan's ``albedo_compose``): one material's bilinear albedo sampled
    at every visible fragment and encoded straight into the sRGB8 frame, with no colour buffer
    (:func:`raster.albedo_to_srgb8`: the same bytes as :func:`shade` then :func:`compose_frame`)."""
    fr = surface.fragments
    with frame.stage("albedo_compose"):
        frame.counters.set_covered_pixels(fr.pixel)
        frame8 = albedo_to_srgb8(fr, resources.materials[0].albedo, filter="bilinear", background=background,
                                 num_threads=frame.num_threads)
    return Composed(frame8, None, frame.counters)



def compose_frame(frame: Frame, surface: Surface, colour: np.ndarray, background) -> Composed:
    """Scatter the colours into the frame and encode it; with supersampling, compose the linear
    frame, box-filter it (and the counters) to the output size, then encode."""
    fr, k, threads = surface.fragments, frame.plan.supersampling, frame.num_threads
    with frame.stage("compose"):
        frame.counters.set_covered_pixels(fr.pixel)  # the visible fragments' pixels, marked if read
        if k == 1:  # straight to the encoded frame, in one pass; the linear one only on demand
            return Composed(to_srgb8(fr, colour, background=background, num_threads=threads), None, frame.counters)
        linear = compose(fr, colour, background=background, num_threads=threads)
    with frame.stage("supersample"):
        linear = fx_ss.downsample(linear, k)
        counters = fx_ss.downsample_counters(frame.counters, k)
        return Composed(encode_srgb8(linear, num_threads=threads), linear, counters)
