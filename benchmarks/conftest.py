"""Shared set-up of the benchmarks (``benchmarks/`` has no ``__init__.py``).

Puts this folder on ``sys.path`` so benchmark modules can ``import bench_view``.  Fixtures may be
appended below.
"""

import sys
from pathlib import Path

_HERE = str(Path(__file__).resolve().parent)
if _HERE not in sys.path:
    sys.path.insert(0, _HERE)
