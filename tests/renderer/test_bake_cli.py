"""``raster bake`` and ``raster inspect`` through the parallax.bakers API (small maps, fast)."""

import math
import re

import numpy as np
import pytest

import parallax
from parallax.bakers.distance_map import DistanceMap
from parallax.bakers.euclidean import resolve_map_size
from renderer.cli import main

from renderer_helpers import SCENES

HEIGHT = SCENES / "textures" / "terrain_raylib" / "heightmap.png"  # 128 x 128
DEPTH = 0.1
AXIS = (0.0, -0.5, -math.sqrt(0.75))  # 30 degrees from the normal, looking along +v


def _field(text, name):
    """The value part of ``raster inspect``'s line ``name``."""
    (line,) = [ln for ln in text.splitlines() if ln.startswith(name + " ")]
    return line[len(name):].strip()


@pytest.fixture(scope="module")
def hf():
    return parallax.HeightField.from_image(HEIGHT, DEPTH)


@pytest.mark.parametrize("method, extra_args, kind", [
    ("donnelly", [], "euclidean"),
    ("refined", ["--directions", "4"], "refined"),
    ("cone", ["--axis", ",".join(f"{x:.17g}" for x in AXIS), "--bin-angle", "10"], "cone"),
])
def test_bake_then_inspect_defaults(tmp_path, capsys, hf, method, extra_args, kind):
    out = tmp_path / "map.npz"
    rc = main(["bake", str(HEIGHT), "--method", method, "-o", str(out), "--depth", str(DEPTH), *extra_args])
    assert rc == 0, capsys.readouterr().err
    baked = capsys.readouterr().out
    dm = DistanceMap.load(out)
    # The default size is the methods' resolution policy: one-texel voxels for a 128^2 map, layers
    # ceil(depth / voxel width) = ceil(0.1 * 128) = 13; the default storage uint8.
    W, H, D = resolve_map_size(hf, "auto")
    assert (W, H, D) == (128, 128, 13)
    assert dm.shape == (D, H, W) and dm.values.dtype == np.uint8 and dm.kind == kind
    assert dm.params["map_size"] == [W, H, D] and dm.params["storage"] == "uint8"
    assert f"{dm.nbytes / 2**20:.2f} MiB" in baked and f"baked in {dm.bake_seconds:.2f} s" in baked

    assert main(["inspect", str(out)]) == 0
    text = capsys.readouterr().out
    assert _field(text, "kind").startswith(kind)
    assert _field(text, "size").startswith("128 x 128 x 13 voxels")
    assert _field(text, "storage").startswith("uint8")
    assert _field(text, "memory") == f"{W * H * D / 2**20:.2f} MiB" == "0.20 MiB"
    assert _field(text, "bake time") == f"{dm.bake_seconds:.2f} s"
    params = _field(text, "parameters")
    assert "map_size=[128, 128, 13]" in params and "storage=uint8" in params and "safe=True" in params
    extra = _field(text, "extra")
    assert "read=nearest" in extra
    dist = dm.distances()
    assert _field(text, "distances").startswith(f"min {dist.min():.6g}  mean {dist.mean():.6g}")
    if method == "refined":
        assert "directions=4" in params and "max_angle=70" in params
    if method == "cone":
        axis = re.search(r"axis=\[([^\]]*)\]", extra).group(1)
        np.testing.assert_allclose([float(x) for x in axis.split(",")], AXIS, atol=1e-5)
        assert "half_angle=10" in extra and "half_angle=10" in params
        gain = float(re.search(r"mean_over_euclidean=([0-9.e+-]+)", extra).group(1))
        assert gain == pytest.approx(dm.extra["mean_over_euclidean"], rel=1e-5) and gain >= 1.0


def test_the_cli_bakes_what_the_method_reads(tmp_path, capsys, hf):
    """The same parameters give the map ``refined`` bakes for that bin, and ``donnelly``'s map."""
    out = tmp_path / "bin.npz"
    axis = ",".join(f"{x:.17g}" for x in AXIS)
    assert main(["bake", str(HEIGHT), "--method", "cone", "-o", str(out), "--depth", str(DEPTH), "--axis", axis]) == 0
    method = parallax.get("refined", omega="cone", axis=AXIS, bin_angle=10.0)
    mine, theirs = DistanceMap.load(out), method.bin_map(hf, AXIS, 10.0)
    assert mine.params == theirs.params and mine.scale == theirs.scale
    np.testing.assert_array_equal(mine.values, theirs.values)
    out = tmp_path / "e.npz"
    assert main(["bake", str(HEIGHT), "--method", "donnelly", "-o", str(out), "--depth", str(DEPTH)]) == 0
    e = parallax.get("donnelly").euclidean_map(hf)
    np.testing.assert_array_equal(DistanceMap.load(out).values, e.values)
    capsys.readouterr()


@pytest.mark.parametrize("size, expect", [("16,16,4", (16, 16, 4)), ("match", None)])
def test_sizes_storage_and_textbook(tmp_path, capsys, hf, size, expect):
    out = tmp_path / "map.npz"
    rc = main(["bake", str(HEIGHT), "--method", "donnelly", "-o", str(out), "--depth", str(DEPTH), "--size", size,
               "--storage", "float32", "--textbook"])
    assert rc == 0, capsys.readouterr().err
    dm = DistanceMap.load(out)
    W, H, D = expect or resolve_map_size(hf, "match")
    assert dm.shape == (D, H, W) and dm.values.dtype == np.float32
    assert dm.params["safe"] is False and dm.extra["read"] == "trilinear"
    capsys.readouterr()
    assert main(["inspect", str(out)]) == 0
    text = capsys.readouterr().out
    assert _field(text, "size").startswith(f"{W} x {H} x {D} voxels")
    assert _field(text, "storage").startswith("float32")
    assert "read=trilinear" in _field(text, "extra") and "safe=False" in _field(text, "parameters")


@pytest.mark.parametrize("args, needle", [
    (["--method", "donnelly", "--size", "big"], "--size"),
    (["--method", "donnelly", "--size", "4096,4096,4096"], "MAX_BAKE_VOXELS"),
    (["--method", "cone", "--axis", "0,0,1"], "z < 0"),
    (["--method", "cone", "--axis", "1,2"], "--axis"),
    (["--method", "cone", "--bin-angle", "60"], "--bin-angle"),
    (["--method", "donnelly", "--axis", "0,0,-1"], "--axis applies to --method cone only"),
    (["--method", "donnelly", "--directions", "8"], "--directions applies to --method refined only"),
    (["--method", "cone", "--textbook"], "--textbook"),
    (["--method", "refined", "--max-angle", "95"], "--max-angle"),
    (["--method", "euclid"], "--method"),
    (["--method", "donnelly", "--depth", "0"], "--depth"),
    (["--method", "donnelly", "--storage", "float16"], "--storage"),
])
def test_bad_input_one_line_exit_2(tmp_path, capsys, args, needle):
    out = tmp_path / "map.npz"
    assert main(["bake", str(HEIGHT), "-o", str(out), *args]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and needle in err
    assert not out.exists()


def test_inspect_rejects_a_damaged_file(tmp_path, capsys):
    bad = tmp_path / "bad.npz"
    bad.write_bytes(b"PK\x03\x04 truncated")
    assert main(["inspect", str(bad)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and str(bad) in err
    assert main(["inspect", str(tmp_path / "none.npz")]) == 2
    assert "not found" in capsys.readouterr().err
