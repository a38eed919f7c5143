"""Hundreds of generated hostile command lines (see ``hostile_corpus.py``): no crash, no traceback,
no hang, no warning, one line for bad input, nothing changed on failure, no temporaries left, and the
runner's memory within the budget.  A larger, fresh corpus: ``python tests/renderer/hostile_corpus.py``.
"""

import pytest

import hostile_corpus
from raster import limits

pytestmark = pytest.mark.slow  # 500 command lines in a subprocess

CASES = 500
SEED = 20261216


def test_the_hostile_corpus_meets_the_contract(tmp_path, monkeypatch):
    monkeypatch.setenv("RASTER_CACHE_DIR", str(tmp_path / "cache"))
    monkeypatch.setenv("OPENBLAS_NUM_THREADS", "1")
    cases = hostile_corpus.generate(CASES, SEED, tmp_path)
    assert len(cases) == CASES
    results = hostile_corpus.run_corpus(cases, tmp_path, timeout=hostile_corpus.CASE_SECONDS * 4 + CASES * 3)
    summary = hostile_corpus.summarise(results)
    assert not any(r["problems"] for r in results), summary
    codes = {r["rc"] for r in results}
    # The corpus is only worth running if it reaches both outcomes: valid renders and refusals.
    assert codes == {0, 2}, summary
    assert max(r["maxrss_kib"] for r in results) * 1024 < limits.MEMORY_BUDGET_BYTES, summary
