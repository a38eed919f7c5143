"""Every registered method's docstring shows a scene snippet that the real scene reader accepts, and
that selects that method with the parameters it shows."""

import re
import sys
import tomllib
from pathlib import Path

import pytest

import parallax
from renderer.scene import parse_scene

SCENES = Path(__file__).resolve().parents[2] / "scenes"

SCENE = """format = 1
[camera]
eye = [0.0, -1.2, 1.0]
[[objects]]
shape = "plane"
material = "{material}"
"""


def snippet(name: str) -> str:
    """The indented block after "Example scene snippet ...::" in the method module's docstring."""
    doc = sys.modules[parallax.method_class(name).__module__].__doc__ or ""
    m = re.search(r"Example scene snippet[^\n]*::\n\n((?:    .*\n|\n)+)", doc)
    assert m, f"{name}: no 'Example scene snippet ...::' block in its module docstring"
    return "\n".join(line[4:] for line in m.group(1).rstrip().splitlines()) + "\n"


def test_the_snippet_reader_finds_a_block():
    assert snippet("offset").startswith("[materials.bricks]\n")


@pytest.mark.parametrize("name", parallax.methods())
def test_the_docstring_snippet_is_a_valid_scene(name):
    text = snippet(name)
    material = re.search(r"^\[materials\.(\w+)\]", text, flags=re.M).group(1)
    scene = parse_scene(SCENE.format(material=material) + text, file=f"{name} docstring", base=SCENES)
    spec = scene.materials[material].method
    assert spec is not None and spec.name == name
    shown = tomllib.loads(text)["materials"][material].get("params", {})
    assert spec.params == shown  # the parameters the snippet shows, accepted as given
    parallax.get(spec.name, **spec.params)
