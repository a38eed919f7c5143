"""The README's gallery: every thumbnail it shows has its scene and comes from ``renderer.gallery``."""

import re
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from renderer import gallery

ROOT = Path(__file__).resolve().parents[2]


def test_thumbnail_keeps_the_aspect_and_averages_flat_colour():
    """A 1280 x 720 frame becomes 320 x 180; a flat colour stays that colour (Lanczos sums to one),
    and a left/right split stays split at the middle."""
    frame = np.zeros((720, 1280, 3), np.uint8)
    frame[:, :640] = (200, 100, 50)
    small = gallery.thumbnail(frame)
    assert small.shape == (180, 320, 3) and small.dtype == np.uint8
    np.testing.assert_array_equal(small[:, :150], np.broadcast_to([200, 100, 50], (180, 150, 3)))
    np.testing.assert_array_equal(small[:, 170:], 0)
    assert gallery.thumbnail(np.zeros((100, 50, 3), np.uint8)).shape == (640, 320, 3)
    with pytest.raises(ValueError, match="uint8"):
        gallery.thumbnail(np.zeros((10, 10, 3), np.float32))


def test_every_gallery_image_in_the_readme_is_a_bundled_scene_thumbnail():
    readme = (ROOT / "README.md").read_text()
    shown = re.findall(r"\]\(docs/gallery/([a-z_]+)\.png\)", readme)
    assert shown, "the README shows no gallery"
    assert "python -m renderer.gallery" in readme
    for name in shown:
        assert (ROOT / "scenes" / f"{name}.toml").is_file(), name
        png = ROOT / "docs" / "gallery" / f"{name}.png"
        with Image.open(png) as im:
            assert im.size[0] == gallery.THUMB_WIDTH, (name, im.size)


def test_unknown_scene_names_are_refused_with_the_bundled_list(capsys):
    with pytest.raises(SystemExit):
        gallery.main(["--scenes", "bench,nosuch"])
    err = capsys.readouterr().err
    assert "nosuch" in err and "bench" in err
