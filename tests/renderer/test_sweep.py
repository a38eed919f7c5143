"""``raster sweep`` and :mod:`renderer.sweep`: a small sweep serially and on a two-worker
``LocalCluster`` (identical accuracy), a sweep killed with SIGKILL and resumed without measuring its
journaled points again, the combined report's figures, the cache-sharing refusal and bad input."""

import csv
import dataclasses
import json
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from renderer import sweep, tradeoff
from renderer.cli import main
from renderer_helpers import ROOT, tiny_bench_scene

#: 2 maps x 3 methods (offset: its two forms; layered: POM at 8 and 32 layers; donnelly: 4 and 16
#: map steps + finish) and exact: 7 points a map, on a 64 x 36 frame, one timed render each.
METHODS = ["--methods", "offset,layered,donnelly", "--knob", "layered/linear.max_layers=8,32",
           "--knob", "donnelly/fixed.iterations=4,16"]
CHEAP = ["--set", "output.width=64", "--set", "output.height=36", "--repeat", "1", "--threads", "1"]
POINTS_PER_MAP = 7
#: Every column that does not depend on the clock or the machine's load.
ACCURACY = ("scene", "method", "mode", "knob", "value", "params", "repeat", "threads", "rays",
            "iterations_mean", "iterations_p95", "fetches_mean", "fetches_p95", "height_fetches_mean",
            "map_fetches_mean", "hit_error_mean", "hit_error_p95", "uv_error_mean", "overshoot_rate", "miss_rate",
            "psnr_db", "ssim", "map_mib")


@pytest.fixture(scope="module")
def maps(tmp_path_factory):
    """Two 64 x 64 height maps: bricks with mortar grooves (8-bit) and smooth waves (16-bit)."""
    import imageio.v3 as iio

    d = tmp_path_factory.mktemp("maps")
    j, i = np.indices((64, 64))
    blocks = ((i // 8 + j // 16) % 2 == 0) & (i % 8 != 0) & (j % 16 != 0)
    iio.imwrite(d / "bricks.png", np.round(np.where(blocks, 1.0, 0.2) * 255).astype(np.uint8))
    waves = 0.5 + 0.5 * np.sin(i / 4.0) * np.cos(j / 6.0)
    iio.imwrite(d / "waves.png", np.round(waves * 65535).astype(np.uint16))
    return [d / "bricks.png", d / "waves.png"]


def _argv(maps, out, *extra):
    return ["sweep", *map(str, maps), "-o", str(out), *METHODS, *CHEAP, *extra]


def _rows(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


@pytest.fixture(scope="module")
def serial_dir(maps):
    out = maps[0].parent / "serial"
    assert main(_argv(maps, out)) == 0
    return out


def test_serial_sweep_outputs(serial_dir):
    for stem in ("bricks", "waves"):
        rows = _rows(serial_dir / f"{stem}.csv")
        assert tuple(rows[0]) == tradeoff.COLUMNS
        assert [(r["method"], r["mode"], r["value"]) for r in rows] == [
            ("offset", "limited", "1"), ("offset", "classic", "0"), ("layered", "linear", "8"),
            ("layered", "linear", "32"), ("donnelly", "fixed", "4"), ("donnelly", "fixed", "16"), ("exact", "", "0")]
        assert {r["scene"] for r in rows} == {f"{stem}.png"}
        assert all(int(r["rays"]) > 0 and float(r["ms_per_frame"]) > 0 for r in rows)
        by = {(r["method"], r["value"]): float(r["hit_error_mean"]) for r in rows}
        assert by[("exact", "0")] == 0.0
        assert by[("layered", "32")] < by[("layered", "8")]  # more layers, closer to exact
        assert (serial_dir / f"{stem}.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
        assert (serial_dir / f"{stem}.md").read_text().count("\n|") >= POINTS_PER_MAP + 1
    assert len(list((serial_dir / "journal").glob("*.json"))) == 2 * POINTS_PER_MAP


def test_combined_report_aggregates_over_the_maps(serial_dir):
    """sweep.csv's medians, spreads and front counts are those of the two maps' own rows."""
    per_map = [_rows(serial_dir / f"{stem}.csv") for stem in ("bricks", "waves")]
    agg = _rows(serial_dir / "sweep.csv")
    assert tuple(agg[0]) == sweep.AGGREGATE_COLUMNS
    assert len(agg) == POINTS_PER_MAP and {r["view"] for r in agg} == {"60 degrees from the normal"}
    for a in agg:
        mine = [next(r for r in rows if (r["method"], r["mode"], r["value"]) == (a["method"], a["mode"], a["value"]))
                for rows in per_map]
        err = [float(r["hit_error_mean"]) for r in mine]
        ms = [float(r["ms_per_frame"]) for r in mine]
        assert int(a["maps"]) == 2
        assert float(a["error_median"]) == pytest.approx((err[0] + err[1]) / 2, rel=1e-12)
        assert (float(a["error_min"]), float(a["error_max"])) == (min(err), max(err))
        assert (float(a["ms_min"]), float(a["ms_max"])) == (min(ms), max(ms))
        # on the method's own front in each map: recomputed from that map's rows of the method
        count = 0
        for rows, r in zip(per_map, mine):
            same = [x for x in rows if x["method"] == a["method"]]
            front = tradeoff.pareto_front([float(x["ms_per_frame"]) for x in same],
                                          [float(x["hit_error_mean"]) for x in same])
            count += same.index(r) in front
        assert int(a["front_maps"]) == count
    (ex,) = [a for a in agg if a["method"] == "exact"]
    assert ex["front_maps"] == "2" and ex["method_front"] == "True" and ex["overall_front"] == "True"
    md = (serial_dir / "sweep.md").read_text()
    assert "## View: 60 degrees from the normal (2 maps)" in md and "serial, in one process" in md
    front_lines = [ln for ln in md.splitlines() if ln.startswith("| ") and " of 2 |" in ln]
    assert len(front_lines) == sum(a["method_front"] == "True" for a in agg)
    assert (serial_dir / "sweep.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


@pytest.mark.slow
def test_local_cluster_gives_the_serial_accuracy(maps, serial_dir):
    out = maps[0].parent / "cluster"
    assert main(_argv(maps, out, "--workers", "2")) == 0
    for stem in ("bricks", "waves"):
        serial, cluster = _rows(serial_dir / f"{stem}.csv"), _rows(out / f"{stem}.csv")
        assert len(cluster) == POINTS_PER_MAP
        for s, c in zip(serial, cluster):
            assert {k: s[k] for k in ACCURACY} == {k: c[k] for k in ACCURACY}  # the same text, bit for bit
    records = [json.loads(p.read_text()) for p in (out / "journal").glob("*.json")]
    assert len(records) == 2 * POINTS_PER_MAP
    here = f":{os.getpid()}"
    assert not any(r["worker"].endswith(here) for r in records)  # measured on the workers, not here
    assert {r["threads"] for r in records} == {1}
    assert "2 dask workers (a local cluster)" in (out / "sweep.md").read_text()


#: A real ``raster sweep`` process whose points each take at least 0.3 s (so that it can be killed
#: midway), otherwise the command line as is.
SLOW_CHILD = """
import sys, time
from renderer import sweep
from renderer.cli import main
task = sweep.point_task
def slow(*args, **kwargs):
    record = task(*args, **kwargs)
    time.sleep(0.3)
    return record
sweep.point_task = slow
sys.exit(main(sys.argv[1:]))
"""


@pytest.mark.slow
def test_killed_sweep_resumes_without_measuring_its_points_again(maps, tmp_path, monkeypatch):
    out = tmp_path / "out"
    child = subprocess.Popen([sys.executable, "-c", SLOW_CHILD, *_argv(maps, out)], cwd=ROOT,
                             stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    journal = out / "journal"
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and len(list(journal.glob("*.json"))) < 3 and child.poll() is None:
        time.sleep(0.02)
    child.send_signal(signal.SIGKILL)
    child.wait()
    assert child.returncode == -signal.SIGKILL, child.stderr.read().decode()
    child.stderr.close()
    before = {p.name: json.loads(p.read_text()) for p in journal.glob("*.json")}  # every entry whole
    assert 3 <= len(before) < 2 * POINTS_PER_MAP
    assert not (out / "sweep.csv").exists()  # killed: no report yet

    calls, prepares = [], []
    task, prepare = sweep.point_task, sweep.prepare_task
    monkeypatch.setattr(sweep, "point_task", lambda *a, **k: calls.append(a[1]) or task(*a, **k))
    monkeypatch.setattr(sweep, "prepare_task", lambda *a, **k: prepares.append(a[0].name) or prepare(*a, **k))
    assert main(_argv(maps, out)) == 0
    assert len(calls) == 2 * POINTS_PER_MAP - len(before)  # only the points the journal did not hold
    journaled = [r["case"] for r in before.values()]
    unfinished = {c for c in ("bricks", "waves") if journaled.count(c) < POINTS_PER_MAP}
    assert sorted(prepares) == sorted(unfinished)  # one reference and bake task per case with points left
    rows = {(r["scene"], r["method"], r["mode"], r["value"]): r for stem in ("bricks", "waves")
            for r in _rows(out / f"{stem}.csv")}
    assert len(rows) == 2 * POINTS_PER_MAP
    for record in before.values():  # the journaled rows are in the outputs as they were measured then
        r = record["row"]
        got = rows[(r["scene"], r["method"], r["mode"], str(r["value"]))]
        assert float(got["ms_per_frame"]) == r["ms_per_frame"] and float(got["load_avg"]) == r["load_avg"]
    assert "taken from the journal" in (out / "sweep.md").read_text()
    # A third run measures nothing; --fresh measures everything again.
    calls.clear()
    assert main(_argv(maps, out)) == 0 and calls == []
    assert main(_argv(maps, out, "--fresh")) == 0 and len(calls) == 2 * POINTS_PER_MAP


def test_a_changed_map_is_measured_again(maps, tmp_path, monkeypatch):
    """The journal's key covers the map's bytes: the same file name with other heights is new."""
    import imageio.v3 as iio

    m = tmp_path / "m.png"
    iio.imwrite(m, np.full((16, 16), 128, dtype=np.uint8))
    argv = ["sweep", str(m), "-o", str(tmp_path / "out"), "--methods", "offset", *CHEAP]
    assert main(argv) == 0
    calls = []
    task = sweep.point_task
    monkeypatch.setattr(sweep, "point_task", lambda *a, **k: calls.append(a[1]) or task(*a, **k))
    assert main(argv) == 0 and calls == []
    iio.imwrite(m, np.tile(np.array([[0, 255]], dtype=np.uint8), (16, 8)))
    assert main(argv) == 0 and len(calls) == 3  # offset's two forms and exact


def test_view_angles_are_cases_of_their_own(maps, tmp_path):
    out = tmp_path / "out"
    assert main(["sweep", str(maps[0]), "-o", str(out), "--methods", "offset", "--angles", "30,75", *CHEAP]) == 0
    assert sorted(p.name for p in out.glob("*.csv")) == ["bricks@30.csv", "bricks@75.csv", "sweep.csv"]
    err = {a: float(next(r for r in _rows(out / f"bricks@{a}.csv") if r["mode"] == "classic")["hit_error_mean"])
           for a in (30, 75)}
    assert err[75] > err[30]  # the classic offset is worse at grazing angles
    assert {r["view"] for r in _rows(out / "sweep.csv")} == {"30 degrees from the normal", "75 degrees from the normal"}
    eye = sweep.map_case(maps[0], 75.0).scene().camera.eye
    assert np.degrees(np.arccos(eye[2] / np.linalg.norm(eye))) == pytest.approx(75.0)


def test_knob_filters_pick_declared_points():
    pts = sweep.plan_points(["layered", "offset"], [sweep.parse_knob("layered.max_layers=8,32")])
    assert sorted((p.mode, p.value) for p in pts if p.method == "layered") == sorted(
        (m, v) for m in ("none", "linear", "binary") for v in (8, 32))
    assert [p.mode for p in pts if p.method == "offset"] == ["limited", "classic"]  # no knob: its declared sweep
    assert pts[-1].method == "exact"


def test_point_task_refuses_a_map_missing_from_its_cache(maps, tmp_path, monkeypatch):
    """A worker that does not see the prepare task's cache folder stops, naming the map, instead of
    baking it a second time."""
    case = sweep.map_case(maps[0], overrides=(("output.width", "32"), ("output.height", "18")), repeat=1)
    points = sweep.plan_points(["donnelly"], [sweep.parse_knob("donnelly/fixed.iterations=4")])
    keys = [sweep.point_key(case, p, 1) for p in points]
    prepared = sweep.prepare_task(case, points, keys, 1)
    assert len(prepared.maps[keys[0]]) == 1  # donnelly reads its Euclidean map
    record = sweep.point_task(case, points[0], keys[0], prepared, 1)
    assert record["row"]["map_mib"] > 0
    monkeypatch.setenv("RASTER_CACHE_DIR", str(tmp_path / "elsewhere"))
    with pytest.raises(sweep.SweepError, match="the workers must share one cache folder"):
        sweep.point_task(case, points[0], keys[0], prepared, 1)


@pytest.mark.parametrize("argv, needle", [
    (["sweep", "MAPS/none.png", "-o", "OUT"], "none.png: height map or scene file not found"),
    (["sweep", "MAPS/junk.png", "-o", "OUT"], "junk.png: height image: not an image file"),
    (["sweep", "MAPS", "-o", "OUT"], "junk.png: height image: not an image file"),  # a folder holding it
    (["sweep", "MAPS/empty", "-o", "OUT"], "empty: no height images"),
    (["sweep", "MAP", "-o", "OUT", "--methods", "ofset"], "unknown parallax method 'ofset'"),
    (["sweep", "MAP", "-o", "OUT", "--knob", "layered.max_layers=7"], "7 is not a value layered sweeps"),
    (["sweep", "MAP", "-o", "OUT", "--knob", "layered.max_layers=eight"], "'eight' is not a number"),
    (["sweep", "MAP", "-o", "OUT", "--knob", "layered.layers=8"], "no knob 'layers' (did you mean 'max_layers'?)"),
    (["sweep", "MAP", "-o", "OUT", "--knob", "layered/lin.max_layers=8"], "no curve 'lin'"),
    (["sweep", "MAP", "-o", "OUT", "--methods", "offset", "--knob", "layered.max_layers=8"], "not among the swept"),
    (["sweep", "MAP", "-o", "OUT", "--workers", "0"], "--workers: '0' must be positive"),
    (["sweep", "MAP", "-o", "OUT", "--workers", "many"], "--workers: 'many' is not an integer"),
    (["sweep", "MAP", "-o", "OUT", "--workers", "100000"], "more than 4 per core"),
    (["sweep", "MAP", "-o", "OUT", "--workers", "2", "--scheduler", "tcp://127.0.0.1:1"], "give one"),
    (["sweep", "MAP", "-o", "OUT", "--scheduler", "tcp://127.0.0.1:1"], "--scheduler tcp://127.0.0.1:1: cannot connect"),
    (["sweep", "MAP", "-o", "OUT", "--scheduler", "no-such-protocol://x"], "cannot connect"),
    (["sweep", "MAP", "-o", "OUT", "--angles", "90"], "--angles"),
    (["sweep", "MAP", "-o", "OUT", "--set", "materials.map.depth=deep"], "materials.map.depth"),
    (["sweep", "MAP", "MAP", "-o", "OUT"], "rename one of them"),
    (["sweep", "-o", "OUT"], "no input"),
])
def test_bad_input_one_line_exit_2(argv, needle, maps, tmp_path, capsys, monkeypatch):
    monkeypatch.setattr(sweep, "CONNECT_TIMEOUT", 1)
    folder = tmp_path / "maps"
    (folder / "empty").mkdir(parents=True)
    (folder / "good.png").write_bytes(maps[0].read_bytes())
    (folder / "junk.png").write_text("not an image")
    subs = {"OUT": str(tmp_path / "out"), "MAP": str(maps[0]), "MAPS": str(folder)}
    argv = [subs.get(a, a.replace("MAPS", str(folder))) for a in argv]
    t0 = time.monotonic()
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and needle in err, err
    assert time.monotonic() - t0 < 20  # no hang
    assert not (tmp_path / "out").exists()  # nothing written on bad input


def _in_process_cluster(**kwargs):
    """A one-worker in-process dask cluster, its start tried twice: distributed gives its IO-loop
    thread 10 s to start and fails with a bare AssertionError when a loaded machine misses that
    (once in CI on 2026-12-16, nothing of ours running yet); the half-started cluster is collected
    at once, quietly, so that its "unclosed cluster" warning cannot fail a later test."""
    import gc
    import warnings

    from distributed import LocalCluster

    for attempt in (1, 2):
        try:
            return LocalCluster(n_workers=1, threads_per_worker=1, processes=False, dashboard_address=None, **kwargs)
        except AssertionError:
            if attempt == 2:
                raise
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", ResourceWarning)
            gc.collect()


@pytest.mark.slow
def test_an_existing_cluster_by_its_address(maps, serial_dir, tmp_path, capsys):
    """--scheduler: refused when no worker has the sweep resource; run, with the serial accuracy,
    on one that has it."""
    with _in_process_cluster() as cluster:
        assert main(_argv(maps, tmp_path / "refused", "--scheduler", cluster.scheduler_address)) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--resources sweep=1" in err
    assert not (tmp_path / "refused").exists()
    with _in_process_cluster(resources={"sweep": 1}) as cluster:
        address = cluster.scheduler_address
        assert main(_argv(maps, tmp_path / "out", "--scheduler", address)) == 0
    for stem in ("bricks", "waves"):
        serial, remote = _rows(serial_dir / f"{stem}.csv"), _rows(tmp_path / "out" / f"{stem}.csv")
        assert [{k: r[k] for k in ACCURACY} for r in serial] == [{k: r[k] for k in ACCURACY} for r in remote]
    assert f"the cluster at {address}" in (tmp_path / "out" / "sweep.md").read_text()


TINY_SCENE = tiny_bench_scene("bricks.png", "bricks.png")


@pytest.mark.slow
def test_the_report_sweeps_through_the_sweep(maps, tmp_path, monkeypatch):
    """``python -m renderer.tradeoff_report`` on a stand-in repository whose one report scene is tiny:
    every registered method's full sweep, the scene's files and the report, as before."""
    from renderer import tradeoff_report

    (tmp_path / "scenes").mkdir()
    (tmp_path / "scenes" / "bricks.png").write_bytes(maps[0].read_bytes())
    (tmp_path / "scenes" / "tiny.toml").write_text(TINY_SCENE)
    monkeypatch.setattr(tradeoff_report, "ROOT", tmp_path)
    monkeypatch.setattr(tradeoff_report, "REPORT_SCENES", (("scenes/tiny.toml", (("output.width", "48"),), 1),))
    assert tradeoff_report.main(["--threads", "1"]) == 0
    rows = tradeoff.read_csv(tmp_path / "docs" / "tradeoff" / "tiny.csv")
    points = tradeoff.sweep_points(tradeoff.method_names())
    assert [(r["method"], r["mode"], float(r["value"])) for r in rows] == [
        (p.method, p.mode, float(p.value)) for p in points]
    assert {r["scene"] for r in rows} == {"tiny.toml"} and sum(r["pareto"] for r in rows) >= 2
    info = (tmp_path / "docs" / "tradeoff" / "tiny.info").read_text()
    assert info.startswith("`raster tradeoff scenes/tiny.toml -o DIR --repeat 1 --set output.width=48`: 48×36,")
    assert "## `tiny.toml`" in (tmp_path / "docs" / "tradeoff.md").read_text()
    assert not (tmp_path / "docs" / "tradeoff" / "journal").exists()  # the report keeps no journal


def test_journal_ignores_what_is_not_its_entry(tmp_path):
    journal = sweep.Journal(tmp_path)
    good = {"key": "ab" * 32, "case": "c", "row": {"ms_per_frame": 1.0}, "frame": [4, 4], "rays": 16, "worker": "w",
            "seconds": 0.1, "prepare_id": "p", "prepare_seconds": 0.2}
    journal.write(good)
    (tmp_path / "journal" / "truncated.json").write_text('{"key": "cd')
    (tmp_path / "journal" / "number.json").write_text('{"key": 5}')
    wrong_name = dict(good, key="ef" * 32)
    (tmp_path / "journal" / "renamed.json").write_text(json.dumps(wrong_name))
    partial = {k: v for k, v in dict(good, key="01" * 32).items() if k != "row"}
    (tmp_path / "journal" / f"{partial['key'][:40]}.json").write_text(json.dumps(partial))
    assert journal.load() == {good["key"]: good}


def _unaligned(a):
    """A read-only copy of ``a`` at an odd address, as an array received over the network may be."""
    raw = np.frombuffer(b"\0" + a.tobytes(), dtype=np.uint8)[1:]
    out = raw.view(a.dtype).reshape(a.shape)
    assert (a.itemsize == 1 or not out.flags.aligned) and not out.flags.writeable
    return out


def test_a_worker_takes_the_reference_as_received(maps):
    """A point task on a process that did not prepare the case (its memo empty) measures from the
    prepare task's arrays even when they arrive unaligned and read-only, with the same row."""
    case = sweep.map_case(maps[1], overrides=(("output.width", "32"), ("output.height", "18")), repeat=1)
    points = sweep.plan_points(["donnelly"], [sweep.parse_knob("donnelly/fixed.iterations=4")])
    keys = [sweep.point_key(case, p, 1) for p in points]
    prepared = sweep.prepare_task(case, points, keys, 1)
    here = sweep.point_task(case, points[0], keys[0], prepared, 1)["row"]
    sweep._MEMO.clear()  # as on another worker
    received = dataclasses.replace(
        prepared, exact_srgb8=_unaligned(prepared.exact_srgb8),
        rays=[dataclasses.replace(r, uv0=_unaligned(r.uv0), view=_unaligned(r.view)) for r in prepared.rays],
        references=[dataclasses.replace(t, uv=_unaligned(t.uv), t=_unaligned(t.t)) for t in prepared.references])
    there = sweep.point_task(case, points[0], keys[0], received, 1)["row"]
    assert {k: there[k] for k in ACCURACY} == {k: here[k] for k in ACCURACY}
