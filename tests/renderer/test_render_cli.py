"""Every bundled scene renders from the command line to a PNG, a counters JSON and a heat map."""

import json

import imageio.v3 as iio
import numpy as np
import pytest

from renderer.cli import main as raster_main
from renderer.cli import main

from renderer_helpers import BUNDLED, SCENES


def test_bundled_scenes_exist():
    names = {p.stem for p in BUNDLED}
    assert {"bench", "bricks", "rock", "terrain", "roof", "panel", "grazing", "sunken"} <= names


@pytest.mark.parametrize("scene", BUNDLED, ids=lambda p: p.stem)
def test_bundled_scene_renders(scene, tmp_path, capsys):
    png, js, heat = tmp_path / "out.png", tmp_path / "c.json", tmp_path / "heat.png"
    rc = main(["render", str(scene), "-o", str(png), "--counters", str(js), "--heatmap",
               f"parallax/iterations:{heat}", "--set", "output.width=64", "--set", "output.height=36",
               "--set", "output.supersampling=1", "--threads", "2"])
    out, err = capsys.readouterr()
    assert rc == 0, err
    image = iio.imread(png)
    assert image.shape == (36, 64, 3) and image.dtype == np.uint8
    assert image.std() > 2  # not a blank frame
    report = json.loads(js.read_text())
    assert report["width"] == 64 and "parallax/iterations" in report["counters"]
    assert report["counters"]["parallax/iterations"]["total"] > 0
    assert iio.imread(heat).ndim == 3
    assert "wrote" in out


def test_repeat_prints_per_stage_timings(minimal_scene, tmp_path, capsys):
    rc = main(["render", str(minimal_scene), "-o", str(tmp_path / "a.png"), "--repeat", "3"])
    out = capsys.readouterr().out
    assert rc == 0
    for stage in ("raster", "parallax", "albedo", "compose", "total"):
        assert stage in out
    assert "(3 renders)" in out


def test_method_override_and_set(minimal_scene, tmp_path, capsys):
    js = tmp_path / "c.json"
    assert main(["render", str(minimal_scene), "-o", str(tmp_path / "a.png"), "--method", "offset",
                 "--counters", str(js)]) == 0
    counters = json.loads(js.read_text())["counters"]
    # offset: exactly one iteration per fragment
    assert counters["parallax/iterations"]["max"] == 1
    assert main(["render", str(minimal_scene), "-o", str(tmp_path / "a.png"), "--set", "materials.m.depth=0",
                 "--counters", str(js)]) == 0
    assert "parallax/iterations" not in json.loads(js.read_text())["counters"]  # depth 0: no kernel, nothing counted


def test_scenes_lists_descriptions(capsys):
    assert main(["scenes"]) == 0
    out = capsys.readouterr().out
    for p in BUNDLED:
        assert p.stem in out
    assert "bench view" in out


def test_raster_entry_points_still_work(tmp_path, capsys):
    assert raster_main(["--version"]) == 0
    assert "raster" in capsys.readouterr().out
    assert raster_main(["example", "-o", str(tmp_path / "e.png"), "--width", "64", "--height", "36"]) == 0
    assert iio.imread(tmp_path / "e.png").shape == (36, 64, 3)


def test_compare_writes_a_grid(tmp_path, capsys):
    out = tmp_path / "grid.png"
    rc = main(["compare", str(SCENES / "bench.toml"), "-o", str(out), "--set", "output.width=48",
               "--set", "output.height=27", "--methods", "offset,layered"])
    text = capsys.readouterr().out
    assert rc == 0
    assert iio.imread(out).shape[1] > 200
    for name in ("offset", "layered", "exact"):
        assert name in text


def test_bad_heatmap_counter_is_one_line(minimal_scene, tmp_path, capsys):
    good = tmp_path / "a.png"
    rc = main(["render", str(minimal_scene), "-o", str(good), "--heatmap", f"parallax/iteration:{tmp_path / 'h.png'}"])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and len(err.splitlines()) == 1
    assert "did you mean 'parallax/iterations'?" in err
    assert not good.exists()  # nothing written when an option is bad
