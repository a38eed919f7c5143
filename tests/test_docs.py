"""The documentation's references resolve inside the repository.

Scanned: ``README.md``, ``docs/**/*.md``, ``notebooks/README.md``, the markdown cells of
``notebooks/*.ipynb``, the module docstrings of every tracked ``.py`` file, and the trade-off
report as its generator (``renderer/tradeoff_report.py``) would write it from the stored CSVs.

The rule (:func:`references`), applied to markdown links and to code (inline code spans, fenced
code blocks, reST double-backquoted literals in docstrings):

* a **link** ``[text](target)`` that is not a URL or a bare ``#anchor`` must name a file or folder,
  relative to the document's folder (``#fragment`` ignored);
* a **path** in code — a word that starts with a top-level entry of the repository (``docs/``,
  ``scenes/``, ``parallax/``, ``raster/``, ``renderer/``, ``benchmarks/``, ``tests/``,
  ``notebooks/``, ``README.md``, ``setup.py``, ``pyproject.toml``, ...) and either has a known
  file extension (:data:`EXTENSIONS`) or ends with ``/`` — must be a tracked file or a folder
  holding one, relative to the repository root.  Words like ``parallax/iterations`` (a counter
  name, no extension) are not paths; ``out/bench.json`` or ``bricks.png`` (a user's output) do not
  start with a top-level entry;
* a **bare file name** in code with a source or document extension (:data:`NAMED_EXTENSIONS`:
  ``.py .pyx .pxd .h .md .toml .ipynb``) must be the name of some tracked file (images, CSV,
  JSON and ``.npz`` names are usually a user's outputs and are not checked bare);
* a **test node id** ``FILE.py::name`` (``FILE`` a path, or a bare name that matches exactly one
  tracked file) must name a function or class defined in that file (parametrisation in ``[...]``
  ignored);
* a **section** cited right after a Markdown file — ``docs/conventions.md``, "Distance maps" or
  ``docs/conventions.md`` ("Resource limits") — must be the start of one of that file's headings.

Separately: no document cites an issue tracker by number ("issue 5"), nor the method note that
lived outside the repository; the llvmpipe anchor figures load; the targets the report compares
against are the ones ``docs/performance.md`` states; and the resource limits that
``docs/conventions.md`` lists are the values in ``raster/limits.py``.
"""

from __future__ import annotations

import ast
import json
import re
import subprocess
from functools import lru_cache
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent

#: Extensions that make a word starting with a top-level entry a path.
EXTENSIONS = (".py", ".pyx", ".pxd", ".h", ".md", ".toml", ".png", ".jpg", ".csv", ".ipynb", ".json", ".npz",
              ".info", ".txt", ".in", ".cfg")
#: Extensions that make a bare file name (no folder) a citation of a repository file.
NAMED_EXTENSIONS = (".py", ".pyx", ".pxd", ".h", ".md", ".toml", ".ipynb")

_LINK = re.compile(r"!?\[[^\]\n]*\]\(([^)\s]+)\)")
_FENCE = re.compile(r"^```[^\n]*\n(.*?)^```", re.S | re.M)
_CODE = re.compile(r"``(.+?)``|`([^`\n]+)`")
_NODE = re.compile(r"((?:[\w.-]+/)*[\w.-]+\.py)::([\w:]+)")
_WORD = re.compile(r"[^\s\"'`,;:()\[\]{}<>=|*]+")
_SECTION = re.compile(r"((?:[\w.-]+/)*[\w.-]+\.md)`{1,2}(?:\]\([^)]*\))?(?:,\s*|\s*\(\s*|\s+)\"([^\"\n]+)\"")


@lru_cache(maxsize=None)
def tracked() -> frozenset[str]:
    """The repository's files: what ``git ls-files`` lists (a cited file must be committed)."""
    try:
        out = subprocess.run(["git", "ls-files"], cwd=ROOT, capture_output=True, text=True, check=True).stdout
    except (OSError, subprocess.CalledProcessError):
        pytest.skip("not a git checkout: the repository's file list is unknown")
    return frozenset(out.splitlines())


@lru_cache(maxsize=None)
def folders() -> frozenset[str]:
    return frozenset(str(p) for f in tracked() for p in Path(f).parents if str(p) != ".")


@lru_cache(maxsize=None)
def top_level() -> frozenset[str]:
    return frozenset(f.split("/", 1)[0] for f in tracked())


@lru_cache(maxsize=None)
def basenames() -> dict[str, list[str]]:
    names: dict[str, list[str]] = {}
    for f in sorted(tracked()):
        names.setdefault(f.rsplit("/", 1)[-1], []).append(f)
    return names


def _exists(rel: str) -> bool:
    """``rel`` (from the root) is a committed file, or a folder holding one, and is on disk."""
    rel = rel.rstrip("/")
    return (rel in tracked() or rel in folders()) and (ROOT / rel).exists()


def _normalise(path: Path) -> str | None:
    """``path`` (absolute) relative to the repository root, or None when it leaves it."""
    try:
        return path.resolve().relative_to(ROOT).as_posix()
    except ValueError:
        return None


def _code_spans(text: str, docstring: bool) -> list[str]:
    """The code of ``text``: fenced blocks, then inline spans (reST ``literals`` in docstrings)."""
    spans = [m.group(1) for m in _FENCE.finditer(text)]
    rest = _FENCE.sub("", text)
    for m in _CODE.finditer(rest):
        spans.append(m.group(1) if m.group(1) is not None else ("" if docstring else m.group(2)))
    if docstring:  # indented literal blocks (``::``) hold commands: scan their lines too
        spans += [ln for ln in rest.splitlines() if ln.startswith("    ") and not ln.strip().startswith(("#", ">>>"))]
    return [s for s in spans if s]


def references(text: str, where: Path, docstring: bool = False):
    """Yield ``(kind, reference, problem)`` for every reference of ``text`` that does not resolve.

    ``where`` is the document (links resolve from its folder).  ``kind`` is ``link``, ``path``,
    ``name``, ``node`` or ``section``; see the module docstring for the rule.
    """
    base = where.parent
    for m in _LINK.finditer(text):
        target = m.group(1)
        if re.match(r"[a-z][a-z0-9+.-]*:", target) or target.startswith("#"):
            continue
        target = target.split("#", 1)[0]
        rel = _normalise(base / target)
        if rel is None or not _exists(rel):
            yield "link", target, "does not resolve from " + (_normalise(where) or str(where)) + " (git ls-files)"
    for span in _code_spans(text, docstring):
        for m in _NODE.finditer(span):
            yield from _check_node(m.group(1), m.group(2))
        for word in _WORD.findall(_NODE.sub(" ", span)):
            word = word.rstrip(".")
            if not word or word.startswith("/"):
                continue
            if "/" in word:
                head = word.split("/", 1)[0]
                if head in top_level() and (word.endswith("/") or word.endswith(EXTENSIONS)):
                    if not _exists(word):
                        yield "path", word, "is not a file or folder of the repository (git ls-files)"
            elif word.endswith(NAMED_EXTENSIONS) and re.fullmatch(r"[\w-][\w.-]*", word) and word not in basenames():
                yield "name", word, "is the name of no file of the repository"
    for m in _SECTION.finditer(text):
        yield from _check_section(m.group(1), m.group(2), base)


def _resolve_file(name: str) -> str | None:
    if _exists(name):
        return name
    hits = [f for f in basenames().get(name.rsplit("/", 1)[-1], []) if f.endswith(name)]
    return hits[0] if len(hits) == 1 else None


def _check_node(file: str, name: str):
    rel = _resolve_file(file)
    if rel is None:
        yield "node", f"{file}::{name}", "names no single test file of the repository"
        return
    source = (ROOT / rel).read_text(encoding="utf-8")
    for part in name.split("::"):
        if not re.search(rf"^\s*(?:async\s+)?(?:def|class)\s+{re.escape(part)}\b", source, re.M):
            yield "node", f"{file}::{name}", f"{rel} defines no {part}"


def headings(rel: str) -> list[str]:
    text = _FENCE.sub("", (ROOT / rel).read_text(encoding="utf-8"))
    return [re.sub(r"[`*]", "", m.group(1)).strip().lower() for m in re.finditer(r"^#+\s+(.+)$", text, re.M)]


def _check_section(file: str, section: str, base: Path):
    rel = _resolve_file(file)
    if rel is None:
        rel = _normalise(base / file)
    if rel is None or not _exists(rel):
        return  # reported as a path, name or link
    want = re.sub(r"[`*]", "", section).strip().lower()
    if not any(h.startswith(want) for h in headings(rel)):
        yield "section", f'{file}, "{section}"', f"{rel} has no heading starting so"


# --- the documents -------------------------------------------------------------------------------


def documents():
    """``(label, text, where, docstring)`` for every scanned document."""
    out = []
    for rel in sorted(tracked()):
        path = ROOT / rel
        if rel.endswith(".md") and (rel == "README.md" or rel.startswith("docs/") or rel == "notebooks/README.md"):
            out.append((rel, path.read_text(encoding="utf-8"), path, False))
        elif rel.startswith("notebooks/") and rel.endswith(".ipynb"):
            nb = json.loads(path.read_text(encoding="utf-8"))
            for k, cell in enumerate(nb["cells"]):
                if cell["cell_type"] == "markdown":
                    out.append((f"{rel} cell {k}", "".join(cell["source"]), path, False))
        elif rel.endswith(".py") and path.is_file() and rel != "tests/test_docs.py":  # this one shows examples
            doc = ast.get_docstring(ast.parse(path.read_text(encoding="utf-8")), clean=True)
            if doc:
                out.append((f"{rel} (module docstring)", doc, path, True))
    return out


def test_the_extractor_finds_what_it_should():
    """The rule can fail: a sample with one reference of each kind, half of them wrong."""
    here = ROOT / "docs" / "sample.md"
    sample = (
        "See [the conventions](conventions.md) and [nothing](nowhere.md), [a URL](https://example.org/x.md),\n"
        "`docs/performance.md`, `docs/missing.md`, `parallax/iterations` (a counter), `out/bench.png`,\n"
        "`bricks.png` (a user's output), `heightfield.py`, `no_such_module.py`, `parallax/bakers/`,\n"
        "`parallax/no_folder/`, `tests/test_notebooks.py::test_stored_without_outputs[01_rasterization]`,\n"
        "`test_notebooks.py::test_no_such_test`, `docs/conventions.md`, \"Distance maps\",\n"
        "`docs/conventions.md` (\"No such section\").\n\n"
        "```sh\nraster render scenes/bench.toml -o bench.png && raster render scenes/nope.toml\n```\n"
    )
    found = {(kind, ref) for kind, ref, _ in references(sample, here)}
    assert found == {
        ("link", "nowhere.md"),
        ("path", "docs/missing.md"),
        ("name", "no_such_module.py"),
        ("path", "parallax/no_folder/"),
        ("node", "test_notebooks.py::test_no_such_test"),
        ("section", 'docs/conventions.md, "No such section"'),
        ("path", "scenes/nope.toml"),
    }
    doc = ("Read ``docs/nothing.md`` and ``raster/limits.py``; the counter ``raster/fragments``; layout\n"
           "(``docs/conventions.md`` \"Distance maps\"), not ``docs/conventions.md`` \"Nowhere\".\n\n"
           "    python -m pytest benchmarks/nope.py\n")
    assert {ref for _, ref, _ in references(doc, ROOT / "raster" / "x.py", docstring=True)} == {
        "docs/nothing.md", "benchmarks/nope.py", 'docs/conventions.md, "Nowhere"'}


def test_documents_are_found():
    labels = [label for label, *_ in documents()]
    assert "README.md" in labels and "docs/conventions.md" in labels and "docs/performance.md" in labels
    assert any(label.startswith("notebooks/04_donnelly.ipynb cell") for label in labels)
    assert any(label.startswith("parallax/method.py") for label in labels)


def _report_markdown() -> str:
    """The trade-off report as the generator writes it from the stored CSVs (without writing it)."""
    from renderer import tradeoff, tradeoff_report

    per_scene = []
    for path, _, _ in tradeoff_report.REPORT_SCENES:
        stem = Path(path).stem
        csv = ROOT / "docs" / "tradeoff" / f"{stem}.csv"
        if csv.exists():
            per_scene.append((Path(path).name, tradeoff.read_csv(csv), "info"))
    meta = {"date": "today", "commit": "abc", "machine": "m", "load_before": "0", "load_after": "0", "seconds": 60.0}
    return tradeoff_report.build_markdown(per_scene, meta)


def test_every_reference_resolves():
    problems = [f"{label}: {kind} {ref!r} {why}" for label, text, where, doc in documents()
                for kind, ref, why in references(text, where, doc)]
    problems += [f"generated docs/tradeoff.md: {kind} {ref!r} {why}"
                 for kind, ref, why in references(_report_markdown(), ROOT / "docs" / "tradeoff.md")]
    assert not problems, "\n".join(problems)


_TRACKER = re.compile(r"\bissues?\s+#?\d+|\bissue\s+\d+'s|\bmethod\.md\b|\bthe method note\b", re.I)


def test_no_reference_outside_the_repository():
    """No tracker issue numbers and no method note that lived outside the repository (the
    generated ``docs/tradeoff.md`` is checked as the generator would write it now)."""
    problems = [f"{label}: {m.group(0)!r}" for label, text, _, _ in documents() if label != "docs/tradeoff.md"
                for m in _TRACKER.finditer(text)]
    problems += [f"generated docs/tradeoff.md: {m.group(0)!r}" for m in _TRACKER.finditer(_report_markdown())]
    assert not problems, "\n".join(problems)


def test_llvmpipe_anchors_load_with_their_provenance():
    from renderer import tradeoff_report

    anchors = tradeoff_report.llvmpipe_anchors()
    assert {"offset-limited", "pom-32", "donnelly-16", "reference-1024"} <= set(anchors["figures"])
    for key in ("renderer", "threads", "view", "height_map", "depth", "angle_deg", "timing", "date", "machine",
                "sources"):
        assert anchors["provenance"][key], key
    assert anchors["figures"]["offset-limited"]["ms_per_frame"] == 8.7


def test_the_report_compares_against_the_stated_targets():
    from renderer import tradeoff_report

    targets = tradeoff_report.targets()
    for label, _, target_key, anchor_key in tradeoff_report.TARGET_ROWS:
        assert target_key in targets, f"{label}: no target {target_key!r} in docs/performance.md"
        assert anchor_key is None or anchor_key in tradeoff_report.llvmpipe_anchors()["figures"], label
    assert targets["raster-frame"] == 8 and targets["exact"] == 150 and targets["donnelly-16"] == 45


def test_the_listed_resource_limits_are_the_code_s():
    import raster.limits as limits

    text = (ROOT / "docs" / "conventions.md").read_text(encoding="utf-8")
    section = text.split("## Resource limits", 1)[1].split("\n## ", 1)[0]
    rows = re.findall(r"^\| `(\w+)` \| `([^`]+)` \|", section, re.M)
    assert rows, "docs/conventions.md lists no resource limit"
    listed = {}
    for name, value in rows:
        assert re.fullmatch(r"[\d\s<*e.+-]+", value), value
        listed[name] = eval(value, {"__builtins__": {}})  # digits and << only (checked above)
    wanted = {n for n in limits.__all__ if n.isupper()}
    assert set(listed) == wanted, f"listed and raster/limits.py differ in {sorted(set(listed) ^ wanted)}"
    for name, value in listed.items():
        assert getattr(limits, name) == value, f"{name}: docs say {value}, raster/limits.py {getattr(limits, name)}"
