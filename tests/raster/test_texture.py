"""Texture sampling against hand-computed values: every filter and addressing mode, 8 and 16 bit."""

import imageio.v3 as iio
import numpy as np
import pytest

from raster import Texture
from raster.texture import linear_to_srgb, srgb_to_linear

# A 2 x 3 (H x W) grey texture; texel centres at u = 1/6, 1/2, 5/6 and v = 1/4, 3/4.
GREY = np.array([[0.0, 0.2, 0.4],
                 [0.6, 0.8, 1.0]])


def uv(*pairs):
    return np.array(pairs, dtype=np.float64)


def test_nearest_picks_the_texel_containing_uv():
    t = Texture(GREY)
    got = t.sample(uv((0.01, 0.01), (0.5, 0.3), (0.99, 0.99), (0.34, 0.74)), filter="nearest")[:, 0]
    assert np.allclose(got, [0.0, 0.2, 1.0, 0.8])


def test_nearest_repeat_and_clamp_outside_the_unit_square():
    rep = Texture(GREY, addressing="repeat")
    cl = Texture(GREY, addressing="clamp")
    pts = uv((1.01, 0.01), (-0.01, 0.01), (0.5, -0.3), (7.5, 3.3))
    assert np.allclose(rep.sample(pts, filter="nearest")[:, 0], [0.0, 0.4, 0.8, 0.2])
    assert np.allclose(cl.sample(pts, filter="nearest")[:, 0], [0.4, 0.0, 0.2, 1.0])


def test_bilinear_at_texel_centres_and_between():
    t = Texture(GREY, addressing="clamp")
    # At centres: the texel values.
    centres = uv((1 / 6, 0.25), (0.5, 0.25), (5 / 6, 0.75))
    assert np.allclose(t.sample(centres)[:, 0], [0.0, 0.2, 1.0], atol=1e-6)
    # Midway between the four centres of the left 2x2 block: the mean 0.4.
    assert np.allclose(t.sample(uv((1 / 3, 0.5)))[:, 0], [(0.0 + 0.2 + 0.6 + 0.8) / 4], atol=1e-6)
    # A quarter of the way from (0,0) to (1,0) along u at row 0: 0.05.
    assert np.allclose(t.sample(uv((1 / 6 + 1 / 12, 0.25)))[:, 0], [0.05], atol=1e-6)


def test_bilinear_repeat_wraps_and_clamp_holds_the_edge():
    rep = Texture(GREY, addressing="repeat")
    cl = Texture(GREY, addressing="clamp")
    # u = 0, v = 0.25: halfway between the last column (0.4) and the first (0.0) under repeat.
    assert np.allclose(rep.sample(uv((0.0, 0.25)))[:, 0], [0.2], atol=1e-6)
    assert np.allclose(cl.sample(uv((0.0, 0.25)))[:, 0], [0.0], atol=1e-6)
    # v = 0 at the first column centre: halfway between row 1 (0.6) and row 0 (0.0) under repeat.
    assert np.allclose(rep.sample(uv((1 / 6, 0.0)))[:, 0], [0.3], atol=1e-6)
    assert np.allclose(cl.sample(uv((1 / 6, 0.0)))[:, 0], [0.0], atol=1e-6)
    # Far outside: periodic.
    assert np.allclose(rep.sample(uv((1 / 3 + 1000, 0.5 - 250)))[:, 0], [0.4], atol=1e-4)


def test_trilinear_selects_levels_by_derivative():
    data = np.zeros((4, 4))
    data[:, 2:] = 1.0  # level 1 (2x2): [[0, 1], [0, 1]]; level 2 (1x1): 0.5
    t = Texture(data, addressing="repeat")
    levels = t.mip_levels()
    assert [lv.shape[:2] for lv in levels] == [(4, 4), (2, 2), (1, 1)]
    assert np.allclose(levels[2], 0.5)
    # Level-0 texel centres at u = 1/8, 3/8, 5/8, 7/8 hold 0, 0, 1, 1; u = 7/16 is a quarter of the
    # way from texel 1 (0) to texel 2 (1).
    p = uv((0.4375, 0.4375))
    tiny = np.full((1, 2), 0.1 / 4)    # rho = 0.1 texel: level 0
    one = np.array([[1 / 4, 0.0]])     # rho = 1 texel: level 0 exactly
    two = np.array([[2 / 4, 0.0]])     # rho = 2 texels: level 1
    sqrt8 = np.array([[np.sqrt(8) / 4, 0.0]])  # lod 1.5: halfway between levels 1 and 2
    zero = np.zeros((1, 2))
    l0 = 0.25
    # Level 1 at u = 7/16: texel centres 1/4 (value 0) and 3/4 (value 1): (7/16 - 1/4) / (1/2).
    l1 = 0.375
    assert np.allclose(t.sample(p, "trilinear", tiny, zero)[:, 0], [l0], atol=1e-6)
    assert np.allclose(t.sample(p, "trilinear", one, zero)[:, 0], [l0], atol=1e-6)
    assert np.allclose(t.sample(p, "trilinear", two, zero)[:, 0], [l1], atol=1e-6)
    assert np.allclose(t.sample(p, "trilinear", sqrt8, zero)[:, 0], [0.5 * l1 + 0.5 * 0.5], atol=1e-5)
    # The y derivative counts too (the longer one wins).
    assert np.allclose(t.sample(p, "trilinear", zero, two)[:, 0], [l1], atol=1e-6)


def test_eight_bit_image_decodes_srgb(tmp_path):
    rgb = np.array([[[0, 128, 255], [64, 64, 64]]], dtype=np.uint8)
    path = tmp_path / "c.png"
    iio.imwrite(path, rgb)
    t = Texture.from_image(path, addressing="clamp")
    expected = srgb_to_linear(rgb / 255.0)
    got = t.sample(uv((0.25, 0.5), (0.75, 0.5)), filter="nearest")
    assert np.allclose(got, expected.reshape(2, 3), atol=1e-6)
    lin = Texture.from_image(path, colorspace="linear").sample(uv((0.25, 0.5)), filter="nearest")
    assert np.allclose(lin, rgb[0, :1] / 255.0, atol=1e-6)


def test_sixteen_bit_grey_is_linear_by_default(tmp_path):
    g = np.array([[0, 65535], [32768, 16384]], dtype=np.uint16)
    path = tmp_path / "g16.png"
    iio.imwrite(path, g)
    t = Texture.from_image(path, addressing="clamp")
    assert t.channels == 1
    got = t.sample(uv((0.25, 0.25), (0.75, 0.25), (0.25, 0.75), (0.5, 0.5)), filter="bilinear")[:, 0]
    assert np.allclose(got, [0.0, 1.0, 32768 / 65535, (0 + 65535 + 32768 + 16384) / 4 / 65535], atol=1e-6)


def test_rgba_alpha_stays_linear(tmp_path):
    rgba = np.array([[[255, 0, 0, 128]]], dtype=np.uint8)
    path = tmp_path / "a.png"
    iio.imwrite(path, rgba)
    got = Texture.from_image(path).sample(uv((0.5, 0.5)))[0]
    assert np.allclose(got, [1.0, 0.0, 0.0, 128 / 255], atol=1e-6)


def test_srgb_round_trip():
    x = np.linspace(0, 1, 1001)
    assert np.allclose(linear_to_srgb(srgb_to_linear(x)), x, atol=1e-12)


def test_bad_inputs_name_the_problem(tmp_path):
    with pytest.raises(FileNotFoundError, match="missing.png"):
        Texture.from_image(tmp_path / "missing.png")
    junk = tmp_path / "junk.png"
    junk.write_bytes(b"not an image at all")
    with pytest.raises(ValueError, match="junk.png"):
        Texture.from_image(junk)
    with pytest.raises(ValueError, match="shape|non-empty"):
        Texture(np.zeros((2, 2, 5)))
    with pytest.raises(ValueError, match="NaN"):
        Texture(np.array([[np.nan]]))
    with pytest.raises(ValueError, match="addressing"):
        Texture(GREY, addressing="mirror")
    with pytest.raises(ValueError, match="filter"):
        Texture(GREY).sample(uv((0.5, 0.5)), filter="cubic")
    with pytest.raises(ValueError, match="derivatives|duv"):
        Texture(GREY).sample(uv((0.5, 0.5)), filter="trilinear")


def test_float32_and_float64_uv_agree():
    rng = np.random.default_rng(0)
    t = Texture(rng.random((16, 16, 3)))
    p = rng.uniform(-2, 3, size=(500, 2))
    a = t.sample(p)
    b = t.sample(p.astype(np.float32))
    assert np.abs(a - b).max() < 1e-4


@pytest.mark.parametrize("filter", ["nearest", "bilinear", "trilinear"])
def test_unlit_one_pass_equals_shade_then_encode(filter):
    import raster

    rng = np.random.default_rng(1)
    tex = Texture(rng.random((32, 48, 3)))
    cam = raster.Camera(eye=(0.2, -1.2, 0.8), target=(0, 0, 0), up=(0, 0, 1), fov_y=50, aspect=80 / 60)
    fr = raster.rasterize(raster.Mesh.plane(tiles=3), cam, 80, 60, attributes=("uv", "uv_derivatives"))
    two_pass = raster.to_srgb8(fr, raster.shade(fr, tex, filter=filter), background=(0.1, 0.2, 0.3))
    one_pass = raster.albedo_to_srgb8(fr, tex, filter=filter, background=(0.1, 0.2, 0.3))
    assert np.array_equal(one_pass, two_pass)
    assert (one_pass[0, 0] == raster.to_srgb8(fr, np.zeros((fr.count, 3), np.float32), (0.1, 0.2, 0.3))[0, 0]).all()


@pytest.mark.parametrize("background", [(0.1, 0.2), (0.1, -0.2, 0.3), (np.nan, 0, 0), "red", "123", 3.0])
def test_a_bad_background_is_named(background):
    import raster

    cam = raster.Camera(eye=(0, 0, 2), target=(0, 0, 0), fov_y=60, aspect=1.0)
    fr = raster.rasterize(raster.Mesh.plane(), cam, 8, 8)
    with pytest.raises(ValueError, match=r"background must be 3 finite non-negative numbers, got "):
        raster.albedo_to_srgb8(fr, Texture(np.ones((2, 2, 3))), background=background)


def test_background_bytes_are_the_kernels_encoding():
    import raster

    cam = raster.Camera(eye=(0, 0, 2), target=(0, 0, 0), fov_y=10, aspect=1.0)
    fr = raster.rasterize(raster.Mesh.plane(size=0.1), cam, 8, 8)  # covers the centre only
    image = raster.albedo_to_srgb8(fr, Texture(np.ones((2, 2, 3))), background=(0.0, 0.5, 7.0))
    # linear 0.5 is sRGB 0.7354 -> byte 188; anything above 1 saturates.
    assert image[0, 0].tolist() == [0, round(linear_to_srgb(0.5) * 255), 255] == [0, 188, 255]


def test_encoding_rounds_as_the_double_formula_at_every_tie():
    """The encoders' table index, round(clamp(x) * 65535), computed in single precision, against
    the same formula in double at the values whose product lies next to a half (the only place a
    rounding could differ), their float neighbours, and the clamps."""
    from raster import _texture
    from raster.texture import SRGB8_LUT

    rng = np.random.default_rng(4)
    k = rng.integers(0, 65535, 20000)
    x = ((k + 0.5) / 65535.0).astype(np.float32)
    v = np.concatenate([x, np.nextafter(x, np.float32(0)), np.nextafter(x, np.float32(2)),
                        np.array([0.0, 1.0, -0.5, 3.0, np.nan, np.inf, -np.inf], np.float32)])
    colours = np.ascontiguousarray(np.repeat(v[:, None], 3, axis=1))
    out = np.empty_like(colours, dtype=np.uint8)
    _texture.encode_scatter(np.arange(len(v), dtype=np.int32), colours, SRGB8_LUT, np.zeros(0, np.uint8), out, 2)
    clamped = np.nan_to_num(np.clip(v, 0.0, 1.0), nan=0.0).astype(np.float32)
    index = np.floor((clamped * np.float32(65535)).astype(np.float64) + 0.5).astype(np.int64)
    assert np.array_equal(out, np.repeat(SRGB8_LUT[index][:, None], 3, axis=1))
