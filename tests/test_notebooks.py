"""The teaching notebooks (``notebooks/*.ipynb``) run top to bottom, and are stored without outputs.

Each notebook is executed in a fresh kernel with nbclient, cell timeout 120 s (a hang guard only:
each notebook's wall time is printed here — run ``pytest -s`` to see it — against the notebook
target of ``docs/performance.md``, "Targets", but not asserted, since wall time depends on the
machine).  The kernel starts in
``notebooks/`` with the repository root on ``PYTHONPATH``, so ``import raster, parallax`` works
with or without an editable install, and bakes go to the test run's private cache (conftest sets
``RASTER_CACHE_DIR``, which the kernel inherits).
"""

from __future__ import annotations

import os
import time
from pathlib import Path

import pytest

pytestmark = pytest.mark.slow  # executes every notebook

ROOT = Path(__file__).resolve().parent.parent
NOTEBOOKS = ROOT / "notebooks"
EXPECTED = [
    "01_rasterization",
    "02_offset_limited",
    "03_layered",
    "04_donnelly",
    "05_refined",
    "06_accuracy_vs_time",
    "07_cones",
]
CELL_TIMEOUT = 120

nbformat = pytest.importorskip("nbformat")

# jupyter_core warns at import time that its config paths will move to platformdirs; that is
# Jupyter's business, not ours.  Narrowly filtered, by category and message.
JUPYTER_PATHS = "ignore:Jupyter is migrating its paths to use standard platformdirs:DeprecationWarning"


def _notebook(name: str) -> Path:
    return NOTEBOOKS / f"{name}.ipynb"


def test_every_notebook_exists_and_is_linked_from_the_readmes():
    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    index = (NOTEBOOKS / "README.md").read_text(encoding="utf-8")
    for name in EXPECTED:
        assert _notebook(name).is_file(), f"missing notebook {name}.ipynb"
        assert f"{name}.ipynb" in readme, f"README.md does not link {name}.ipynb"
        assert f"{name}.ipynb" in index, f"notebooks/README.md does not list {name}.ipynb"


@pytest.mark.parametrize("name", EXPECTED)
def test_stored_without_outputs(name):
    nb = nbformat.read(_notebook(name), as_version=4)
    for k, cell in enumerate(nb.cells):
        if cell.cell_type != "code":
            continue
        assert cell.get("outputs") == [], f"{name}: cell {k} has stored outputs (run notebooks/strip_outputs.py)"
        assert cell.get("execution_count") is None, f"{name}: cell {k} has an execution count (run notebooks/strip_outputs.py)"


@pytest.mark.slow
@pytest.mark.filterwarnings(JUPYTER_PATHS)
@pytest.mark.parametrize("name", EXPECTED)
def test_executes_top_to_bottom_in_a_fresh_kernel(name, monkeypatch):
    from nbclient import NotebookClient

    nb = nbformat.read(_notebook(name), as_version=4)
    path = os.pathsep.join([str(ROOT)] + [p for p in os.environ.get("PYTHONPATH", "").split(os.pathsep) if p])
    monkeypatch.setenv("PYTHONPATH", path)
    monkeypatch.setenv("MPLBACKEND", "module://matplotlib_inline.backend_inline")
    client = NotebookClient(
        nb,
        timeout=CELL_TIMEOUT,
        kernel_name="python3",
        resources={"metadata": {"path": str(NOTEBOOKS)}},
    )
    start = time.perf_counter()
    client.execute()
    seconds = time.perf_counter() - start
    print(f"\n{name}.ipynb: executed in {seconds:.1f} s")
    figures = 0
    for k, cell in enumerate(nb.cells):
        for out in cell.get("outputs", []):
            if out.output_type == "stream" and out.name == "stderr":
                assert "Warning" not in out.text, f"{name}: cell {k} emitted a warning:\n{out.text}"
            if "image/png" in out.get("data", {}):
                figures += 1
    assert figures >= 1, f"{name}: no figure was drawn"
