"""Hostile input that reaches the kernels: the command-line reproductions of the hostile-input report.

``raster render scenes/bench.toml --set materials.bricks.depth=1e308`` (or ``uv_scale``, or
``objects[0].tiles``) segfaulted in every method but ``exact``; tiny depths segfaulted ``donnelly``
and ``refined``; ``raster bake --depth 1e308`` raised an OverflowError and ``--size 4096,4096,16`` ran
for minutes.  Each must now end with exit 2 and one line naming the key, the value or the limit (no
traceback, no output written), or, for values the limits accept, render.  Every command runs in a
subprocess (``renderer.cli.main`` there), so that a segfault fails the test instead of ending pytest.
"""

import json
import os
import subprocess
import sys
import time

import imageio.v3 as iio
import numpy as np
import pytest

from renderer_helpers import MINIMAL, ROOT, SCENES

BENCH = SCENES / "bench.toml"
SMALL_FRAME = ["--set", "output.width=64", "--set", "output.height=36"]
KERNEL_METHODS = ["offset", "layered", "donnelly", "refined", "exact"]

#: Runs ``renderer.cli.main`` once per case in one interpreter and prints, per case, the exit code
#: and what went to stderr (a crash ends it with a signal: the test sees that).
HARNESS = """
import contextlib, io, json, sys
from renderer.cli import main
out = []
for args in json.loads(sys.argv[1]):
    err = io.StringIO()
    with contextlib.redirect_stderr(err):
        rc = main(args)
    out.append({"rc": rc, "err": err.getvalue()})
print(json.dumps(out))
"""


def run_cli(cases, tmp_path, timeout=600):
    """``[(exit code, stderr lines)]`` of ``main(args)`` for each ``args`` in ``cases``."""
    env = dict(os.environ, RASTER_CACHE_DIR=str(tmp_path / "cache"), OPENBLAS_NUM_THREADS="1")
    proc = subprocess.run([sys.executable, "-c", HARNESS, json.dumps([[str(a) for a in c] for c in cases])],
                          cwd=ROOT, env=env, capture_output=True, text=True, timeout=timeout)
    assert proc.returncode == 0, f"the commands crashed (exit {proc.returncode}): {proc.stderr[-3000:]}"
    return [(r["rc"], r["err"].strip().splitlines()) for r in json.loads(proc.stdout.strip().splitlines()[-1])]


def assert_refused(result, *words):
    rc, lines = result
    assert rc == 2 and len(lines) == 1, lines
    assert "Traceback" not in lines[0]
    for w in words:
        assert w in lines[0], (w, lines[0])


@pytest.fixture
def small_scene(tmp_path):
    """A scene with a 32 x 32 height map and a 16 x 16 albedo: bakes at any depth take a moment."""
    rng = np.random.default_rng(7)
    height = tmp_path / "h.png"
    albedo = tmp_path / "a.png"
    iio.imwrite(height, (rng.random((32, 32)) * 255).astype(np.uint8))
    iio.imwrite(albedo, (rng.random((16, 16, 3)) * 255).astype(np.uint8))
    path = tmp_path / "scene.toml"
    path.write_text(MINIMAL.format(albedo=albedo, height=height))
    return path


# -- the report's reproductions --------------------------------------------------------------------------
@pytest.mark.parametrize("key, value, words", [
    ("materials.bricks.depth", "1e308", ("materials.bricks.depth", "1e+308", "MAX_DEPTH_UV_SCALE")),
    ("materials.bricks.uv_scale", "1e308", ("materials.bricks.uv_scale", "1e+308")),
    ("objects[0].tiles", "1e308", ("objects[0].tiles", "1e+308")),
])
def test_the_reported_overflows_are_refused_by_key_for_every_method(tmp_path, key, value, words):
    outs = [tmp_path / f"{m}.png" for m in KERNEL_METHODS]
    results = run_cli([["render", BENCH, "-o", out, "--method", m, "--set", f"{key}={value}", *SMALL_FRAME]
                       for m, out in zip(KERNEL_METHODS, outs)], tmp_path)
    for m, result, out in zip(KERNEL_METHODS, results, outs):
        assert_refused(result, *words)
        assert not out.exists(), m


@pytest.mark.parametrize("depth", ["5e-324", "1e-310"])
def test_a_flat_relief_renders_the_plain_texture_image(tmp_path, depth):
    """Depths too small to be a relief (donnelly and refined segfaulted on them): every method
    renders exactly the ``depth = 0`` image."""
    cases, outs = [], []
    for m in KERNEL_METHODS:
        for d in (depth, "0"):
            out = tmp_path / f"{m}-{d}.png"
            outs.append(out)
            cases.append(["render", BENCH, "-o", out, "--method", m, "--set", f"materials.bricks.depth={d}",
                          *SMALL_FRAME])
    results = run_cli(cases, tmp_path)
    assert all(rc == 0 for rc, _ in results), results
    for k, m in enumerate(KERNEL_METHODS):
        assert outs[2 * k].read_bytes() == outs[2 * k + 1].read_bytes(), m


def test_extreme_values_the_limits_accept_render_with_every_method(tmp_path, small_scene):
    """At the limits themselves (depth * uv_scale = 1e4, tiles = 1e4, grazing and straight-down
    views) every method renders: the kernels' clamps hold where the readers let values through."""
    settings = [
        ["materials.m.depth=10000"],
        ["materials.m.depth=1", "materials.m.uv_scale=10000"],
        ["objects[0].tiles=10000", "materials.m.depth=0.5"],
        ["camera.eye=[0, -1000, 0.001]", "materials.m.depth=100"],  # grazing: V.z near 0
        ["camera.eye=[0, 0, 3]", "camera.up=[0, 1, 0]", "materials.m.depth=10000"],
    ]
    cases, outs = [], []
    for m in KERNEL_METHODS:
        for i, s in enumerate(settings):
            out = tmp_path / f"{m}-{i}.png"
            outs.append(out)
            sets = [x for kv in s for x in ("--set", kv)]
            cases.append(["render", small_scene, "-o", out, "--method", m, *sets])
    results = run_cli(cases, tmp_path)
    for (rc, lines), out, case in zip(results, outs, cases):
        assert rc == 0 and out.exists(), (case, lines)
        assert iio.imread(out).shape == (32, 48, 3)


def test_a_layer_count_over_the_limit_is_refused_naming_it(tmp_path, small_scene):
    results = run_cli([["render", small_scene, "-o", tmp_path / "x.png", "--set", "materials.m.params.max_layers=5000"],
                       ["render", small_scene, "-o", tmp_path / "y.png", "--set", "materials.m.method=\"refined\"",
                        "--set", "materials.m.params.omega=\"hemisphere\"",
                        "--set", "materials.m.params.directions=5000"]], tmp_path)
    assert_refused(results[0], "materials.m", "'max_layers' is 5000, over the limit MAX_LAYERS = 1024")
    assert_refused(results[1], "materials.m", "'directions' is 5000, over the limit MAX_DIRECTIONS = 256")


# -- bakes -------------------------------------------------------------------------------------------------
def test_bakes_past_the_limits_are_refused_quickly_naming_them(tmp_path):
    height = SCENES / "textures" / "bricks_ambientcg" / "Bricks076C_height.png"
    out = tmp_path / "m.npz"
    start = time.perf_counter()
    results = run_cli([
        ["bake", height, "--method", "donnelly", "-o", out, "--depth", "1e308"],
        ["bake", height, "--method", "refined", "-o", out, "--depth", "1e308"],
        ["bake", height, "--method", "donnelly", "-o", out, "--size", "4096,4096,16"],
        ["bake", height, "--method", "donnelly", "-o", out, "--size", "match"],  # 1024 x 1024 x 64 at 0.05
        ["bake", height, "--method", "cone", "-o", out, "--depth", "5e-324"],
        ["bake", height, "--method", "refined", "-o", out, "--directions", "5000"],
    ], tmp_path)
    elapsed = time.perf_counter() - start
    assert_refused(results[0], "depth is 1e+308, over the limit MAX_DEPTH_UV_SCALE")
    assert_refused(results[1], "depth is 1e+308, over the limit MAX_DEPTH_UV_SCALE")
    assert_refused(results[2], "--size", "268435456, over the limit MAX_BAKE_VOXELS = 33554432")
    assert_refused(results[3], "map_size 'match' [1024, 1024, 52]", "MAX_BAKE_VOXELS")
    assert_refused(results[4], "depth 4.94066e-324 is flat")
    assert_refused(results[5], "directions is 5000, over the limit MAX_DIRECTIONS = 256")
    assert not out.exists()
    assert elapsed < 60, f"refusals took {elapsed:.0f} s: something ran before the checks"


def test_a_deep_bake_stays_within_the_memory_budget(tmp_path, small_scene):
    """Depth 1e4 (the limit): the padded domain would be millions of texels wide; the bake narrows
    its bands and finishes (its memory is measured in docs; here: it completes, and the map reads)."""
    height = tmp_path / "h.png"
    out = tmp_path / "deep.npz"
    results = run_cli([["bake", height, "--method", m, "-o", out, "--depth", "10000"] for m in ("donnelly", "refined")]
                      + [["bake", height, "--method", "donnelly", "--textbook", "-o", out, "--depth", "10000"],
                         ["inspect", out]], tmp_path)
    for rc, lines in results:
        assert rc == 0, lines
    assert out.exists()


# -- map files ---------------------------------------------------------------------------------------------
def _bad_map(path, mutate):
    """A distance map file with a valid checksum whose contents ``mutate`` spoils."""
    from parallax import HeightField
    from parallax.bakers.euclidean import bake_euclidean

    dm = bake_euclidean(HeightField(np.random.default_rng(2).random((12, 12)), 0.1), (8, 8, 4), "float32")
    dm.values = dm.values.copy()
    mutate(dm)
    path.write_bytes(dm.to_bytes())
    return path


def test_inspect_refuses_maps_with_bad_distances_naming_the_file(tmp_path):
    nan = _bad_map(tmp_path / "nan.npz", lambda dm: dm.values.__setitem__((1, 2, 3), np.nan))
    neg = _bad_map(tmp_path / "neg.npz", lambda dm: dm.values.__setitem__((0, 0, 0), -1.0))
    shape = _bad_map(tmp_path / "shape.npz", lambda dm: setattr(dm, "values", np.ascontiguousarray(dm.values[:2])))
    results = run_cli([["inspect", p] for p in (nan, neg, shape)], tmp_path)
    assert_refused(results[0], str(nan), "NaN, infinite or negative", "voxel (u 3, v 2, w 1): nan")
    assert_refused(results[1], str(neg), "NaN, infinite or negative", "-1.0")
    assert_refused(results[2], str(shape), "8x8x2 voxels but its parameters say map_size [8, 8, 4]")


def test_a_nan_cache_entry_is_rebuilt_and_renders_the_same_image(tmp_path, small_scene, monkeypatch):
    from parallax import HeightField
    from parallax.bakers.cache import cache_path
    from parallax.bakers.distance_map import DistanceMap
    from parallax.bakers.euclidean import euclidean_params, resolve_map_size

    sets = ["--set", "materials.m.method=\"donnelly\"", "--set", "materials.m.params.storage=\"float32\""]
    first, second = tmp_path / "first.png", tmp_path / "second.png"
    (rc, lines), = run_cli([["render", small_scene, "-o", first, *sets]], tmp_path)
    assert rc == 0, lines
    monkeypatch.setenv("RASTER_CACHE_DIR", str(tmp_path / "cache"))  # where run_cli's commands cache
    hf = HeightField.from_image(tmp_path / "h.png", 0.05)
    path = cache_path(hf.digest(), "euclidean", euclidean_params(resolve_map_size(hf, "auto"), "float32", True))
    assert path.exists()
    dm = DistanceMap.load(path)
    dm.values = np.full_like(dm.values, np.nan)
    path.write_bytes(dm.to_bytes())  # a valid checksum over NaN distances
    (rc, lines), = run_cli([["render", small_scene, "-o", second, *sets]], tmp_path)
    assert rc == 0, lines
    assert any("rejected" in line and "NaN" in line for line in lines), lines
    assert second.read_bytes() == first.read_bytes()
    assert np.isfinite(DistanceMap.load(path).values).all()  # and the entry was rewritten
