"""``notebooks/07_cones.ipynb`` runs top to bottom in a fresh kernel, draws figures, emits no warning
and is stored without outputs (as ``tests/test_notebooks.py`` does for notebooks 01-06)."""

from __future__ import annotations

import os
import time
from pathlib import Path

import pytest

nbformat = pytest.importorskip("nbformat")

ROOT = Path(__file__).resolve().parents[2]
NOTEBOOK = ROOT / "notebooks" / "07_cones.ipynb"
JUPYTER_PATHS = "ignore:Jupyter is migrating its paths to use standard platformdirs:DeprecationWarning"


def test_stored_without_outputs():
    nb = nbformat.read(NOTEBOOK, as_version=4)
    for k, cell in enumerate(nb.cells):
        if cell.cell_type == "code":
            assert cell.get("outputs") == [] and cell.get("execution_count") is None, f"cell {k}"
    assert "07_cones.ipynb" in (ROOT / "notebooks" / "README.md").read_text(encoding="utf-8")


@pytest.mark.slow
@pytest.mark.filterwarnings(JUPYTER_PATHS)
def test_executes_top_to_bottom_in_a_fresh_kernel(monkeypatch, tmp_path):
    from nbclient import NotebookClient

    nb = nbformat.read(NOTEBOOK, as_version=4)
    path = os.pathsep.join([str(ROOT)] + [p for p in os.environ.get("PYTHONPATH", "").split(os.pathsep) if p])
    monkeypatch.setenv("PYTHONPATH", path)
    monkeypatch.setenv("MPLBACKEND", "module://matplotlib_inline.backend_inline")
    monkeypatch.setenv("RASTER_CACHE_DIR", str(tmp_path))
    client = NotebookClient(nb, timeout=120, kernel_name="python3",
                            resources={"metadata": {"path": str(NOTEBOOK.parent)}})
    start = time.perf_counter()
    client.execute()
    seconds = time.perf_counter() - start
    print(f"\n07_cones.ipynb: executed in {seconds:.1f} s")
    assert seconds < 60
    figures = 0
    for k, cell in enumerate(nb.cells):
        for out in cell.get("outputs", []):
            if out.output_type == "stream" and out.name == "stderr":
                assert "Warning" not in out.text, f"cell {k} emitted a warning:\n{out.text}"
            if "image/png" in out.get("data", {}):
                figures += 1
    assert figures >= 2
