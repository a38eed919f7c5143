"""Height fields: loading images, rejecting bad data with useful messages, bilinear sampling."""

import imageio.v3 as iio
import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from parallax import HeightField


def write(tmp_path, name, array):
    path = tmp_path / name
    iio.imwrite(path, array)
    return path


# -- loading --------------------------------------------------------------------------------------
def test_grey_8_bit(tmp_path):
    img = np.array([[0, 51, 255], [102, 204, 153]], dtype=np.uint8)
    hf = HeightField.from_image(write(tmp_path, "g8.png", img), 0.05)
    assert hf.shape == (2, 3) and hf.heights.dtype == np.float32
    np.testing.assert_allclose(hf.heights, img / 255.0, atol=1e-7)
    assert hf.depth == 0.05 and hf.addressing == "repeat" and hf.name.endswith("g8.png")


def test_grey_16_bit(tmp_path):
    img = np.array([[0, 1, 65535], [32768, 4096, 12345]], dtype=np.uint16)
    hf = HeightField.from_image(write(tmp_path, "g16.png", img), 0.1, addressing="clamp")
    np.testing.assert_allclose(hf.heights, img / 65535.0, atol=6e-8)
    assert hf.addressing == "clamp"


def test_rgb_with_equal_channels_is_accepted(tmp_path):
    grey = np.array([[10, 20], [30, 250]], dtype=np.uint8)
    hf = HeightField.from_image(write(tmp_path, "rgb.png", np.stack([grey] * 3, axis=-1)), 0.1)
    np.testing.assert_allclose(hf.heights, grey / 255.0, atol=1e-7)


def test_colour_is_rejected_naming_the_file(tmp_path):
    rgb = np.zeros((2, 2, 3), dtype=np.uint8)
    rgb[0, 0] = (10, 20, 30)
    path = write(tmp_path, "colour.png", rgb)
    with pytest.raises(ValueError, match=r"colour\.png.*colour"):
        HeightField.from_image(path, 0.1)


def test_invert_reads_a_depth_map(tmp_path):
    img = np.array([[0, 255], [51, 204]], dtype=np.uint8)
    hf = HeightField.from_image(write(tmp_path, "depth.png", img), 0.1, invert=True)
    np.testing.assert_allclose(hf.heights, 1.0 - img / 255.0, atol=1e-7)


def test_missing_and_unreadable_files(tmp_path):
    with pytest.raises(FileNotFoundError, match="nope.png"):
        HeightField.from_image(tmp_path / "nope.png", 0.1)
    junk = tmp_path / "junk.png"
    junk.write_bytes(b"not an image")
    with pytest.raises(ValueError, match="junk.png"):
        HeightField.from_image(junk, 0.1)


# -- rejecting bad arrays ------------------------------------------------------------------------
@pytest.mark.parametrize("bad, where", [(np.nan, "nan"), (np.inf, "inf")])
def test_non_finite_heights_name_the_texel(bad, where):
    heights = np.zeros((3, 4))
    heights[2, 1] = bad
    with pytest.raises(ValueError, match=rf"bumps\.png: height at texel \(column 1, row 2\) is {where}"):
        HeightField(heights, 0.1, name="bumps.png")


@pytest.mark.parametrize("value", [-0.01, 1.5])
def test_out_of_range_heights(value):
    heights = np.full((2, 2), 0.5)
    heights[0, 1] = value
    with pytest.raises(ValueError, match=r"map\.png: heights must lie in \[0, 1\]"):
        HeightField(heights, 0.1, name="map.png")


def test_empty_and_badly_shaped():
    with pytest.raises(ValueError, match="empty"):
        HeightField(np.zeros((0, 3)), 0.1)
    with pytest.raises(ValueError, match="2-D"):
        HeightField(np.zeros(5), 0.1)
    with pytest.raises(TypeError, match="real-valued"):
        HeightField(np.zeros((2, 2), dtype=bool), 0.1)


@pytest.mark.parametrize("depth", [-0.1, np.nan, np.inf])
def test_bad_depth(depth):
    with pytest.raises(ValueError, match="depth"):
        HeightField(np.zeros((2, 2)), depth)


def test_bad_addressing():
    with pytest.raises(ValueError, match="addressing"):
        HeightField(np.zeros((2, 2)), 0.1, addressing="mirror")


# -- sampling -----------------------------------------------------------------------------------
HEIGHTS = np.array([[0.0, 0.25, 0.5], [1.0, 0.75, 0.125]])  # 3 wide, 2 tall; exact in float32


def test_sample_at_texel_centres_is_the_texel():
    hf = HeightField(HEIGHTS, 0.1)
    for j in range(2):
        for i in range(3):
            assert hf.sample([(i + 0.5) / 3, (j + 0.5) / 2]) == HEIGHTS[j, i]


def test_sample_between_centres_by_hand():
    hf = HeightField(HEIGHTS, 0.1)
    # Halfway between texels (0, 0) and (1, 0), a quarter of the way down to row 1:
    # x = 0.5, y = 0.25: top = 0.125, bottom = 0.875, h = 0.125 + 0.25 * 0.75 = 0.3125
    u, v = (0.5 + 0.5) / 3, (0.25 + 0.5) / 2
    assert hf.sample([u, v]) == pytest.approx(0.3125, abs=1e-15)


def test_wrap_and_clamp_at_the_borders():
    rep = HeightField(HEIGHTS, 0.1, "repeat")
    cla = HeightField(HEIGHTS, 0.1, "clamp")
    # u = 0 lies halfway between texel 2 (of the previous tile) and texel 0; v at row 0's centre.
    uv = [0.0, 0.25]
    assert rep.sample(uv) == pytest.approx(0.5 * (0.5 + 0.0), abs=1e-15)
    assert cla.sample(uv) == pytest.approx(0.0, abs=1e-15)
    # v = 1 lies halfway between row 1 and row 0 (next tile); u at column 1's centre.
    uv = [0.5, 1.0]
    assert rep.sample(uv) == pytest.approx(0.5 * (0.75 + 0.25), abs=1e-15)
    assert cla.sample(uv) == pytest.approx(0.75, abs=1e-15)
    # Far outside: repeat is periodic, clamp holds the corner texel.
    assert rep.sample([0.3 + 17, 0.6 - 5]) == pytest.approx(rep.sample([0.3, 0.6]), abs=1e-12)
    assert cla.sample([-40.0, 99.0]) == pytest.approx(1.0)


@settings(max_examples=50, deadline=None)
@given(u=st.floats(-3, 3), v=st.floats(-3, 3), k=st.integers(-5, 5), m=st.integers(-5, 5))
def test_repeat_is_periodic_and_bounded(u, v, k, m):
    hf = HeightField(HEIGHTS, 0.1)
    a = hf.sample([u, v])
    assert 0.0 <= a <= 1.0
    assert hf.sample([u + k, v + m]) == pytest.approx(a, abs=1e-9)


def test_with_depth_shares_the_texels_and_changes_the_digest():
    hf = HeightField(HEIGHTS, 0.1)
    other = hf.with_depth(0.2)
    assert other.heights is hf.heights and other.depth == 0.2
    assert other.digest() != hf.digest()
    assert HeightField(HEIGHTS, 0.1).digest() == hf.digest()
    assert not hf.heights.flags.writeable


def test_more_texels_than_32_bit_indices_reach_are_rejected(monkeypatch):
    """The kernels index texels with 32-bit integers; a larger map is refused up front, by name
    (the real limit, 2^31 - 1 texels, is lowered here rather than allocating 8 GiB)."""
    import parallax.heightfield

    monkeypatch.setattr(parallax.heightfield, "MAX_TEXELS", 15)
    with pytest.raises(ValueError, match=r"big: 4x4 heights are too many \(16 > 15 texels"):
        HeightField(np.zeros((4, 4)), 0.1, name="big")
    HeightField(np.zeros((3, 5)), 0.1, name="fits")  # 15 texels: accepted
