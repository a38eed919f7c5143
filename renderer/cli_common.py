"""What the command-line modules (:mod:`renderer.cli`, :mod:`renderer.bake`) share: the usage error,
the parser class, the argument types, and the reservation of an output path."""

from __future__ import annotations

import argparse
from pathlib import Path

from raster.outputs import OutputError

__all__ = ["UsageError", "Parser", "positive_int", "key_value", "check_output", "bundled_scenes_dir"]


class UsageError(Exception):
    """Bad input detected by the command line itself (one line, printed on stderr)."""


class Parser(argparse.ArgumentParser):
    """An argparse parser whose errors are one line on stderr and a :class:`UsageError`.  Options must
    be spelt out: an abbreviation (``--meth``) would silently change meaning when an option is added."""

    def __init__(self, *args, **kwargs):
        kwargs.setdefault("allow_abbrev", False)
        super().__init__(*args, **kwargs)

    def error(self, message):
        raise UsageError(f"{self.prog}: {message}")


def bundled_scenes_dir() -> Path:
    """The repository's ``scenes/`` folder (the package is used from a source checkout)."""
    return Path(__file__).resolve().parent.parent / "scenes"


def positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
    if value <= 0:
        raise argparse.ArgumentTypeError(f"{text!r} must be positive")
    return value


def key_value(text: str):
    key, sep, value = text.partition("=")
    if not sep or not key.strip():
        raise argparse.ArgumentTypeError(f"{text!r} is not KEY=VALUE (e.g. materials.bricks.depth=0.05)")
    return key.strip(), value.strip()


def check_output(outputs, path: Path, kind: str, what: str, create_parents: bool = False):
    """Reserve ``path`` as an output of ``kind`` in ``outputs`` (an open
    :class:`raster.outputs.OutputSet`), checked now, before any work; a refused path is a
    :class:`UsageError` (one line naming it).  Returns the :class:`raster.outputs.Output`."""
    try:
        return outputs.add(path, kind, what, create_parents=create_parents)
    except OutputError as exc:
        raise UsageError(str(exc)) from None
