"""A stage no object needs is not built: no attribute interpolated for it, no resource, no counter."""

import numpy as np

from renderer.pipeline import Pipeline, plan
from renderer.scene import load_scene, parse_scene

from renderer_helpers import MINIMAL, SCENES

TEX = SCENES / "textures" / "bricks_ambientcg"
GOOD = MINIMAL.format(albedo=TEX / "Bricks076C_diffuse.png", height=TEX / "Bricks076C_height.png")
ALL_EFFECTS = GOOD + """
[[lights]]
type = "directional"
direction = [0.3, 0.5, -1.0]
[effects]
lighting = true
self_shadow = { penumbra = 2.0, samples = 2 }
mipmap = true
depth_offset = true
silhouette = true
"""
EFFECT_COUNTERS = ("lighting/", "shadow/", "mipmap/", "depth_offset/", "silhouette/")


def test_bench_scene_builds_only_raster_parallax_albedo():
    scene = load_scene(SCENES / "bench.toml", overrides=[("output.width", "64"), ("output.height", "36")])
    p = plan(scene)
    assert p.stages == ("raster", "parallax", "albedo_compose")  # one material, unlit: the fused pass
    assert p.attributes == ("uv", "view")
    assert not p.per_object_raster and p.albedo_filter == "bilinear"
    pipe = Pipeline(scene)
    assert pipe.materials[0].height_texture is None and pipe.materials[0].normal_map is None
    r = pipe.render()
    for name in ("duv_dx", "duv_dy", "normal", "tangent", "bitangent", "position", "object_id", "triangle_id"):
        assert getattr(r.fragments, name) is None, name
    assert not any(n.startswith(EFFECT_COUNTERS) for n in r.counters.names())
    assert set(r.timings) == set(p.stages) | {"total"}


def test_every_effect_on_is_built_and_counted():
    scene = parse_scene(ALL_EFFECTS, file="all.toml")
    p = plan(scene)
    assert p.stages == ("raster", "parallax", "silhouette", "depth_offset", "albedo", "lighting", "self_shadow", "compose")
    assert {"uv", "uv_derivatives", "view", "frame", "position", "triangle_id"} <= set(p.attributes)
    assert p.per_object_raster and p.albedo_filter == "trilinear"
    r = Pipeline(scene).render()
    names = r.counters.names()
    for prefix in ("lighting/", "shadow/", "mipmap/", "depth_offset/"):
        assert any(n.startswith(prefix) for n in names), (prefix, names)
    assert r.counters.stats("shadow/rays")["max"] == 2  # two penumbra samples, one light
    # Per covered pixel, exactly: a trilinear read is 8 texels, a normal from the height map 4 reads.
    for name, per_pixel in (("mipmap/texel_reads", 8), ("lighting/height_fetches", 4)):
        st = r.counters.stats(name)
        assert st["mean"] == st["max"] == per_pixel, (name, st)
        assert st["total"] == per_pixel * int(r.counters.covered.sum()), name


def test_plain_colour_scene_needs_no_uv_and_no_parallax():
    text = """format = 1
[camera]
eye = [0, -2, 1]
[materials.red]
albedo = [1.0, 0.0, 0.0]
[[objects]]
shape = "cube"
material = "red"
"""
    scene = parse_scene(text, file="c.toml")
    p = plan(scene)
    assert p.attributes == () and p.stages == ("raster", "albedo", "compose")
    r = Pipeline(scene).render()
    assert r.fragments.uv is None and r.counters.names() == ["raster/fragments"]
    img = r.image[r.counters.covered]
    assert np.allclose(img, [1.0, 0.0, 0.0])


def test_depth_offset_without_relief_is_not_built():
    text = GOOD.replace('height = "', 'normal_map = "').replace('method = "layered"\n', "")
    text += "[[lights]]\ntype = \"directional\"\ndirection = [0, 0, -1]\n[effects]\nlighting = true\ndepth_offset = true\n"
    scene = parse_scene(text, file="n.toml")
    p = plan(scene)
    assert "depth_offset" not in p.stages and "parallax" not in p.stages and not p.per_object_raster
    assert "view" not in p.attributes and "triangle_id" not in p.attributes


def test_supersampling_is_a_box_filter_of_the_larger_render():
    big = parse_scene(GOOD.replace("width = 48", "width = 96").replace("height = 32", "height = 64"), file="a.toml")
    ss = parse_scene(GOOD.replace("[output]", "[output]\nsupersampling = 2"), file="b.toml")
    a = Pipeline(big).render()
    b = Pipeline(ss).render()
    expected = a.image.astype(np.float64).reshape(32, 2, 48, 2, 3).mean(axis=(1, 3))
    assert b.image.shape == (32, 48, 3)
    assert np.allclose(b.image, expected, atol=1e-6)
    assert b.counters.width == 48
    assert b.counters["parallax/iterations"].sum() == a.counters["parallax/iterations"].sum()
