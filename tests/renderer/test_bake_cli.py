"""``raster bake`` and ``raster inspect`` through the parallax.bakers API (tiny maps, fast)."""

import pytest

from renderer.cli import main

from renderer_helpers import SCENES

HEIGHT = SCENES / "textures" / "terrain_raylib" / "heightmap.png"


@pytest.mark.parametrize("method", ["donnelly", "refined"])
def test01_bake_then_inspect(tmp_path, capsys, method):
    out = tmp_path / "map.npz"
    rc = main(["bake", str(HEIGHT), "--method", method, "-o", str(out), "--size", "16,16,4", "--directions", "4",
               "--depth", "0.1"])
    assert rc == 0, capsys.readouterr().err
    capsys.readouterr()
    assert main(["inspect", str(out)]) == 0
    text = capsys.readouterr().out
    for word in ("16 x 16 x 4", "parameters", "distances", "bake time", "euclidean" if method == "donnelly" else "refined"):
        assert word in text


def test02_inspect_rejects_a_damaged_file(tmp_path, capsys):
    bad = tmp_path / "bad.npz"
    bad.write_bytes(b"PK\x03\x04 truncated")
    assert main(["inspect", str(bad)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and str(bad) in err
    assert main(["inspect", str(tmp_path / "none.npz")]) == 2
    assert "not found" in capsys.readouterr().err
