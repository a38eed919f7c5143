"""Bad scenes: one line on stderr naming the file, the key path and the problem; exit code 2."""

import pytest

from renderer.cli import main
from renderer.scene import SceneError, parse_scene

from renderer_helpers import MINIMAL, SCENES

TEX = SCENES / "textures" / "bricks_ambientcg"
GOOD = MINIMAL.format(albedo=TEX / "Bricks076C_diffuse.png", height=TEX / "Bricks076C_height.png")


def _run(tmp_path, capsys, text, extra=()):
    path = tmp_path / "bad.toml"
    path.write_text(text)
    out_png = tmp_path / "out.png"
    rc = main(["render", str(path), "-o", str(out_png), *extra])
    err = capsys.readouterr().err
    assert rc == 2, err
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert "Traceback" not in err
    assert not out_png.exists()
    assert lines[0].startswith(f"{path}: "), lines[0]
    return lines[0]


CASES = [
    # (name, edit of the good scene, expected key path, expected words)
    ("misspelt key", lambda t: t.replace("width = 48", "widht = 48"), "output.widht", ["unknown key", "did you mean 'width'?"]),
    ("unknown table", lambda t: t + "[camra]\neye = [1, 2, 3]\n", "camra", ["unknown key", "did you mean 'camera'?"]),
    ("wrong type", lambda t: t.replace("width = 48", 'width = "wide"'), "output.width", ["must be an integer", "'wide'"]),
    ("wrong type vector", lambda t: t.replace("eye = [0.0, -1.2, 1.0]", "eye = [0.0, 1.0]"), "camera.eye", ["array of 3 numbers"]),
    ("negative number", lambda t: t.replace("depth = 0.05", "depth = -0.05"), "materials.m.depth", ["must not be negative"]),
    ("non-finite number", lambda t: t.replace("depth = 0.05", "depth = nan"), "materials.m.depth", ["finite"]),
    ("infinite in a vector", lambda t: t.replace("eye = [0.0, -1.2, 1.0]", "eye = [0.0, -inf, 1.0]"), "camera.eye[1]", ["finite"]),
    ("missing image", lambda t: t.replace(str(TEX / "Bricks076C_height.png"), "no/such/height.png"), "materials.m.height", ["height image not found"]),
    ("unknown method", lambda t: t.replace('method = "layered"', 'method = "layerd"'), "materials.m.method", ["unknown parallax method", "did you mean 'layered'?"]),
    ("unknown parameter", lambda t: t + "[materials.m.params]\nmax_layer = 8\n", "materials.m.params.max_layer", ["unknown parameter", "did you mean 'max_layers'?"]),
    ("bad parameter value", lambda t: t + "[materials.m.params]\nrefine = \"linera\"\n", "materials.m.params.refine", ["did you mean 'linear'?"]),
    ("unknown material", lambda t: t.replace('material = "m"', 'material = "n"'), "objects[0].material", ["unknown material 'n'"]),
    ("unknown shape", lambda t: t.replace('shape = "plane"', 'shape = "plain"'), "objects[0].shape", ["did you mean 'plane'?"]),
    ("shape parameter of another shape", lambda t: t.replace('shape = "plane"', 'shape = "plane"\nradius = 2.0'), "objects[0].radius", ["unknown key"]),
    ("unknown effect", lambda t: t + "[effects]\nsilouette = true\n", "effects.silouette", ["unknown effect", "did you mean 'silhouette'?"]),
    ("effect needing another", lambda t: t + "[effects]\nself_shadow = true\n", "effects.self_shadow", ["needs effects.lighting"]),
    ("no objects", lambda t: t[: t.index("[[objects]]")], "objects", ["no objects"]),
    ("wrong format", lambda t: t.replace("format = 1", "format = 2"), "format", ["unsupported scene format 2"]),
    ("format not first", lambda t: t.replace('format = 1\ndescription = "test"', 'description = "test"\nformat = 1'), "format", ["first key"]),
    ("zero up vector", lambda t: t.replace("eye = [0.0, -1.2, 1.0]", "eye = [0.0, -1.2, 1.0]\nup = [0, 0, 0]"), "camera.up", ["zero vector"]),
]


@pytest.mark.parametrize("name,edit,key,words", CASES, ids=[c[0] for c in CASES])
def test_bad_scene_one_line(tmp_path, capsys, name, edit, key, words):
    line = _run(tmp_path, capsys, edit(GOOD))
    assert f": {key}: " in line, line
    for w in words:
        assert w in line, line


def test_empty_scene(tmp_path, capsys):
    line = _run(tmp_path, capsys, "")
    assert "empty" in line
    line = _run(tmp_path, capsys, "# only a comment\n\n")
    assert "empty" in line


def test_toml_syntax_error_names_the_line(tmp_path, capsys):
    text = GOOD.replace("height = 32", "height = = 32")
    line = _run(tmp_path, capsys, text)
    lineno = text.splitlines().index("height = = 32") + 1
    assert f": line {lineno}: TOML syntax error" in line


def test_unreadable_image(tmp_path, capsys):
    bad = tmp_path / "broken.png"
    bad.write_bytes(b"not a png at all")
    line = _run(tmp_path, capsys, GOOD.replace(str(TEX / "Bricks076C_height.png"), str(bad)))
    assert ": materials.m.height: " in line and "broken.png: height image: not an image file" in line


def test_paths_resolve_relative_to_the_scene_file(tmp_path):
    text = GOOD.replace(str(TEX / "Bricks076C_height.png"), "textures/bricks_ambientcg/Bricks076C_height.png")
    scene = parse_scene(text, file="s.toml", base=SCENES)
    assert scene.materials["m"].height == SCENES / "textures" / "bricks_ambientcg" / "Bricks076C_height.png"
    with pytest.raises(SceneError, match="height image not found"):
        parse_scene(text, file="s.toml", base=tmp_path)


def test_bad_set_and_method_options(tmp_path, capsys):
    line = _run(tmp_path, capsys, GOOD, ["--set", "materials.m.depht=0.1"])
    assert "materials.m.depht" in line and "did you mean 'depth'?" in line
    line = _run(tmp_path, capsys, GOOD, ["--set", "output.width=[1,"])
    assert "output.width" in line and "not a TOML value" in line
    line = _run(tmp_path, capsys, GOOD, ["--method", "exactt"])
    assert "materials.m.method" in line and "did you mean 'exact'?" in line


def test_missing_scene_file(tmp_path, capsys):
    rc = main(["render", str(tmp_path / "nope.toml"), "-o", str(tmp_path / "o.png")])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and len(err.splitlines()) == 1 and "not found" in err


def test_bad_command_line_is_one_line(capsys):
    assert main(["render"]) == 2
    assert len(capsys.readouterr().err.strip().splitlines()) == 1
    assert main(["rendr", "x"]) == 2
    assert len(capsys.readouterr().err.strip().splitlines()) == 1
