"""Hostile input at the readers: scene files, ``--set`` values, images and options.

Each case is a reproduction from the hostile-input report: it must end with exit 2 and one line
naming the file, the key or the limit (or exit 0 where the input is valid), with no traceback and
no output written.
"""

import os

import imageio.v3 as iio
import numpy as np
import pytest

from raster import limits
from raster.io import read_image
from renderer.cli import main

from renderer_helpers import MINIMAL, SCENES

TEX = SCENES / "textures" / "bricks_ambientcg"
GOOD = MINIMAL.format(albedo=TEX / "Bricks076C_diffuse.png", height=TEX / "Bricks076C_height.png")


def _render(tmp_path, capsys, scene, *extra):
    """Run ``raster render``; return (exit code, the stderr lines, whether the PNG was written)."""
    out = tmp_path / "out.png"
    if out.exists():
        out.unlink()
    rc = main(["render", str(scene), "-o", str(out), *extra])
    err = capsys.readouterr().err
    assert "Traceback" not in err
    return rc, err.strip().splitlines(), out.exists()


def _refused(tmp_path, capsys, scene, *extra):
    rc, lines, written = _render(tmp_path, capsys, scene, *extra)
    assert rc == 2 and len(lines) == 1 and not written, lines
    return lines[0]


@pytest.fixture
def good_scene(tmp_path):
    path = tmp_path / "scene.toml"
    path.write_text(GOOD)
    return path


def test_an_integer_beyond_the_float_range_is_refused_by_key(tmp_path, capsys, good_scene):
    line = _refused(tmp_path, capsys, good_scene, "--set", "materials.m.depth=" + "1" * 310)
    assert "materials.m.depth: must be a finite number, got an integer of 310 digits" in line


def test_deeply_nested_toml_is_refused_with_the_nesting_limit(tmp_path, capsys):
    for text in ("format = 1\nx = " + "[" * 600 + "]" * 600 + "\n",  # deep enough to exhaust tomllib's recursion
                 "format = 1\nx = " + "{a = " * 40 + "1" + "}" * 40 + "\n"):  # parses, but nests 41 deep
        path = tmp_path / "deep.toml"
        path.write_text(text)
        line = _refused(tmp_path, capsys, path)
        assert line.startswith(f"{path}: ") and "MAX_SCENE_NESTING = 32" in line


def test_a_fifo_or_a_device_as_the_scene_is_refused_without_blocking(tmp_path, capsys):
    fifo = tmp_path / "scene.toml"
    os.mkfifo(fifo)
    assert "scene file is a named pipe (FIFO), not a regular file" in _refused(tmp_path, capsys, fifo)
    assert "scene file is a character device, not a regular file" in _refused(tmp_path, capsys, "/dev/zero")


def test_an_oversized_scene_file_is_refused_with_the_limit(tmp_path, capsys):
    path = tmp_path / "big.toml"
    path.write_text(GOOD + "#" * (limits.MAX_SCENE_BYTES + 10) + "\n")
    assert "MAX_SCENE_BYTES" in _refused(tmp_path, capsys, path)


def test_a_utf8_bom_is_accepted(tmp_path, capsys):
    path = tmp_path / "bom.toml"
    path.write_bytes(b"\xef\xbb\xbf" + GOOD.encode())
    rc, lines, written = _render(tmp_path, capsys, path)
    assert rc == 0 and written, lines


def test_a_misspelt_material_in_set_is_refused_with_a_suggestion(tmp_path, capsys, good_scene):
    line = _refused(tmp_path, capsys, good_scene, "--set", "materials.mm.depth=0.5")
    assert "no material 'mm' (did you mean 'm'?)" in line


def test_set_method_drops_the_old_methods_params_like_dash_dash_method(tmp_path, capsys):
    path = tmp_path / "scene.toml"
    path.write_text(GOOD + "[materials.m.params]\nmax_layers = 16\n")
    rc, lines, _ = _render(tmp_path, capsys, path, "--set", "materials.m.method=exact")
    assert rc == 0, lines
    # The new method's own parameters may still be set beside it.
    rc, lines, _ = _render(tmp_path, capsys, path, "--set", "materials.m.method=offset",
                           "--set", "materials.m.params.limit=true")
    assert rc == 0, lines


def test_an_effect_without_parameters_says_so(tmp_path, capsys):
    path = tmp_path / "scene.toml"
    path.write_text(GOOD + "[effects.mipmap]\n")
    line = _refused(tmp_path, capsys, path, "--set", "effects.mipmap.levels=3")
    assert line.endswith("effects.mipmap.levels: unknown key; effects.mipmap takes no keys")


def test_options_cannot_be_abbreviated(tmp_path, capsys, good_scene):
    line = _refused(tmp_path, capsys, good_scene, "--meth", "exact")
    assert "unrecognized arguments: --meth exact" in line


@pytest.mark.parametrize("key, value, words", [
    ("output.width", "4096", "MAX_FRAME_SAMPLES"),
    ("lights", '[{type = "point", position = [0, 0, 1], intensity = 1e300}]', "lights[0].intensity: must be <= 1e+06"),
    ("camera.eye", "[0, -1e300, 1]", "camera.eye[1]: must be >= -1e+06"),
    ("objects[0].subdivisions", "4096", f"must be <= {limits.MAX_SUBDIVISIONS}"),
    ("materials.m.uv_scale", "1e300", "materials.m.uv_scale: must be <= 10000"),
])
def test_values_that_would_overflow_are_refused_by_key(tmp_path, capsys, good_scene, key, value, words):
    extra = ["--set", "output.height=4096"] if key == "output.width" else []
    line = _refused(tmp_path, capsys, good_scene, "--set", f"{key}={value}", *extra)
    assert words in line, line


def test_hidden_objects_and_one_pixel_frames_render(tmp_path, capsys):
    sunken = SCENES / "sunken.toml"
    for extra in (["--set", "objects[1].translate=[0,0,50]", "--set", "objects[2].translate=[0,0,50]",
                   "--set", "output.width=64", "--set", "output.height=36"],
                  ["--set", "output.width=1", "--set", "output.height=1"],
                  ["--set", "output.width=16384", "--set", "output.height=1"]):
        rc, lines, written = _render(tmp_path, capsys, sunken, *extra)
        assert rc == 0 and written, (extra, lines)


# -- images -----------------------------------------------------------------------------------------
def _declared_png(path, width, height):
    """A valid PNG header that declares ``width x height`` grey pixels, followed by too little data."""
    import struct
    import zlib

    def chunk(kind, data):
        return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data) & 0xFFFFFFFF)

    path.write_bytes(b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", struct.pack(">IIBBBBB", width, height, 8, 0, 0, 0, 0))
                     + chunk(b"IDAT", zlib.compress(b"\0" * 100)) + chunk(b"IEND", b""))
    return path


def test_an_image_declaring_too_many_pixels_is_refused_before_decoding(tmp_path):
    import resource

    path = _declared_png(tmp_path / "huge.png", 12000, 12000)
    before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    with pytest.raises(ValueError, match=r"pixel count \(12000x12000\) is 144000000, over the limit MAX_IMAGE_PIXELS"):
        read_image(path, "height")
    assert resource.getrusage(resource.RUSAGE_SELF).ru_maxrss - before < 100 * 1024  # KiB: nothing was decoded


def test_multi_frame_images_are_refused_and_a_single_frame_gif_is_read(tmp_path):
    from PIL import Image

    rng = np.random.default_rng(1)
    frames = [Image.fromarray((rng.random((8, 8, 3)) * 255).astype(np.uint8)) for _ in range(3)]
    frames[0].save(tmp_path / "anim.png", save_all=True, append_images=frames[1:])
    frames[0].save(tmp_path / "pages.tif", save_all=True, append_images=frames[1:])
    for name in ("anim.png", "pages.tif"):
        with pytest.raises(ValueError, match="has 3 frames"):
            read_image(tmp_path / name, "texture")
    grey = (rng.random((8, 8)) * 255).astype(np.uint8)
    Image.fromarray(grey).convert("RGB").save(tmp_path / "one.gif")
    pixels, scale = read_image(tmp_path / "one.gif", "texture")
    assert scale == 255.0 and pixels.shape == (8, 8, 3)
    # GIF is a 256-colour palette format: a grey image survives exactly.
    assert np.array_equal(pixels[..., 0], grey)


@pytest.mark.parametrize("content, words", [(b"", "the file is empty"), (b"hello\n", "not an image file")])
def test_empty_and_text_files_named_png_say_what_they_are(tmp_path, content, words):
    path = tmp_path / "x.png"
    path.write_bytes(content)
    with pytest.raises(ValueError) as info:
        read_image(path, "texture")
    assert str(info.value).startswith(f"{path}: ") and words in str(info.value) and "pip" not in str(info.value)


def test_a_grey_normal_map_is_refused_by_key(tmp_path, capsys):
    for channels, word in ((1, "grey"), (2, "grey+alpha")):
        normal = tmp_path / f"n{channels}.png"
        shape = (16, 16) if channels == 1 else (16, 16, 2)
        iio.imwrite(normal, np.full(shape, 128, np.uint8))
        path = tmp_path / "scene.toml"
        path.write_text(GOOD.replace('method = "layered"', f'method = "layered"\nnormal_map = "{normal}"')
                        + '[[lights]]\ntype = "directional"\ndirection = [0, 0, -1]\n[effects]\nlighting = true\n')
        line = _refused(tmp_path, capsys, path)
        assert "materials.m.normal_map: " in line and f"has {channels} ({word})" in line, line


def test_dash_dash_method_keeps_the_parameters_set_beside_it(tmp_path, capsys):
    path = tmp_path / "scene.toml"
    path.write_text(GOOD.replace('method = "layered"', 'method = "exact"'))
    # --method drops the file's parameters (they belong to the file's method), not those of --set:
    # an out-of-range one is refused by name instead of being ignored ...
    line = _refused(tmp_path, capsys, path, "--method", "layered", "--set", "materials.m.params.max_layers=1000000")
    assert "materials.m.params.max_layers" in line and "MAX_LAYERS" in line
    # ... and a valid one is used.
    from renderer.scene import load_scene

    scene = load_scene(path, overrides=[("materials.m.params.max_layers", "64")], method="layered")
    assert scene.materials["m"].method.name == "layered" and scene.materials["m"].method.params == {"max_layers": 64}


@pytest.mark.parametrize("key", ["name", "cls", "self"])
def test_a_parameter_named_like_an_argument_is_an_unknown_parameter(tmp_path, capsys, good_scene, key):
    # Found by the hostile corpus: params.name reached parallax.get(name, **params) as a second 'name'.
    line = _refused(tmp_path, capsys, good_scene, "--set", f"materials.m.params.{key}=3")
    assert f"materials.m.params.{key}: method 'layered': unknown parameter '{key}'" in line
