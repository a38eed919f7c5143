"""``raster tradeoff`` and :mod:`renderer.tradeoff`: the sweep's outputs, its measures on hand-made
data (PSNR, SSIM, hit error, overshoot, the Pareto front) and the command line's bad input."""

import csv
import math

import numpy as np
import pytest

import parallax
from renderer import tradeoff
from renderer.cli import main
from renderer_helpers import SCENES, tiny_bench_scene

BENCH = SCENES / "bench.toml"
TINY = ["--set", "output.width=64", "--set", "output.height=36"]


# -- the sweep end to end --------------------------------------------------------------------------
# the bench view's camera on a 64 x 64 height map with steep walls (fast bakes)
TINY_SCENE = tiny_bench_scene("albedo.png", "height.png", method="layered")


@pytest.fixture(scope="module")
def tiny_scene(tmp_path_factory):
    import imageio.v3 as iio

    d = tmp_path_factory.mktemp("tiny")
    j, i = np.indices((64, 64))
    blocks = ((i // 8 + j // 16) % 2 == 0) & (i % 8 != 0) & (j % 16 != 0)  # bricks with mortar grooves
    height = np.where(blocks, 1.0, 0.2) * (0.9 + 0.1 * np.sin(i / 5.0))
    iio.imwrite(d / "height.png", np.round(height * 255).astype(np.uint8))
    albedo = np.stack([(i * 4) % 256, (j * 4) % 256, ((i ^ j) * 8) % 256], axis=-1).astype(np.uint8)
    iio.imwrite(d / "albedo.png", albedo)
    path = d / "tiny.toml"
    path.write_text(TINY_SCENE)
    return path


@pytest.fixture(scope="module")
def sweep_dir(tiny_scene):
    # One thread: on a busy machine, OpenMP's spinning workers can cost more than a tiny frame.
    out = tiny_scene.parent / "out"  # created by the command
    rc = main(["tradeoff", str(tiny_scene), "-o", str(out), "--quick", "--repeat", "1", "--threads", "1",
               "--map-size", "32x32"])
    assert rc == 0
    return out


def _rows(out):
    with open(out / "tradeoff.csv", newline="") as f:
        reader = csv.DictReader(f)
        return reader.fieldnames, list(reader)


DONNELLY_MODES = ("fixed", "fixed-nofinish", "adaptive", "textbook-fixed", "textbook-adaptive")
REFINED_MODES = ("fixed", "fixed-nofinish", "adaptive", "hemisphere-fixed", "hemisphere-adaptive")


def test_outputs_have_the_columns(sweep_dir):
    header, rows = _rows(sweep_dir)
    assert tuple(header) == tradeoff.COLUMNS
    curves = {(r["method"], r["mode"]) for r in rows}
    assert {mode for m, mode in curves if m == "donnelly"} == set(DONNELLY_MODES)
    assert {mode for m, mode in curves if m == "refined"} == set(REFINED_MODES)
    assert {("layered", "none"), ("layered", "linear"), ("layered", "binary"), ("offset", "limited"),
            ("exact", "")} <= curves
    assert len(rows) == len(tradeoff.sweep_points(parallax.methods(), quick=True))  # every registered method
    for r in rows:
        assert float(r["ms_per_frame"]) > 0
        assert int(r["rays"]) > 0
        assert 0.0 <= float(r["overshoot_rate"]) <= 1.0
        assert float(r["hit_error_p95"]) >= 0.0
    dist = [r for r in rows if r["method"] in ("donnelly", "refined")]
    assert all(float(r["map_mib"]) > 0 and float(r["bake_seconds"]) >= 0 for r in dist)
    assert any(r["pareto"] == "True" for r in rows)
    assert (sweep_dir / "tradeoff.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    md = (sweep_dir / "tradeoff.md").read_text()
    table = [line for line in md.splitlines() if line.startswith("|")]
    assert len(table) == 2 + len(rows)
    assert "ms/frame" in table[0] and "PSNR dB" in table[0] and "SSIM" in table[0]


def _row(rows, method, mode, value):
    (r,) = [r for r in rows if r["method"] == method and r["mode"] == mode and float(r["value"]) == value]
    return {k: (float(v) if k not in ("scene", "method", "mode", "knob", "params", "pareto") else v) for k, v in r.items()}


def test_distance_points_cost_and_memory(sweep_dir, tiny_scene):
    """The counters follow the tracer's contract, the safe maps never overshoot, and the memory is
    that of the maps the frame reads (the tiny scene's 64 x 64 height map: auto maps 64 x 64 x 6)."""
    from parallax.bakers.euclidean import resolve_map_size

    _, rows = _rows(sweep_dir)
    hf = parallax.HeightField.from_image(tiny_scene.parent / "height.png", 0.08)
    W, H, D = resolve_map_size(hf, "auto")
    assert (W, H, D) == (64, 64, 6)  # one-texel voxels, ceil(0.08 * 64) layers
    e_mib = W * H * D / 2**20  # uint8
    block_mib = 32 * 32 * 4 / 2**20  # the finish's block maxima: float32, one per 2 x 2 height cells
    for m, modes in (("donnelly", DONNELLY_MODES), ("refined", REFINED_MODES)):
        for mode in modes:
            for r in (r for r in rows if r["method"] == m and r["mode"] == mode):
                r = _row(rows, m, mode, float(r["value"]))
                it, mf, hfe = r["iterations_mean"], r["map_fetches_mean"], r["height_fetches_mean"]
                assert it > 0
                if not mode.startswith("textbook"):
                    assert r["overshoot_rate"] == 0.0, (m, mode)  # safe maps
                    # one nearest read per map or finish step, and a finish step's block maximum
                    assert mf == pytest.approx(it + hfe)
                if mode in ("fixed-nofinish", "textbook-fixed"):
                    assert hfe == 0.0 and r["iterations_p95"] <= r["value"]  # map steps only
                elif mode.endswith("adaptive"):
                    assert hfe == pytest.approx(it)  # finish steps only: one height fetch each
                else:  # map steps, then at most 32 finish steps
                    assert 0.0 < hfe < it and r["iterations_p95"] <= r["value"] + 32
    d16, r16 = _row(rows, "donnelly", "fixed", 16), _row(rows, "refined", "fixed", 16)
    # The finish makes the difference: 16 map steps alone leave the rays short of the surface.
    assert d16["hit_error_mean"] < 0.5 * _row(rows, "donnelly", "fixed-nofinish", 16)["hit_error_mean"]
    assert d16["map_mib"] == pytest.approx(e_mib + block_mib, rel=1e-9)
    # refined, omega auto: the Euclidean map and the bins the frame's rays fall in, each E's size.
    bins = (r16["map_mib"] - block_mib) / e_mib - 1
    assert bins >= 1 and bins == pytest.approx(round(bins), abs=1e-9)
    assert _row(rows, "refined", "adaptive", 0.25)["map_mib"] == pytest.approx(r16["map_mib"])
    # the paper's map: E and one refined map of the same size
    assert _row(rows, "refined", "hemisphere-fixed", 16)["map_mib"] == pytest.approx(2 * e_mib + block_mib, rel=1e-9)
    # the textbook map: --map-size 32x32 by 16 layers, uint8
    assert _row(rows, "donnelly", "textbook-fixed", 16)["map_mib"] == pytest.approx(32 * 32 * 16 / 2**20 + block_mib, rel=1e-9)
    # Donnelly's textbook map steps through walls that the safe one stops at
    assert _row(rows, "donnelly", "textbook-fixed", 16)["overshoot_rate"] > 0.0


def test_exact_against_itself_is_exact(sweep_dir):
    _, rows = _rows(sweep_dir)
    (ex,) = [r for r in rows if r["method"] == "exact"]
    assert float(ex["hit_error_mean"]) == 0.0 and float(ex["hit_error_p95"]) == 0.0
    assert float(ex["overshoot_rate"]) == 0.0
    assert math.isinf(float(ex["psnr_db"])) and float(ex["ssim"]) == 1.0
    assert ex["pareto"] == "True"  # error 0: nothing beats it on error


def test_csv_round_trip(sweep_dir):
    rows = tradeoff.read_csv(sweep_dir / "tradeoff.csv")
    assert tradeoff.csv_text(rows) == (sweep_dir / "tradeoff.csv").read_text()


# -- the measures on hand-made data ----------------------------------------------------------------
def test_psnr_closed_form():
    a = np.full((16, 16, 3), 0.5)
    assert math.isinf(tradeoff.psnr(a, a))
    noise = np.where((np.indices((16, 16)).sum(0) % 2 == 0)[..., None], 0.1, -0.1)  # |e| = 0.1 everywhere
    assert tradeoff.psnr(a + noise, a) == pytest.approx(20.0, abs=1e-9)  # 10 log10(1 / 0.01)
    rng = np.random.default_rng(1)
    e = rng.normal(0.0, 0.05, size=(64, 64))
    assert tradeoff.psnr(e, np.zeros_like(e)) == pytest.approx(10 * math.log10(1 / np.mean(e ** 2)))


def test_ssim_closed_forms():
    rng = np.random.default_rng(2)
    x = rng.random((40, 40, 3))
    assert tradeoff.ssim(x, x) == 1.0
    # Two constant images: sigma = 0, so SSIM = (2ab + C1) / (a^2 + b^2 + C1) everywhere.
    a, b, c1 = 0.5, 0.6, 0.01 ** 2
    assert tradeoff.ssim(np.full((30, 30), a), np.full((30, 30), b)) == pytest.approx((2 * a * b + c1) / (a * a + b * b + c1))
    # Equal means, y = mean - (x - mean): covariance = -variance, so the structure term is negative.
    g = 0.5 + 0.2 * np.where(np.indices((30, 30)).sum(0) % 2 == 0, 1.0, -1.0)
    assert tradeoff.ssim(g, 1.0 - g) < 0.0
    # RGB goes through Rec. 709 luminance.
    rgb = rng.random((20, 20, 3))
    assert tradeoff.ssim(rgb, rgb * 0.9) == pytest.approx(tradeoff.ssim(tradeoff.luminance(rgb), tradeoff.luminance(rgb) * 0.9))


def test_pareto_front_by_hand():
    #        0    1    2    3    4    5    6
    cost = [1.0, 2.0, 3.0, 2.5, 5.0, 1.0, 3.0]
    err = [9.0, 5.0, 5.0, 6.0, 0.0, 9.0, 1.0]
    # 1 beats 2 (same error, cheaper) and 3; 5 duplicates 0 (first kept); 6 and 4 improve error.
    assert tradeoff.pareto_front(cost, err) == {0, 1, 6, 4}
    assert tradeoff.pareto_front([1.0], [1.0]) == {0}
    assert tradeoff.pareto_front([], []) == set()


def test_hit_error_and_overshoot_units():
    from parallax import TraceResult

    def tr(uv, w, t, hit=True):
        n = len(w)
        z = np.zeros(n, dtype=np.int32)
        return TraceResult(np.array(uv, float), np.array(w, float), np.array(t, float), np.full(n, hit), z, z, z)

    ts, depth = 256.0, 0.08
    ref = tr([[0.5, 0.5]] * 3, [0.5] * 3, [0.1] * 3)
    res = tr([[0.5 + 3 / ts, 0.5 + 4 / ts], [0.5, 0.5], [0.5, 0.5]], [0.5, 0.5 + 2 / (depth * ts), 0.5],
             [0.1, 0.1 + 0.4 / ts, 0.1 + 0.6 / ts])
    err, over = tradeoff.hit_errors(res, ref, ts, depth)
    np.testing.assert_allclose(err, [5.0, 2.0, 0.0], atol=1e-9)  # 3-4-5 in uv; 2 texels of height
    assert over.tolist() == [False, False, True]  # 0.4 texel beyond is not overshoot, 0.6 is
    _, over = tradeoff.hit_errors(res, tr([[0.5, 0.5]] * 3, [0.5] * 3, [0.1] * 3, hit=False), ts, depth)
    assert not over.any()  # no reference hit, no overshoot


def test_knob_ranges():
    pts = tradeoff.sweep_points(["layered", "donnelly", "refined", "exact"])
    for refine in ("none", "linear", "binary"):
        layers = [p.value for p in pts if p.method == "layered" and p.mode == refine]
        assert min(layers) == 4 and max(layers) == 256
    for m in ("donnelly", "refined"):
        mine = [p for p in pts if p.method == m]
        fixed = [p for p in mine if p.mode == "fixed"]
        assert [p.value for p in fixed] == [1, 2, 4, 8, 16, 32, 64]
        assert all(p.params == {"iterations": p.value, "stop": "fixed"} for p in fixed)  # auto map, default finish
        nofinish = [p for p in mine if p.mode == "fixed-nofinish"]
        assert [p.value for p in nofinish] == [16, 64]
        assert all(p.params == {"iterations": p.value, "stop": "fixed", "finish": 0} for p in nofinish)
        adaptive = [p for p in mine if p.mode == "adaptive"]
        assert [p.value for p in adaptive] == [4.0, 2.0, 1.0, 0.5, 0.25, 0.1]
        assert all(p.params == {"iterations": 256, "stop": "adaptive", "tolerance": p.value} for p in adaptive)
        assert not any(p.mode.startswith("slices") for p in mine)
        for p in mine:  # every point is a valid method; only the textbook maps set a size
            method = parallax.get(m, **p.params)
            assert ("map_size" in p.params) == p.mode.startswith("textbook")
            assert method.params.safe == (not p.mode.startswith("textbook"))
    donnelly = [p for p in pts if p.method == "donnelly"]
    textbook = [p for p in donnelly if p.mode.startswith("textbook")]
    assert {p.mode for p in textbook} == {"textbook-fixed", "textbook-adaptive"}
    assert all(p.params["map_size"] == [256, 256, 16] and p.params["safe"] is False for p in textbook)
    assert all(p.params["finish"] == 0 for p in textbook if p.mode == "textbook-fixed")
    assert [p.value for p in textbook if p.mode == "textbook-fixed"] == [4, 16, 64]
    assert [p.value for p in textbook if p.mode == "textbook-adaptive"] == [1.0, 0.25]
    refined = [p for p in pts if p.method == "refined"]
    assert not any(p.mode.startswith("textbook") for p in refined)
    hemi = {p.mode: p for p in refined if p.mode.startswith("hemisphere")}
    assert hemi["hemisphere-fixed"].params == {"omega": "hemisphere", "iterations": 16, "stop": "fixed"}
    assert hemi["hemisphere-adaptive"].params == {"omega": "hemisphere", "iterations": 256, "stop": "adaptive",
                                                  "tolerance": 0.25}
    assert all(parallax.get("refined", **p.params).params.omega == ("hemisphere" if p.mode in hemi else "auto")
               for p in refined)
    # the textbook maps' layers per map_xy
    small = tradeoff.sweep_points(["donnelly"], map_xy=(32, 48))
    assert {tuple(p.params["map_size"]) for p in small if "map_size" in p.params} == {(32, 48, 16)}
    # quick: at most two points per curve, every curve kept
    quick = tradeoff.sweep_points(["donnelly", "refined"], quick=True)
    per_curve = {}
    for p in quick:
        per_curve[p.label] = per_curve.get(p.label, 0) + 1
    assert set(per_curve) == {p.label for p in pts if p.method in ("donnelly", "refined")}
    assert max(per_curve.values()) == 2
    # The default layered point (max 32, min 8) is on the curve: the bench view's setting.
    assert any(p.params == {"max_layers": 32, "min_layers": 8, "refine": "linear"} for p in pts)


# -- bad input -------------------------------------------------------------------------------------
@pytest.mark.parametrize("argv, needle", [
    (["tradeoff", str(BENCH), "-o", "OUT", "--methods", "donelly"], "unknown parallax method 'donelly'"),
    (["tradeoff", "no/such/scene.toml", "-o", "OUT"], "scene file not found"),
    (["tradeoff", str(BENCH), "-o", "OUT", "--repeat", "0"], "--repeat"),
    (["tradeoff", str(BENCH), "-o", "OUT", "--map-size", "big"], "--map-size"),
    (["tradeoff", str(BENCH), "-o", "OUT", "--set", "output.width=-3"], "output.width"),
    (["tradeoff", str(BENCH)], "-o"),
])
def test_bad_input_one_line_exit_2(argv, needle, tmp_path, capsys):
    argv = [str(tmp_path / "out") if a == "OUT" else a for a in argv]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and needle in err
    assert not (tmp_path / "out").exists()  # nothing written on bad input


def test_output_is_a_file(tmp_path, capsys):
    f = tmp_path / "file"
    f.write_text("x")
    assert main(["tradeoff", str(BENCH), "-o", str(f), "--quick", *TINY]) == 2
    assert "not a directory" in capsys.readouterr().err


def test_measurement_order_is_round_robin():
    pts = tradeoff.sweep_points(["layered", "donnelly", "refined", "exact"], quick=True)
    order = tradeoff.measurement_order(pts)
    assert sorted(order) == list(range(len(pts)))
    first = [pts[i].method for i in order[:4]]
    assert sorted(first) == ["donnelly", "exact", "layered", "refined"]


def test_report_markdown_from_the_csv(sweep_dir):
    from renderer import tradeoff_report

    rows = tradeoff.read_csv(sweep_dir / "tradeoff.csv")
    meta = {"date": "today", "commit": "abc", "machine": "m", "load_before": "0", "load_after": "0", "seconds": 60.0}
    md = tradeoff_report.build_markdown([("tiny.toml", rows, "info")], meta)
    assert "## `tiny.toml`" in md and "Refined vs Donnelly at equal accuracy" in md
    assert "| fixed 16 steps |" in md and "| fixed-nofinish 16 steps |" in md and "| adaptive 0.25 |" in md
    assert "| fixed 16 steps, refined: the paper's map |" in md
    assert "| adaptive 0.25, refined: the paper's map |" in md
    # the tables' cells are the rows' figures: donnelly and refined at 16 fixed steps
    d = next(r for r in rows if r["method"] == "donnelly" and r["mode"] == "fixed" and r["value"] == 16)
    r = next(r for r in rows if r["method"] == "refined" and r["mode"] == "fixed" and r["value"] == 16)
    (line,) = [ln for ln in md.splitlines() if ln.startswith("| fixed 16 steps |")]
    cells = [c.strip() for c in line.strip("|").split("|")]
    assert cells[1] == f"{d['hit_error_mean']:.3f}" and cells[2] == f"{r['hit_error_mean']:.3f}"
    assert cells[-1] == f"{d['map_mib']:.1f} / {r['map_mib']:.1f}"
    # the safe curves: the equal-accuracy table picks among them, never the textbook map
    assert set(tradeoff_report.SAFE_MODES) == {m for m in DONNELLY_MODES + REFINED_MODES if not m.startswith("textbook")}
