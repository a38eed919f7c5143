"""A failing render never leaves a truncated PNG or JSON and never replaces a good file."""

import os

import pytest

import raster.io
from renderer.cli import main


def _good_outputs(minimal_scene, tmp_path):
    png, js = tmp_path / "out.png", tmp_path / "out.json"
    assert main(["render", str(minimal_scene), "-o", str(png), "--counters", str(js)]) == 0
    return png, js, png.read_bytes(), js.read_bytes()


def _leftovers(tmp_path):
    return [p.name for p in tmp_path.iterdir() if p.name.endswith(".tmp")]


def test01_failure_mid_write_keeps_the_good_png(minimal_scene, tmp_path, monkeypatch, capsys):
    png, js, png_bytes, js_bytes = _good_outputs(minimal_scene, tmp_path)
    real_fdopen = os.fdopen

    class HalfWriter:
        """Writes half of the data, then the disk is 'full'."""

        def __init__(self, f):
            self.f = f

        def __enter__(self):
            return self

        def __exit__(self, *exc):
            self.f.close()

        def write(self, data):
            self.f.write(data[: len(data) // 2])
            raise OSError(28, "No space left on device")

    monkeypatch.setattr(raster.io.os, "fdopen", lambda fd, mode: HalfWriter(real_fdopen(fd, mode)))
    rc = main(["render", str(minimal_scene), "-o", str(png), "--counters", str(js), "--set", "output.width=40"])
    err = capsys.readouterr().err
    assert rc == 2 and "No space left" in err and len(err.strip().splitlines()) == 1
    assert png.read_bytes() == png_bytes and js.read_bytes() == js_bytes
    assert _leftovers(tmp_path) == []


def test02_failure_writing_json_keeps_the_good_json(minimal_scene, tmp_path, monkeypatch, capsys):
    png, js, png_bytes, js_bytes = _good_outputs(minimal_scene, tmp_path)
    calls = []
    real_replace = os.replace

    def replace(src, dst):
        calls.append(dst)
        if str(dst).endswith(".json"):
            raise OSError(5, "Input/output error")
        return real_replace(src, dst)

    monkeypatch.setattr(raster.io.os, "replace", replace)
    rc = main(["render", str(minimal_scene), "-o", str(png), "--counters", str(js)])
    assert rc == 2
    assert js.read_bytes() == js_bytes  # the old, complete JSON
    assert _leftovers(tmp_path) == []


def test03_interrupted_render_writes_nothing(minimal_scene, tmp_path, monkeypatch, capsys):
    png, js, png_bytes, js_bytes = _good_outputs(minimal_scene, tmp_path)
    import renderer.pipeline

    def interrupted(*a, **k):
        raise KeyboardInterrupt

    # The frame's last stage (compose encodes straight to sRGB8 without supersampling).
    monkeypatch.setattr(renderer.pipeline, "to_srgb8", interrupted)
    monkeypatch.setattr(renderer.pipeline, "compose", interrupted)
    rc = main(["render", str(minimal_scene), "-o", str(png), "--counters", str(js)])
    assert rc == 130
    assert png.read_bytes() == png_bytes and js.read_bytes() == js_bytes
    assert _leftovers(tmp_path) == []


def test04_missing_output_directory_fails_before_rendering(minimal_scene, tmp_path, capsys):
    rc = main(["render", str(minimal_scene), "-o", str(tmp_path / "no" / "out.png")])
    assert rc == 2 and "does not exist" in capsys.readouterr().err
