"""The newcomer's path of ``docs/adding_a_method.md``, on a copy of the repository: copy the template
method to a new file, add its registry line, and the new method appears in ``raster methods``,
``raster compare``, ``raster tradeoff`` and the benchmarks, with no other edit."""

import csv
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

pytestmark = pytest.mark.slow  # runs the commands on a copy of the repository

ROOT = Path(__file__).resolve().parent.parent
TEX = ROOT / "scenes" / "textures" / "bricks_ambientcg"
SCENE = f"""format = 1
[output]
width = 48
height = 32
[camera]
eye = [0.0, -1.2, 1.0]
[materials.m]
albedo = "{TEX / 'Bricks076C_diffuse.png'}"
height = "{TEX / 'Bricks076C_height.png'}"
depth = 0.05
[[objects]]
shape = "plane"
material = "m"
"""


@pytest.fixture(scope="module")
def newcomer_repo(tmp_path_factory):
    """A copy of the packages (with their built kernels), the benchmarks and the project file, in
    which the template was copied to ``newcomer.py`` and registered: the two steps of the page."""
    root = tmp_path_factory.mktemp("repo")
    ignore = shutil.ignore_patterns("__pycache__", "build", "*.c", "*.html")
    for name in ("raster", "parallax", "renderer", "benchmarks"):
        shutil.copytree(ROOT / name, root / name, ignore=ignore)
    shutil.copy(ROOT / "pyproject.toml", root / "pyproject.toml")
    (root / "scenes").symlink_to(ROOT / "scenes")
    template = (root / "parallax" / "methods" / "steep.py").read_text()
    new = (template.replace('@register("steep")', '@register("newcomer")')
           .replace("SteepParallax", "NewcomerParallax")
           .replace('display_name = "steep parallax (NumPy template)"', 'display_name = "a newcomer\'s method"'))
    assert new.count("newcomer") >= 1 and "NewcomerParallax" in new
    (root / "parallax" / "methods" / "newcomer.py").write_text(new)
    init = root / "parallax" / "methods" / "__init__.py"
    init.write_text(init.read_text() + "from . import newcomer  # noqa: E402,F401  (the registry line)\n")
    (root / "scene.toml").write_text(SCENE)
    return root


def _run(root, *args, timeout=600):
    env = dict(os.environ, PYTHONPATH=str(root), OPENBLAS_NUM_THREADS="1")
    return subprocess.run([sys.executable, *args], cwd=root, env=env, capture_output=True, text=True, timeout=timeout)


def test_the_copy_runs_its_own_code(newcomer_repo):
    out = _run(newcomer_repo, "-c", "import parallax; print(parallax.__file__)")
    assert out.returncode == 0 and out.stdout.strip().startswith(str(newcomer_repo)), out.stdout + out.stderr


def test_the_new_method_is_in_the_index(newcomer_repo):
    out = _run(newcomer_repo, "-m", "renderer", "methods")
    assert out.returncode == 0, out.stderr
    assert "newcomer: a newcomer's method" in out.stdout
    assert "parameters  layers=16" in out.stdout.split("newcomer:")[1]


def test_the_new_method_is_compared(newcomer_repo, tmp_path):
    out = _run(newcomer_repo, "-m", "renderer", "compare", "scene.toml", "-o", str(tmp_path / "c.png"),
               "--methods", "newcomer")
    assert out.returncode == 0, out.stderr
    assert out.stdout.startswith("newcomer ") and (tmp_path / "c.png").stat().st_size > 0


def test_the_new_method_is_swept(newcomer_repo, tmp_path):
    out = _run(newcomer_repo, "-m", "renderer", "tradeoff", "scene.toml", "-o", str(tmp_path / "t"),
               "--methods", "newcomer", "--quick", "--repeat", "1")
    assert out.returncode == 0, out.stderr
    with open(tmp_path / "t" / "tradeoff.csv") as f:
        rows = [r for r in csv.DictReader(f) if r["method"] == "newcomer"]
    assert [(r["knob"], float(r["value"])) for r in rows] == [("layers", 4.0), ("layers", 32.0)]


def test_the_new_method_is_benchmarked(newcomer_repo):
    out = _run(newcomer_repo, "-m", "pytest", "-q", "-p", "no:cacheprovider", "benchmarks/test_scenes_bench.py",
               "-k", "newcomer")
    assert out.returncode == 0, out.stdout[-2000:] + out.stderr[-2000:]
    scenes = len(list((ROOT / "scenes").glob("*.toml")))
    assert f"{scenes} passed" in out.stdout  # one smoke benchmark per bundled scene
