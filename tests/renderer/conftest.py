"""Fixtures of the renderer tests: small height images and scene files in a temporary folder."""

import numpy as np
import pytest

from renderer_helpers import MINIMAL, SCENES


@pytest.fixture
def grey_png(tmp_path):
    """Write a grey 8-bit PNG from an array of heights in [0, 1]; returns its path."""
    import imageio.v3 as iio

    def make(heights, name="h.png"):
        path = tmp_path / name
        iio.imwrite(path, np.round(np.asarray(heights) * 255).astype(np.uint8))
        return path

    return make


@pytest.fixture
def minimal_scene(tmp_path):
    """A valid scene file using the bundled brick textures; returns its path."""
    tex = SCENES / "textures" / "bricks_ambientcg"
    path = tmp_path / "scene.toml"
    path.write_text(MINIMAL.format(albedo=tex / "Bricks076C_diffuse.png", height=tex / "Bricks076C_height.png"))
    return path
