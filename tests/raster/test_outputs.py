"""raster.outputs.OutputSet, the one writer: the transaction, its signal handling and the library
helpers built on it (the command-line behaviour is in tests/renderer/test_atomic_outputs.py)."""

import errno
import os
import signal
import stat
import threading

import numpy as np
import pytest

import raster.outputs
from raster.io import atomic_write_bytes, save_heatmap, write_png
from raster.outputs import OutputError, OutputSet, write_file


def _leftovers(folder):
    return sorted(p.name for p in folder.iterdir() if ".raster-" in p.name)


def test_normal_exit_replaces_every_output(tmp_path):
    a, b = tmp_path / "a.json", tmp_path / "b.csv"
    a.write_text("old a")
    with OutputSet() as out:
        oa, ob = out.add(a, "json", "first"), out.add(b, "csv", "second")
        oa.write("new a")
        ob.write(b"new b")
        assert a.read_text() == "old a" and not b.exists()  # nothing replaced before the end
        assert len(_leftovers(tmp_path)) == 2
    assert a.read_text() == "new a" and b.read_text() == "new b" and _leftovers(tmp_path) == []


def test_exception_changes_nothing(tmp_path):
    a = tmp_path / "a.json"
    a.write_text("old")
    with pytest.raises(ZeroDivisionError):
        with OutputSet() as out:
            out.add(a, "json").write("new")
            1 / 0
    assert a.read_text() == "old" and _leftovers(tmp_path) == []


def test_an_output_left_unwritten_is_a_bug_and_changes_nothing(tmp_path):
    a, b = tmp_path / "a.json", tmp_path / "b.json"
    with pytest.raises(RuntimeError, match="nothing was written for .*b.json"):
        with OutputSet() as out:
            out.add(a, "json").write("x")
            out.add(b, "json")
    assert not a.exists() and _leftovers(tmp_path) == []


def test_unknown_kind_is_a_bug(tmp_path):
    with OutputSet() as out, pytest.raises(ValueError, match="unknown kind 'jpeg'"):
        out.add(tmp_path / "a.jpg", "jpeg")


def test_inode_catches_one_file_that_paths_do_not(tmp_path, monkeypatch):
    # A second mount of a folder gives one file two resolved paths; a symbolic link with realpath
    # switched off stands in for it.
    s, alias = tmp_path / "s.png", tmp_path / "alias.png"
    s.write_bytes(b"old")
    alias.symlink_to(s)
    monkeypatch.setattr(raster.outputs.os.path, "realpath", lambda p: os.fspath(p))
    with OutputSet() as out:
        out.add(s, "png", "image").write(b"x")
        with pytest.raises(OutputError, match="is the same file as .*s.png"):
            out.add(alias, "png", "heat map")
        out.abort()
    assert s.read_bytes() == b"old"


def test_rename_failure_without_hard_links_says_what_was_replaced(tmp_path, monkeypatch):
    a, b = tmp_path / "a.json", tmp_path / "b.json"
    a.write_text("old a")
    b.write_text("old b")
    real_replace = os.replace

    def no_link(*args, **kwargs):
        raise OSError(errno.EPERM, "Operation not permitted")

    def replace(src, dst):
        if str(dst) == str(b):
            raise OSError(errno.EIO, "Input/output error")
        return real_replace(src, dst)

    monkeypatch.setattr(raster.outputs.os, "link", no_link)
    monkeypatch.setattr(raster.outputs.os, "replace", replace)
    with pytest.raises(OutputError) as info:
        with OutputSet() as out:
            out.add(a, "json", "first").write("new a")
            out.add(b, "json", "second").write("new b")
    assert str(info.value) == (f"{b}: second: cannot replace it (Input/output error); already replaced and not "
                               f"restored: {a}")
    assert a.read_text() == "new a" and b.read_text() == "old b" and _leftovers(tmp_path) == []


def test_signal_during_the_renames_waits_for_them(tmp_path, monkeypatch):
    a, b = tmp_path / "a.json", tmp_path / "b.json"
    real_replace, sent = os.replace, []

    def replace(src, dst):
        if not sent:
            sent.append(dst)
            os.kill(os.getpid(), signal.SIGINT)  # arrives between the two renames
        return real_replace(src, dst)

    monkeypatch.setattr(raster.outputs.os, "replace", replace)
    with pytest.raises(KeyboardInterrupt):
        with OutputSet() as out:
            out.add(a, "json").write("new a")
            out.add(b, "json").write("new b")
    assert a.read_text() == "new a" and b.read_text() == "new b"  # both renames done, then the signal
    assert _leftovers(tmp_path) == []


def test_signal_chains_to_the_previous_handler_and_restores_it(tmp_path):
    class Stop(Exception):
        pass

    calls = []

    def previous(signum, frame):
        calls.append(signum)
        raise Stop

    old = signal.signal(signal.SIGTERM, previous)
    try:
        a = tmp_path / "a.json"
        with pytest.raises(Stop):
            with OutputSet() as outer:
                outer.add(tmp_path / "outer.json", "json").write("outer")
                with OutputSet() as inner:
                    inner.add(a, "json").write("new")
                    assert len(_leftovers(tmp_path)) == 2
                    os.kill(os.getpid(), signal.SIGTERM)
        assert calls == [signal.SIGTERM]  # through both sets' handlers to the one before them
        assert _leftovers(tmp_path) == [] and not a.exists() and not (tmp_path / "outer.json").exists()
        assert signal.getsignal(signal.SIGTERM) is previous
    finally:
        signal.signal(signal.SIGTERM, old)


def test_a_previous_handler_that_returns_lets_the_set_go_on(tmp_path):
    calls = []
    old = signal.signal(signal.SIGTERM, lambda signum, frame: calls.append(signum))
    try:
        a = tmp_path / "a.json"
        with OutputSet() as out:
            out.add(a, "json").write("new")
            os.kill(os.getpid(), signal.SIGTERM)
            assert signal.getsignal(signal.SIGTERM) == out._on_signal  # still this set's
            out.add(tmp_path / "b.json", "json").write("more")
        assert calls == [signal.SIGTERM] and a.read_text() == "new" and (tmp_path / "b.json").exists()
        assert _leftovers(tmp_path) == []
    finally:
        signal.signal(signal.SIGTERM, old)


def test_ignored_signals_stay_ignored(tmp_path):
    old = signal.signal(signal.SIGHUP, signal.SIG_IGN)
    try:
        with OutputSet() as out:
            assert signal.getsignal(signal.SIGHUP) == signal.SIG_IGN
            assert signal.getsignal(signal.SIGTERM) == out._on_signal
            out.add(tmp_path / "a.json", "json").write("x")
        assert signal.getsignal(signal.SIGHUP) == signal.SIG_IGN
    finally:
        signal.signal(signal.SIGHUP, old)


def test_another_thread_writes_without_touching_the_handlers(tmp_path):
    before = {s: signal.getsignal(s) for s in raster.outputs.SIGNALS}
    seen, errors = [], []

    def work():
        try:
            with OutputSet() as out:
                out.add(tmp_path / "t.json", "json").write("from a thread")
                seen.append({s: signal.getsignal(s) for s in raster.outputs.SIGNALS})
        except Exception as exc:  # pragma: no cover - reported below
            errors.append(exc)

    t = threading.Thread(target=work)
    t.start()
    t.join()
    assert not errors and seen == [before]
    assert (tmp_path / "t.json").read_text() == "from a thread"


def test_long_names_still_fit_their_temporaries(tmp_path):
    name = "n" * 250 + ".json"
    write_file(tmp_path / name, "x", "json")
    assert (tmp_path / name).read_text() == "x" and _leftovers(tmp_path) == []


@pytest.mark.skipif(os.geteuid() != 0, reason="giving a file to another user needs root")
def test_stale_temporaries_of_another_user_are_kept(tmp_path):
    stale = tmp_path / f".a.json.raster-{raster.outputs._host()}-999999999-abcd1234.tmp"
    mine = tmp_path / f".a.json.raster-{raster.outputs._host()}-999999998-abcd1234.tmp"
    stale.write_text("someone else's")
    mine.write_text("mine")
    os.chown(stale, 4321, 4321)
    write_file(tmp_path / "a.json", "x", "json")
    assert stale.exists() and not mine.exists()


def test_library_helpers_follow_the_rules(tmp_path):
    img = np.zeros((4, 5, 3), np.uint8)
    with pytest.raises(OutputError, match=r"i.jpg: image: cannot write '.jpg' files"):
        write_png(tmp_path / "i.jpg", img)
    with pytest.raises(OutputError, match="heat map: cannot write '.pdf' files"):
        save_heatmap(tmp_path / "h.pdf", np.zeros((4, 5)), "t")
    fifo = tmp_path / "f.bin"
    os.mkfifo(fifo)
    with pytest.raises(OutputError, match=r"f.bin: output: is a named pipe \(FIFO\), not a regular file"):
        atomic_write_bytes(fifo, b"x")
    assert stat.S_ISFIFO(os.lstat(fifo).st_mode)
    atomic_write_bytes(tmp_path / "any.name", b"raw bytes, any extension")
    write_png(tmp_path / "i.png", img)
    assert (tmp_path / "i.png").read_bytes()[:4] == b"\x89PNG" and _leftovers(tmp_path) == []


def test_link_to_a_file_without_a_name_is_refused(tmp_path):
    with open(tmp_path / "gone.json", "wb") as f:
        os.unlink(tmp_path / "gone.json")
        link = tmp_path / "magic.json"
        link.symlink_to(f"/proc/self/fd/{f.fileno()}")
        with pytest.raises(OutputError, match="is a symbolic link to a file that has no name of its own"):
            write_file(link, "x", "json")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["magic.json"]
