"""Counters: declared names, per-pixel scatter-adds, statistics over covered pixels, JSON, heat maps."""

import json

import numpy as np
import pytest

from raster import Counters, declare_counter

TEST_COUNTER = declare_counter("test/bumps", "bumps made by this test module", __name__)


def test_add_at_sums_repeated_pixels_and_scalars():
    c = Counters(4, 3)
    c.add_at(TEST_COUNTER, np.array([0, 5, 5, 11]), np.array([1, 2, 3, 4], dtype=np.int32))
    c.add_at(TEST_COUNTER, np.array([5]), 10)
    expected = np.zeros(12, dtype=np.int64)
    expected[[0, 5, 11]] = [1, 15, 4]
    assert np.array_equal(c[TEST_COUNTER].reshape(-1), expected)


def test_add_at_rejects_pixels_outside_the_frame():
    c = Counters(4, 3)
    with pytest.raises(IndexError, match="12"):
        c.add_at(TEST_COUNTER, np.array([1, 12]), np.array([1, 1]))


def test_undeclared_names_and_bad_names_are_errors():
    c = Counters(2, 2)
    with pytest.raises(KeyError, match="never declared"):
        c.array("test/undeclared")
    with pytest.raises(ValueError, match="area/what"):
        declare_counter("NoSlash", "bad")
    with pytest.raises(ValueError, match="already declared"):
        declare_counter(TEST_COUNTER, "again", "another.module")
    with pytest.raises(KeyError, match="not bumped"):
        c[TEST_COUNTER]


def test_stats_are_over_covered_pixels(tmp_path):
    c = Counters(3, 2)
    c.covered = np.array([[True, True, False], [True, False, False]])
    c.add_at(TEST_COUNTER, np.array([0, 1, 3]), np.array([2, 4, 6]))
    s = c.stats(TEST_COUNTER)
    assert s["total"] == 12 and s["pixels"] == 3 and s["mean"] == 4.0 and s["max"] == 6
    assert s["p50"] == 4.0 and s["p95"] == pytest.approx(5.8)
    c.to_json(tmp_path / "c.json")
    report = json.loads((tmp_path / "c.json").read_text())
    assert report["counters"][TEST_COUNTER]["total"] == 12
    c.heatmap(TEST_COUNTER, tmp_path / "h.png")
    assert (tmp_path / "h.png").stat().st_size > 1000


def test_atomic_writes_get_ordinary_permissions(tmp_path):
    import os

    from raster.io import atomic_write_text

    umask = os.umask(0o022)
    try:
        atomic_write_text(tmp_path / "out.txt", "hello\n")
    finally:
        os.umask(umask)
    assert (tmp_path / "out.txt").read_text() == "hello\n"
    assert (tmp_path / "out.txt").stat().st_mode & 0o777 == 0o644
    assert [p.name for p in tmp_path.iterdir()] == ["out.txt"]  # no temporary file left behind


@pytest.mark.parametrize("threads", [1, 2])
def test_add_at_large_sorted_unsorted_and_out_of_range(threads):
    """Past 65536 fragments a strictly increasing pixel list is added in parallel; any other order
    serially.  Both equal NumPy's unbuffered np.add.at, for any thread count."""
    W, H = 640, 480
    rng = np.random.default_rng(5)
    sorted_px = np.sort(rng.choice(W * H, size=200_000, replace=False)).astype(np.int32)
    repeated = rng.integers(0, W * H, size=200_000).astype(np.int32)  # duplicates, any order
    for pixel in (sorted_px, repeated, sorted_px[::-1].copy()):
        values = rng.integers(0, 50, size=pixel.shape[0]).astype(np.int32)
        c = Counters(W, H)
        c.add_at(TEST_COUNTER, pixel, values, num_threads=threads)
        expected = np.zeros(W * H, dtype=np.int64)
        np.add.at(expected, pixel, values)
        assert np.array_equal(c[TEST_COUNTER].reshape(-1), expected)
    bad = sorted_px.copy()
    bad[-1] = W * H  # sorted, but the last one is outside the frame
    with pytest.raises(IndexError, match=f"pixel index {W * H} outside"):
        Counters(W, H).add_at(TEST_COUNTER, bad, 1, num_threads=threads)
