"""Shared set-up of the benchmarks (``benchmarks/`` has no ``__init__.py``).

Puts this folder on ``sys.path`` so benchmark modules can ``import bench_view``.  Fixtures may be
appended below.
"""

import sys
from pathlib import Path

_HERE = str(Path(__file__).resolve().parent)
if _HERE not in sys.path:
    sys.path.insert(0, _HERE)

import pytest  # noqa: E402


@pytest.fixture(scope="session")
def smoke(request) -> bool:
    """A smoke run: the configured ``--benchmark-disable`` without ``--benchmark-enable`` (each
    benchmark then runs once, small, so that the whole suite stays fast in CI)."""
    return bool(request.config.getoption("benchmark_disable") and not request.config.getoption("benchmark_enable"))
