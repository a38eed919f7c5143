"""Strip outputs from notebooks before committing them: ``python notebooks/strip_outputs.py [paths]``.

With no paths, every ``notebooks/*.ipynb``.  Clears each code cell's outputs and execution count and
drops per-run metadata (execution timings, widget state), so the files in git hold only what a
person wrote.  ``--check`` changes nothing and exits with status 1 if any notebook has outputs
(``tests/test_notebooks.py`` asserts the same).
"""

from __future__ import annotations

import sys
from pathlib import Path

import nbformat

HERE = Path(__file__).resolve().parent
#: Notebook-level metadata keys a run may add and a commit should not keep.
RUN_METADATA = ("widgets", "execution")


def has_outputs(nb) -> bool:
    """Whether any code cell holds outputs or an execution count."""
    return any(c.cell_type == "code" and (c.get("outputs") or c.get("execution_count") is not None) for c in nb.cells)


def strip(nb):
    """Clear outputs, execution counts and run metadata in place; return ``nb``."""
    for cell in nb.cells:
        if cell.cell_type == "code":
            cell.outputs = []
            cell.execution_count = None
        for key in RUN_METADATA:
            cell.metadata.pop(key, None)
    for key in RUN_METADATA:
        nb.metadata.pop(key, None)
    return nb


def main(argv: list[str]) -> int:
    check = "--check" in argv
    paths = [Path(a) for a in argv if a != "--check"] or sorted(HERE.glob("*.ipynb"))
    dirty = []
    for path in paths:
        nb = nbformat.read(path, as_version=4)
        if has_outputs(nb):
            dirty.append(path)
            if not check:
                nbformat.write(strip(nb), path)
    for path in dirty:
        print(("has outputs: " if check else "stripped: ") + str(path))
    return 1 if (check and dirty) else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
