"""One writer for every output file: checked up front, written whole, replaced together.

Every file the package writes (the command line's images, counters, heat maps, trade-off tables,
distance maps; :func:`raster.io.write_png`, :func:`raster.io.atomic_write_bytes` and the distance-map
cache through them) goes through :class:`OutputSet`, a transaction over a command's outputs::

    with OutputSet() as out:
        image = out.add("out.png", "png", "output image")      # checked now, before the work
        report = out.add("counters.json", "json", "counters JSON")
        ...                                                     # the long render
        image.write(png_bytes)                                  # into a temporary file
        report.write(json_bytes)
    # leaving the block normally renames every temporary over its target; an exception (or
    # Ctrl-C, SIGTERM) removes the temporaries and changes nothing.

The rules:

* **Regular files only.**  A target that is a directory, a character or block device, a named pipe
  (FIFO) or a socket is refused, and left untouched, with one line naming the path
  (``fz: output image: is a character device, not a regular file; not replaced``).  So is a path
  with a missing directory (unless the output is added with ``create_parents=True``: the trade-off
  folder), a directory the process cannot create files in (tested by creating and removing a
  temporary file there), and an existing file the process may not write (``os.access``: a
  read-only file is a "do not overwrite" mark; root may write any file).
* **Symbolic links are followed.**  A link to a regular file is written through: the file it
  points to (its final target) is replaced and the link itself stays; the temporary file is made
  in the target's directory.  A dangling link, a link loop and a link to anything but a regular
  file are refused (as root, ``-o /dev/null`` is refused, never deleted), and so is a link that
  names no file (``/proc/self/fd/N`` of a deleted file).
* **Hard links are refused.**  A target with more than one link (``st_nlink > 1``) is not
  replaced: a rename would break the link, and writing the file in place would not be atomic (an
  interrupted write would leave every name with a truncated file).  Remove the other names, or
  write elsewhere.
* **Modes and owners are kept.**  A replaced file keeps its permission bits (``0o777``; set-id and
  sticky bits are dropped) and, when the process may set them (root, or a group it is in), its
  owner and group; otherwise the new file belongs to the writer.  A new file gets
  ``0o666 & ~umask``, as ``open()`` would give it.  ACLs and extended attributes are not copied.
* **Extensions say the format** (checked after the kind of file, so that ``-o /dev/null`` is told
  it is a device).  Each output has a kind whose extensions it accepts
  (:data:`KINDS`: ``png`` images and heat maps ``.png`` only -- the images are research data,
  compared pixel for pixel, so no lossy JPEG; ``json`` ``.json``; ``npz`` ``.npz``; ``csv``,
  ``md``); any other name (``out.jpg``, ``out``) is refused before anything is computed.  Kind
  ``None`` (the library helpers' raw bytes) accepts any name.
* **One path, one output.**  Two outputs naming the same file are refused, whatever the spelling:
  ``s.png``, ``./s.png``, ``d/../s.png``, a symbolic link to it (resolved paths), or a second
  mount of its folder (``(st_dev, st_ino)`` of the existing file, and of the folder for a new
  one).
* **All or nothing.**  Each output is written to a temporary file beside its target (flushed and
  ``fsync``-ed); only when every output of the set is complete are they renamed over their
  targets (``os.replace``), one after another, with SIGINT/SIGTERM/SIGHUP held back during the
  renames.  If a rename fails, the renames already done are undone from hard-linked backups of the
  old files (made just before; a file system without hard links cannot be undone, and the error
  says which files were replaced).  Error messages name the user's path, never a temporary's.
* **Temporaries are recognisable and cleaned.**  They are named
  ``.NAME.raster-HOST-PID-RANDOM.tmp`` (backups ``...old``).  While a set is open in the main
  thread, it handles SIGINT, SIGTERM and SIGHUP: the handler that was there before runs, and if it
  raises (SIGINT's default raises :class:`KeyboardInterrupt`) the set's temporaries are removed
  and nothing is replaced; if it returns, the command and its set go on.  With the default action
  (SIGTERM's, SIGHUP's) the temporaries are removed and the process then dies of the same signal,
  as it would have.  The previous handlers are restored when the set closes; signals ignored
  before (SIG_IGN) stay ignored.  In another thread no handler is installed (Python allows none),
  so only exceptions clean up.  SIGKILL (and a power cut) cannot be caught: its temporaries stay until a
  later write of the same target, which removes the temporaries and backups of that target left by
  processes of this host that no longer exist (their PID is not running) and that belong to the
  same user.  A PID reused by a live process keeps its stale temporary until that process is gone.

Not covered: a concurrent writer racing the checks (each target is checked again just before its
temporary is written and just before the rename, but a process that can write the directory can
always swap a file in between), and case-insensitive file systems, on which two new files whose
names differ only in case are not recognised as one.
"""

from __future__ import annotations

import errno
import os
import re
import secrets
import signal
import socket
import stat
import threading
from pathlib import Path

from .text import file_kind

__all__ = ["OutputSet", "Output", "OutputError", "KINDS", "write_file", "remove_stale_temporaries"]


class OutputError(OSError):
    """An output cannot be written (one line, naming the user's path; never a traceback's worth)."""


#: kind -> (accepted extensions, lower case; what the files hold, for the error message).
KINDS: dict[str, tuple[tuple[str, ...], str]] = {
    "png": ((".png",), "PNG (lossless)"),
    "json": ((".json",), "JSON"),
    "npz": ((".npz",), "a NumPy .npz archive"),
    "csv": ((".csv",), "CSV"),
    "md": ((".md",), "Markdown"),
}

#: The signals that remove a set's temporaries (those this platform has).
SIGNALS = tuple(getattr(signal, name) for name in ("SIGINT", "SIGTERM", "SIGHUP") if hasattr(signal, name))

#: Called as ``_after_write(output)`` once an output's temporary file is complete (written, flushed,
#: fsync-ed, closed) and before the write returns: a hook for tests that interrupt a command there.
_after_write = None

_TOKEN = re.compile(r"^(?P<host>[A-Za-z0-9]*)-(?P<pid>[0-9]+)-(?P<rand>[a-z0-9]+)\.(?P<ext>tmp|old)$")


def _host() -> str:
    return re.sub(r"[^A-Za-z0-9]", "", socket.gethostname())[:16]


def _prefix(name: str) -> str:
    """The start of every temporary's name for the target file ``name`` (kept short: 255 bytes max)."""
    return f".{name[:100]}.raster-"


def _temp_name(target: Path, ext: str = "tmp") -> Path:
    return target.with_name(f"{_prefix(target.name)}{_host()}-{os.getpid()}-{secrets.token_hex(4)}.{ext}")


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except OSError:  # PermissionError: it exists, as another user
        return True
    return True


def remove_stale_temporaries(target) -> list[Path]:
    """Remove the temporaries and backups of ``target`` left by dead processes of this host.

    Only regular files named like this module's temporaries of exactly this target, made on this
    host by a PID that is no longer running, and owned by this user are removed; the removed paths.
    """
    target = Path(target)
    directory = target.parent
    prefix, host, removed = _prefix(target.name), _host(), []
    try:
        entries = list(os.scandir(directory))
    except OSError:
        return removed
    for entry in entries:
        if not entry.name.startswith(prefix):
            continue
        m = _TOKEN.match(entry.name[len(prefix):])
        if not m or m["host"] != host:
            continue
        pid = int(m["pid"])
        if pid == os.getpid() or _pid_alive(pid):
            continue
        try:
            st = entry.stat(follow_symlinks=False)
            if stat.S_ISREG(st.st_mode) and st.st_uid == os.geteuid():
                os.unlink(entry.path)
                removed.append(Path(entry.path))
        except OSError:
            pass
    return removed


def _reason(exc: OSError) -> str:
    return exc.strerror or str(exc)


class Output:
    """One output of an :class:`OutputSet` (made by :meth:`OutputSet.add`)."""

    def __init__(self, owner: "OutputSet", path: Path, target: Path, kind, what: str, create_parents: bool):
        self._set = owner
        self.path = path  # as the user spelled it: every message names this
        self.target = target  # the file that is replaced (symbolic links resolved)
        self.kind = kind
        self.what = what
        self.create_parents = create_parents
        self.tmp: Path | None = None
        self.backup: Path | None = None
        self.written = False

    def __repr__(self) -> str:
        return f"Output({str(self.path)!r}, {self.kind!r}, {self.what!r})"

    def error(self, reason: str) -> OutputError:
        return OutputError(f"{self.path}: {self.what}: {reason}")

    def write(self, data) -> None:
        """Write ``data`` (bytes, or str as UTF-8) to this output's temporary file."""
        self._set._write(self, data.encode("utf-8") if isinstance(data, str) else bytes(data))


def _write_all(fd: int, data: bytes) -> None:
    """Write every byte of ``data`` to ``fd`` (``os.write`` may write less)."""
    view = memoryview(data)
    while view:
        n = os.write(fd, view)
        view = view[n:]


class OutputSet:
    """The outputs of one command, checked when added, replaced together (see the module's rules).

    Use as a context manager: a normal exit commits (renames every temporary over its target), an
    exception aborts (removes the temporaries, changes nothing).  :meth:`commit` may also be
    called explicitly inside the block.
    """

    def __init__(self):
        self._outputs: list[Output] = []
        self._keys: dict[tuple, Output] = {}
        self._state = "open"  # open, committed, aborted
        self._made_dirs: list[Path] = []
        self._previous: dict[int, object] = {}
        self._deferring = False
        self._pending: int | None = None

    # -- the transaction -----------------------------------------------------------------------
    def __enter__(self) -> "OutputSet":
        self._install_handlers()
        return self

    def __exit__(self, exc_type, exc, tb) -> bool:
        try:
            if exc_type is None and self._state == "open":
                self.commit()
        finally:
            if self._state != "committed":
                self.abort()
            self._restore_handlers()
        return False

    def __contains__(self, path) -> bool:
        return any(o.path == Path(path) for o in self._outputs)

    def __iter__(self):
        return iter(list(self._outputs))

    def get(self, path) -> Output:
        for o in self._outputs:
            if o.path == Path(path):
                return o
        raise KeyError(f"{path}: not an output of this set")

    def add(self, path, kind: str | None = None, what: str = "output", create_parents: bool = False) -> Output:
        """Check ``path`` as an output of ``kind`` (:data:`KINDS` or ``None``) and reserve it.

        Raises :class:`OutputError` (one line: the path, ``what``, the reason) when the target is
        not a regular file, is hard-linked, read-only, in a missing or unwritable directory, has
        the wrong extension for ``kind``, or is already an output of this set.  Stale temporaries
        of the target are removed.  Nothing is written.
        """
        if self._state != "open":
            raise RuntimeError("OutputSet.add: the set is closed")
        path = Path(path)
        probe = Output(self, path, path, kind, what, create_parents)
        if path.name in ("", ".", ".."):
            raise probe.error("is not a file name")
        if kind is not None and kind not in KINDS:
            raise ValueError(f"OutputSet.add: unknown kind {kind!r} (known: {', '.join(KINDS)})")
        target = self._check_target(probe)  # first: "-o /dev/null" is refused as a device
        if kind is not None:
            exts, words = KINDS[kind]
            if path.suffix.lower() not in exts:
                got = f"cannot write '{path.suffix}' files" if path.suffix else "the name has no extension"
                raise probe.error(f"{got}: this output is written as {words} only; name it *{exts[0]}")
        out = Output(self, path, target, kind, what, create_parents)
        keys = self._keys_of(out)
        for key in keys:
            other = self._keys.get(key)
            if other is not None:
                same = "" if other.what == what else f" ({other.what})"
                raise out.error(f"is the same file as {other.path}{same}; give each output its own file")
        for key in keys:
            self._keys[key] = out
        self._outputs.append(out)
        return out

    def write(self, output, data) -> None:
        """Write ``data`` for ``output`` (an :class:`Output` of this set, or its path)."""
        (output if isinstance(output, Output) else self.get(output)).write(data)

    def commit(self) -> None:
        """Rename every output's temporary over its target; all of them or (as far as the file
        system allows undoing) none."""
        if self._state != "open":
            raise RuntimeError(f"OutputSet.commit: the set is {self._state}")
        missing = [o for o in self._outputs if not o.written]
        if missing:
            raise RuntimeError(f"OutputSet.commit: nothing was written for {', '.join(str(o.path) for o in missing)}")
        self._deferring = True
        try:
            for o in self._outputs:  # a last look: a target swapped for a device since it was checked
                self._check_existing(o, o.target)
            for o in self._outputs:
                if o.target.exists():
                    backup = _temp_name(o.target, "old")
                    try:
                        os.link(o.target, backup, follow_symlinks=False)
                        o.backup = backup
                    except OSError:
                        o.backup = None  # no hard links here: this one cannot be undone
            done: list[Output] = []
            for o in self._outputs:
                try:
                    os.replace(o.tmp, o.target)
                except OSError as exc:
                    raise self._undo(done, o, exc) from None
                o.tmp = None
                done.append(o)
            self._state = "committed"
            for o in self._outputs:
                self._unlink(o.backup)
                o.backup = None
            for d in {o.target.parent for o in self._outputs}:
                self._fsync_dir(d)
        finally:
            self._deferring = False
            pending, self._pending = self._pending, None
            if pending is not None:
                self._on_signal(pending, None)

    def abort(self) -> None:
        """Remove every temporary (and backup) and the folders this set made; change nothing else."""
        self._state = "aborted" if self._state != "committed" else self._state
        self._remove_temporaries()
        for d in reversed(self._made_dirs):
            try:
                d.rmdir()
            except OSError:
                pass
        self._made_dirs = []

    # -- checks --------------------------------------------------------------------------------
    def _check_target(self, o: Output) -> Path:
        """The file ``o.path`` names (links resolved), after every up-front check."""
        path = o.path
        try:
            st = os.lstat(path)
        except FileNotFoundError:
            st = None
        except NotADirectoryError:
            raise o.error(f"{self._first_non_directory(path)} is not a directory") from None
        except OSError as exc:
            raise o.error(f"cannot look it up ({_reason(exc)})") from None
        target, linked = path, False
        if st is not None and stat.S_ISLNK(st.st_mode):
            real = Path(os.path.realpath(path))
            try:
                st = os.stat(path)
            except FileNotFoundError:
                raise o.error(f"is a symbolic link to a missing file ({real}); not followed") from None
            except OSError as exc:
                if exc.errno == errno.ELOOP:
                    raise o.error("is a symbolic link loop") from None
                raise o.error(f"is a symbolic link that cannot be followed ({_reason(exc)})") from None
            try:
                same = os.stat(real)
            except OSError:
                same = None
            if same is None or (same.st_dev, same.st_ino) != (st.st_dev, st.st_ino):
                # a "magic" link (/proc/self/fd/N): the file it opens has no path to replace
                raise o.error(f"is a symbolic link to a file that has no name of its own ({real}); not followed")
            target, linked = real, True
        if st is None:
            directory = path.parent
            if not directory.is_dir():
                if directory.exists() or directory.is_symlink():
                    raise o.error(f"{directory} is not a directory")
                if not o.create_parents:
                    raise o.error(f"directory {directory} does not exist")
                ancestor = directory
                while not ancestor.exists() and ancestor != ancestor.parent:
                    ancestor = ancestor.parent
                if not ancestor.is_dir():
                    raise o.error(f"{ancestor} is not a directory")
                target = Path(os.path.realpath(path))
                self._probe(o, Path(os.path.realpath(ancestor)), target.name)
                return target
            target = Path(os.path.realpath(path))
            remove_stale_temporaries(target)
        else:
            if stat.S_ISREG(st.st_mode):
                remove_stale_temporaries(target)  # first: a stale backup is a second hard link
                try:
                    st = os.stat(target)
                except OSError as exc:
                    raise o.error(f"cannot look it up ({_reason(exc)})") from None
            self._check_existing(o, target, st=st, linked=linked)
        self._probe(o, target.parent, target.name)
        return target

    @staticmethod
    def _first_non_directory(path: Path) -> Path:
        for parent in reversed(path.parents):
            if parent.exists() and not parent.is_dir():
                return parent
        return path.parent

    def _check_existing(self, o: Output, target: Path, st=None, linked: bool = False) -> None:
        """Refuse an existing ``target`` that is not a regular file of one link the process may write."""
        if st is None:
            try:
                st = os.lstat(target)
            except FileNotFoundError:
                return
            except OSError as exc:
                raise o.error(f"cannot look it up ({_reason(exc)})") from None
        via = f" (through the symbolic link to {target})" if linked else ""
        if stat.S_ISLNK(st.st_mode):  # only at the last look: the checked file became a link
            raise o.error(f"became a symbolic link since it was checked{via}; not replaced")
        words = file_kind(st.st_mode)
        if words is not None:
            raise o.error(f"is {words}{via}, not a regular file; not replaced")
        if st.st_nlink > 1:
            raise o.error(f"has {st.st_nlink} hard links{via}; replacing it would break them and writing it "
                          f"in place would not be atomic: remove the other links or write elsewhere")
        if not os.access(target, os.W_OK):
            raise o.error(f"is read-only (mode {stat.S_IMODE(st.st_mode):04o}){via}; not replaced")

    def _probe(self, o: Output, directory: Path, name: str) -> None:
        """Create and remove a temporary file in ``directory``: can this process write there?"""
        name = _temp_name(directory / name)
        try:
            fd = os.open(name, os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_CLOEXEC", 0), 0o600)
        except OSError as exc:
            raise o.error(f"cannot create files in {directory} ({_reason(exc)})") from None
        os.close(fd)
        self._unlink(name)

    def _keys_of(self, o: Output) -> list[tuple]:
        keys = [("path", os.path.realpath(o.target))]
        try:
            st = os.stat(o.target)
            keys.append(("inode", st.st_dev, st.st_ino))
        except OSError:
            pass
        try:
            st = os.stat(o.target.parent)
            keys.append(("entry", st.st_dev, st.st_ino, o.target.name))
        except OSError:
            pass
        return keys

    # -- writing -------------------------------------------------------------------------------
    def _write(self, o: Output, data: bytes) -> None:
        if self._state != "open":
            raise RuntimeError(f"Output.write: the set is {self._state}")
        if o.written:
            raise RuntimeError(f"Output.write: {o.path} was already written")
        if o.create_parents and not o.target.parent.is_dir():
            missing = [p for p in [o.target.parent, *o.target.parent.parents] if not p.exists()]
            for d in reversed(missing):
                try:
                    d.mkdir()
                except FileExistsError:
                    continue
                except OSError as exc:
                    raise o.error(f"cannot create directory {d} ({_reason(exc)})") from None
                self._made_dirs.append(d)
        self._check_existing(o, o.target)
        try:
            old = os.stat(o.target)
        except OSError:
            old = None
        tmp = _temp_name(o.target)
        o.tmp = tmp  # known before it exists, so that a signal between the two removes it
        try:
            # 0o666 & ~umask, as open() gives a new file; an existing file's mode is set before
            # any data is written.
            fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_CLOEXEC", 0), 0o666)
            try:
                if old is not None:
                    os.fchmod(fd, stat.S_IMODE(old.st_mode) & 0o777)
                    if (old.st_uid, old.st_gid) != (os.geteuid(), os.getegid()):
                        for uid, gid in ((old.st_uid, old.st_gid), (-1, old.st_gid)):
                            try:
                                os.fchown(fd, uid, gid)
                                break
                            except OSError:
                                continue
                _write_all(fd, data)
                os.fsync(fd)
            finally:
                os.close(fd)
        except OSError as exc:
            self._unlink(tmp)
            o.tmp = None
            raise o.error(f"cannot write ({_reason(exc)})") from None
        except BaseException:
            self._unlink(tmp)
            o.tmp = None
            raise
        o.written = True
        if _after_write is not None:
            _after_write(o)

    def _undo(self, done: list[Output], failed: Output, exc: OSError) -> OutputError:
        """Put back the outputs already renamed (from their backups); the error to raise."""
        kept = []
        for o in reversed(done):
            try:
                if o.backup is not None:
                    os.replace(o.backup, o.target)
                    o.backup = None
                else:
                    kept.append(o)
            except OSError:
                kept.append(o)
        self._state = "aborted"
        reason = f"cannot replace it ({_reason(exc)})"
        if kept:
            reason += "; already replaced and not restored: " + ", ".join(str(o.path) for o in reversed(kept))
        else:
            reason += "; no output was changed"
        return failed.error(reason)

    # -- cleaning ------------------------------------------------------------------------------
    @staticmethod
    def _unlink(path) -> None:
        if path is None:
            return
        try:
            os.unlink(path)
        except OSError:
            pass

    @staticmethod
    def _fsync_dir(directory: Path) -> None:
        try:
            fd = os.open(directory, os.O_RDONLY | getattr(os, "O_DIRECTORY", 0))
        except OSError:
            return
        try:
            os.fsync(fd)
        except OSError:
            pass
        finally:
            os.close(fd)

    def _remove_temporaries(self) -> None:
        for o in self._outputs:
            tmp, o.tmp = o.tmp, None
            self._unlink(tmp)
            backup, o.backup = o.backup, None
            self._unlink(backup)

    # -- signals -------------------------------------------------------------------------------
    def _install_handlers(self) -> None:
        if threading.current_thread() is not threading.main_thread():
            return
        for sig in SIGNALS:
            try:
                previous = signal.getsignal(sig)
                if previous is None or previous == signal.SIG_IGN:
                    continue  # set outside Python (cannot be restored) or ignored on purpose
                signal.signal(sig, self._on_signal)
            except (ValueError, OSError):
                continue
            self._previous[sig] = previous

    def _restore_handlers(self) -> None:
        previous, self._previous = self._previous, {}
        for sig, handler in previous.items():
            try:
                signal.signal(sig, handler)
            except (ValueError, OSError):
                pass

    def _on_signal(self, signum, frame) -> None:
        if self._deferring:  # renaming: finish the renames first, then act
            self._pending = signum
            return
        previous = self._previous.get(signum, signal.SIG_DFL)
        self._restore_handlers()  # the handlers before this set's are back while one of them runs
        if callable(previous):
            try:
                previous(signum, frame)  # SIGINT's default raises KeyboardInterrupt
            except BaseException:
                self.abort()
                raise
            if self._state == "open":  # it returned: the program goes on, and so does this set
                self._install_handlers()
            return
        self.abort()
        if previous == signal.SIG_DFL:
            signal.signal(signum, signal.SIG_DFL)
            os.kill(os.getpid(), signum)  # die of the signal, as without this handler
        raise SystemExit(128 + signum)  # (if it was blocked)


def write_file(path, data, kind: str | None = None, what: str = "output") -> None:
    """Write one file under the rules of this module: ``with OutputSet() as o: o.add(...).write(data)``."""
    with OutputSet() as out:
        out.add(path, kind, what).write(data)
