"""Every command's outputs go through one writer (:mod:`raster.outputs`): regular files only, checked
before the work, written whole and replaced together, never truncated, never left half-replaced,
temporaries removed on SIGTERM/SIGINT (and by a later run after SIGKILL)."""

import errno
import os
import signal
import socket
import stat
import subprocess
import sys

import pytest

import raster.outputs
from renderer.cli import main
from renderer_helpers import ROOT, SCENES

TINY = ["--set", "output.width=32", "--set", "output.height=18"]
HEIGHT = SCENES / "textures" / "bricks_ambientcg" / "Bricks076C_height.png"
ROOT_USER = os.geteuid() == 0


def _good_outputs(minimal_scene, tmp_path):
    png, js = tmp_path / "out.png", tmp_path / "out.json"
    assert main(["render", str(minimal_scene), "-o", str(png), "--counters", str(js)]) == 0
    return png, js, png.read_bytes(), js.read_bytes()


def _leftovers(folder):
    return sorted(p.name for p in folder.iterdir() if ".raster-" in p.name or p.name.endswith(".tmp"))


def _one_line(capsys):
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1, err
    assert ".tmp" not in err and ".raster-" not in err  # the user's path, never a temporary's
    return err.strip()


@pytest.fixture
def no_render(monkeypatch):
    """Fail the test if anything is rendered: the output checks must come first."""
    import renderer.pipeline

    def render(*a, **k):
        raise AssertionError("rendered before the outputs were checked")

    monkeypatch.setattr(renderer.pipeline.Pipeline, "render", render)


# -- all or nothing --------------------------------------------------------------------------------
def test_disk_full_mid_write_keeps_every_old_output(minimal_scene, tmp_path, monkeypatch, capsys):
    png, js, png_bytes, js_bytes = _good_outputs(minimal_scene, tmp_path)
    real = raster.outputs._write_all

    def half_then_full(fd, data):
        real(fd, data[: len(data) // 2])
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(raster.outputs, "_write_all", half_then_full)
    rc = main(["render", str(minimal_scene), "-o", str(png), "--counters", str(js), "--set", "output.width=40"])
    err = _one_line(capsys)
    assert rc == 2 and err == f"raster render: error: {png}: output image: cannot write (No space left on device)"
    assert png.read_bytes() == png_bytes and js.read_bytes() == js_bytes
    assert _leftovers(tmp_path) == []


def test_failing_second_output_leaves_the_first_byte_identical(minimal_scene, tmp_path, monkeypatch, capsys):
    png, js, png_bytes, js_bytes = _good_outputs(minimal_scene, tmp_path)
    real, calls = raster.outputs._write_all, []

    def second_fails(fd, data):
        calls.append(len(data))
        if len(calls) == 2:
            raise OSError(errno.EIO, "Input/output error")
        real(fd, data)

    monkeypatch.setattr(raster.outputs, "_write_all", second_fails)
    rc = main(["render", str(minimal_scene), "-o", str(png), "--counters", str(js), "--set", "output.width=40"])
    assert rc == 2 and f"{js}: counters JSON: cannot write (Input/output error)" in _one_line(capsys)
    assert png.read_bytes() == png_bytes and js.read_bytes() == js_bytes
    assert _leftovers(tmp_path) == []


def test_failing_rename_puts_back_the_outputs_already_replaced(minimal_scene, tmp_path, monkeypatch, capsys):
    png, js, png_bytes, js_bytes = _good_outputs(minimal_scene, tmp_path)
    real_replace = os.replace

    def replace(src, dst):
        if str(dst).endswith(".json") and str(src).endswith(".tmp"):
            raise OSError(errno.EIO, "Input/output error")
        return real_replace(src, dst)

    monkeypatch.setattr(raster.outputs.os, "replace", replace)
    rc = main(["render", str(minimal_scene), "-o", str(png), "--counters", str(js), "--set", "output.width=40"])
    err = _one_line(capsys)
    assert rc == 2 and f"{js}: counters JSON: cannot replace it (Input/output error); no output was changed" in err
    assert png.read_bytes() == png_bytes  # replaced first, then put back from its backup
    assert js.read_bytes() == js_bytes
    assert _leftovers(tmp_path) == []


def test_bad_heatmap_path_keeps_the_old_image(minimal_scene, tmp_path, capsys, no_render):
    png = tmp_path / "out.png"
    png.write_bytes(b"old image")
    rc = main(["render", str(minimal_scene), "-o", str(png), "--heatmap", "parallax/iterations:/proc/h.png"])
    assert rc == 2 and "/proc/h.png: heat map: cannot create files in /proc" in _one_line(capsys)
    assert png.read_bytes() == b"old image"


def test_interrupted_render_writes_nothing(minimal_scene, tmp_path, monkeypatch, capsys):
    png, js, png_bytes, js_bytes = _good_outputs(minimal_scene, tmp_path)
    import renderer.pipeline

    def interrupted(*a, **k):  # Ctrl-C while rendering, after the outputs were checked
        raise KeyboardInterrupt

    monkeypatch.setattr(renderer.pipeline.Pipeline, "render", interrupted)
    rc = main(["render", str(minimal_scene), "-o", str(png), "--counters", str(js)])
    assert rc == 130
    assert png.read_bytes() == png_bytes and js.read_bytes() == js_bytes
    assert _leftovers(tmp_path) == []


def test_tradeoff_failing_table_keeps_the_old_csv_and_plot(tmp_path, monkeypatch, capsys):
    out = tmp_path / "tr"
    out.mkdir()
    old = {name: f"old {name}".encode() for name in ("tradeoff.csv", "tradeoff.png", "tradeoff.md")}
    for name, data in old.items():
        (out / name).write_bytes(data)
    real, calls = raster.outputs._write_all, []

    def third_fails(fd, data):  # csv, png, then md
        calls.append(len(data))
        if len(calls) == 3:
            raise OSError(errno.ENOSPC, "No space left on device")
        real(fd, data)

    monkeypatch.setattr(raster.outputs, "_write_all", third_fails)
    rc = main(["tradeoff", str(SCENES / "bench.toml"), "-o", str(out), "--methods", "offset", "--quick",
               "--repeat", "1", "--threads", "1", *TINY])
    err = capsys.readouterr().err.strip().splitlines()[-1]
    assert rc == 2 and err.endswith(f"{out / 'tradeoff.md'}: trade-off table: cannot write (No space left on device)")
    assert {p.name: p.read_bytes() for p in out.iterdir()} == old


def test_tradeoff_new_folder_is_not_left_behind_on_failure(tmp_path, monkeypatch, capsys):
    out = tmp_path / "a" / "b"

    def full(fd, data):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(raster.outputs, "_write_all", full)
    rc = main(["tradeoff", str(SCENES / "bench.toml"), "-o", str(out), "--methods", "offset", "--quick",
               "--repeat", "1", "--threads", "1", *TINY])
    assert rc == 2 and "No space left" in capsys.readouterr().err
    assert list(tmp_path.iterdir()) == []  # the folders it made are removed again


# -- checked before the work -------------------------------------------------------------------------
def test_missing_output_directory_fails_before_rendering(minimal_scene, tmp_path, capsys, no_render):
    rc = main(["render", str(minimal_scene), "-o", str(tmp_path / "no" / "out.png")])
    assert rc == 2 and "does not exist" in _one_line(capsys)


@pytest.mark.parametrize("option, needle", [
    (["--counters", "{d}/no/c.json"], "{d}/no/c.json: counters JSON: directory {d}/no does not exist"),
    (["--counters", "/proc/c.json"], "/proc/c.json: counters JSON: cannot create files in /proc"),
    (["--heatmap", "parallax/iterations:{d}/no/h.png"], "{d}/no/h.png: heat map: directory {d}/no does not exist"),
])
def test_bad_second_output_fails_before_rendering(minimal_scene, tmp_path, capsys, no_render, option, needle):
    png = tmp_path / "out.png"
    rc = main(["render", str(minimal_scene), "-o", str(png), option[0], option[1].format(d=tmp_path)])
    assert rc == 2 and needle.format(d=tmp_path) in _one_line(capsys)
    assert not png.exists() and _leftovers(tmp_path) == []


def test_bake_checks_its_output_before_baking(tmp_path, capsys, monkeypatch):
    import parallax.bakers.euclidean

    def bake(*a, **k):
        raise AssertionError("baked before the output was checked")

    monkeypatch.setattr(parallax.bakers.euclidean, "bake_euclidean", bake)
    fifo = tmp_path / "map.npz"
    os.mkfifo(fifo)
    assert main(["bake", str(HEIGHT), "--method", "donnelly", "-o", str(fifo)]) == 2
    assert _one_line(capsys) == (f"raster bake: {fifo}: distance map: is a named pipe (FIFO), not a regular file; "
                                 "not replaced")
    assert stat.S_ISFIFO(os.lstat(fifo).st_mode)


# -- regular files only -----------------------------------------------------------------------------
def _char_device(path):
    os.mknod(path, stat.S_IFCHR | 0o600, os.makedev(1, 3))  # a private null device, never written


needs_root = pytest.mark.skipif(not ROOT_USER, reason="mknod of a character device needs root")


@needs_root
@pytest.mark.parametrize("name", ["fz.png", "null"])  # "null": refused as a device, before its extension
def test_character_device_is_refused_and_left_alone(minimal_scene, tmp_path, capsys, no_render, name):
    dev = tmp_path / name
    _char_device(dev)
    assert main(["render", str(minimal_scene), "-o", str(dev)]) == 2
    assert _one_line(capsys) == (f"raster render: {dev}: output image: is a character device, not a regular file; "
                                 "not replaced")
    st = os.lstat(dev)
    assert stat.S_ISCHR(st.st_mode) and st.st_rdev == os.makedev(1, 3)
    assert _leftovers(tmp_path) == []


@needs_root
def test_symlink_to_a_device_is_refused(minimal_scene, tmp_path, capsys, no_render):
    dev, link = tmp_path / "null", tmp_path / "n.png"
    _char_device(dev)
    link.symlink_to(dev)
    assert main(["render", str(minimal_scene), "-o", str(link)]) == 2
    assert (f"{link}: output image: is a character device (through the symbolic link to {dev}), not a regular file"
            in _one_line(capsys))
    assert os.readlink(link) == str(dev) and stat.S_ISCHR(os.lstat(dev).st_mode)


def test_fifo_socket_and_directory_are_refused_without_blocking(minimal_scene, tmp_path, capsys, no_render):
    fifo, sock_path, folder = tmp_path / "f.png", tmp_path / "s.png", tmp_path / "d.png"
    os.mkfifo(fifo)  # opening it for writing would block forever: it must never be opened
    folder.mkdir()
    sock = socket.socket(socket.AF_UNIX)
    sock.bind(str(sock_path))
    try:
        for path, words in ((fifo, "a named pipe (FIFO)"), (sock_path, "a socket"), (folder, "a directory")):
            assert main(["render", str(minimal_scene), "-o", str(path)]) == 2
            assert f"{path}: output image: is {words}, not a regular file; not replaced" in _one_line(capsys)
    finally:
        sock.close()
    assert stat.S_ISFIFO(os.lstat(fifo).st_mode) and stat.S_ISSOCK(os.lstat(sock_path).st_mode)
    assert folder.is_dir() and list(folder.iterdir()) == []


def test_symlink_to_a_file_is_written_through(minimal_scene, tmp_path):
    real, link = tmp_path / "real.png", tmp_path / "link.png"
    real.write_bytes(b"old")
    link.symlink_to(real.name)
    assert main(["render", str(minimal_scene), "-o", str(link), *TINY]) == 0
    assert link.is_symlink() and os.readlink(link) == real.name  # the link stays a link
    assert real.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"  # its target is replaced
    assert _leftovers(tmp_path) == []


def test_dangling_symlink_is_refused(minimal_scene, tmp_path, capsys, no_render):
    link = tmp_path / "link.png"
    link.symlink_to(tmp_path / "missing.png")
    assert main(["render", str(minimal_scene), "-o", str(link)]) == 2
    assert "is a symbolic link to a missing file" in _one_line(capsys)
    assert link.is_symlink() and not (tmp_path / "missing.png").exists()


def test_hard_linked_file_is_refused_and_both_names_kept(minimal_scene, tmp_path, capsys, no_render):
    a, b = tmp_path / "a.png", tmp_path / "b.png"
    a.write_bytes(b"shared")
    os.link(a, b)
    assert main(["render", str(minimal_scene), "-o", str(a)]) == 2
    assert f"{a}: output image: has 2 hard links" in _one_line(capsys)
    assert os.stat(a).st_ino == os.stat(b).st_ino and b.read_bytes() == b"shared"


def test_replaced_file_keeps_its_mode(minimal_scene, tmp_path):
    png = tmp_path / "out.png"
    png.write_bytes(b"old")
    os.chmod(png, 0o640)
    umask = os.umask(0o077)  # the old mode wins over the umask for a replaced file
    try:
        assert main(["render", str(minimal_scene), "-o", str(png), *TINY]) == 0
    finally:
        os.umask(umask)
    assert stat.S_IMODE(os.stat(png).st_mode) == 0o640 and png.read_bytes()[:4] == b"\x89PNG"


@pytest.mark.skipif(not ROOT_USER, reason="giving a file to another user needs root")
def test_replaced_file_keeps_its_owner(minimal_scene, tmp_path):
    png = tmp_path / "out.png"
    png.write_bytes(b"old")
    os.chown(png, 4321, 8765)
    assert main(["render", str(minimal_scene), "-o", str(png), *TINY]) == 0
    st = os.stat(png)
    assert (st.st_uid, st.st_gid) == (4321, 8765) and png.read_bytes()[:4] == b"\x89PNG"


def test_read_only_file_is_refused(minimal_scene, tmp_path, capsys, monkeypatch, no_render):
    png = tmp_path / "out.png"
    png.write_bytes(b"keep")
    os.chmod(png, 0o444)
    if ROOT_USER:  # root may write any file: give os.access an ordinary user's answer
        real_access = os.access
        monkeypatch.setattr(raster.outputs.os, "access", lambda p, mode: real_access(p, mode) and not (
            mode & os.W_OK and os.path.isfile(p) and not os.stat(p).st_mode & 0o222))
    assert main(["render", str(minimal_scene), "-o", str(png)]) == 2
    assert "is read-only (mode 0444)" in _one_line(capsys) and png.read_bytes() == b"keep"


# -- one path, one output ---------------------------------------------------------------------------
def test_counters_and_image_on_one_path_are_refused(minimal_scene, tmp_path, capsys, no_render):
    s = tmp_path / "s.png"
    assert main(["render", str(minimal_scene), "-o", str(s), "--counters", str(s)]) == 2
    assert f"{s}: counters JSON: cannot write '.png' files: this output is written as JSON only" in _one_line(capsys)
    assert not s.exists()


@pytest.mark.parametrize("spelling", ["same", "dot", "dotdot", "symlink", "folder-link"])
def test_two_outputs_naming_one_file_are_refused(minimal_scene, tmp_path, monkeypatch, capsys, no_render, spelling):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "sub").mkdir()
    s = tmp_path / "s.png"
    s.write_bytes(b"old")
    other = {"same": "s.png", "dot": "./s.png", "dotdot": "sub/../s.png", "symlink": "l.png",
             "folder-link": "alias/s.png"}[spelling]
    (tmp_path / "l.png").symlink_to("s.png")
    (tmp_path / "alias").symlink_to(tmp_path)
    rc = main(["render", str(minimal_scene), "-o", "s.png", "--heatmap", f"parallax/iterations:{other}"])
    assert rc == 2 and "heat map: is the same file as s.png (output image)" in _one_line(capsys)
    assert s.read_bytes() == b"old"


# -- extensions ---------------------------------------------------------------------------------------
@pytest.mark.parametrize("argv", [
    ["render", "{scene}", "-o", "{d}/out.jpg"],
    ["render", "{scene}", "-o", "{d}/out"],
    ["example", "-o", "{d}/out.jpeg"],
    ["compare", "{scene}", "-o", "{d}/out.tif"],
    ["render", "{scene}", "-o", "{d}/out.png", "--counters", "{d}/c.txt"],
    ["bake", str(HEIGHT), "--method", "donnelly", "-o", "{d}/map.bin"],
])
def test_unwritable_extensions_are_refused(minimal_scene, tmp_path, capsys, no_render, argv):
    argv = [a.format(scene=minimal_scene, d=tmp_path) for a in argv]
    assert main(argv) == 2
    err = _one_line(capsys)
    assert ("cannot write '." in err or "the name has no extension" in err) and "only; name it *." in err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["scene.toml"]


def test_upper_case_png_is_a_png(minimal_scene, tmp_path):
    png = tmp_path / "OUT.PNG"
    assert main(["render", str(minimal_scene), "-o", str(png), *TINY]) == 0
    assert png.read_bytes()[:4] == b"\x89PNG"


# -- signals ----------------------------------------------------------------------------------------
# A command run in a subprocess whose writer pauses once the JSON temporary is complete (the PNG's
# is complete too), so that a signal arrives, deterministically, in the middle of the writes.
PAUSING = r"""
import sys, time
import raster.outputs

def pause(output):
    if output.path.suffix == ".json":
        print("READY", flush=True)
        time.sleep(120)

raster.outputs._after_write = pause
from renderer.cli import main
sys.exit(main(sys.argv[1:]))
"""


def _paused_render(minimal_scene, tmp_path):
    png, js = tmp_path / "out.png", tmp_path / "out.json"
    png.write_bytes(b"old png")
    js.write_bytes(b"old json")
    env = dict(os.environ, OPENBLAS_NUM_THREADS="1")
    proc = subprocess.Popen([sys.executable, "-c", PAUSING, "render", str(minimal_scene), "-o", str(png),
                             "--counters", str(js), *TINY], cwd=ROOT, env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    line = proc.stdout.readline()
    if not line.startswith("READY"):
        proc.kill()
        pytest.fail(f"the render did not reach the write: {proc.communicate()}")
    assert len(_leftovers(tmp_path)) == 2  # both temporaries, complete, not yet renamed
    return proc, png, js


@pytest.mark.parametrize("sig, code", [(signal.SIGTERM, -signal.SIGTERM), (signal.SIGINT, 130),
                                       (signal.SIGHUP, -signal.SIGHUP)])
def test_signal_during_the_write_removes_the_temporaries(minimal_scene, tmp_path, sig, code):
    proc, png, js = _paused_render(minimal_scene, tmp_path)
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == code, err
    if sig == signal.SIGINT:
        assert err.strip() == "raster: interrupted"
    assert _leftovers(tmp_path) == []
    assert png.read_bytes() == b"old png" and js.read_bytes() == b"old json"


def test_sigkill_leftovers_are_removed_by_the_next_run(minimal_scene, tmp_path):
    proc, png, js = _paused_render(minimal_scene, tmp_path)
    proc.kill()  # SIGKILL cannot be caught: the temporaries stay ...
    proc.communicate(timeout=60)
    assert len(_leftovers(tmp_path)) == 2
    assert png.read_bytes() == b"old png" and js.read_bytes() == b"old json"
    # ... until the same targets are written again (their PID is dead).
    assert main(["render", str(minimal_scene), "-o", str(png), "--counters", str(js), *TINY]) == 0
    assert _leftovers(tmp_path) == []
    assert png.read_bytes()[:4] == b"\x89PNG"


def test_temporaries_of_a_live_process_are_kept(minimal_scene, tmp_path):
    sleeper = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"])
    try:
        host = raster.outputs._host()
        live = tmp_path / f".out.png.raster-{host}-{sleeper.pid}-abcd1234.tmp"
        other_host = tmp_path / ".out.png.raster-elsewhere-1-abcd1234.tmp"
        live.write_bytes(b"being written")
        other_host.write_bytes(b"another machine's")
        assert main(["render", str(minimal_scene), "-o", str(tmp_path / "out.png"), *TINY]) == 0
        assert live.exists() and other_host.exists()
    finally:
        sleeper.kill()
        sleeper.wait()


def test_signal_handlers_are_restored_after_a_command(minimal_scene, tmp_path):
    before = {s: signal.getsignal(s) for s in raster.outputs.SIGNALS}
    assert main(["render", str(minimal_scene), "-o", str(tmp_path / "o.png"), *TINY]) == 0
    assert main(["render", str(minimal_scene), "-o", str(tmp_path / "no" / "o.png")]) == 2
    assert {s: signal.getsignal(s) for s in raster.outputs.SIGNALS} == before
