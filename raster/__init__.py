"""A reference software scanline rasterizer for parallax-mapping research and teaching."""

__version__ = "0.1.0"

from .counters import Counters, declare_counter, declared_counters  # noqa: E402
from .fragments import ATTRIBUTES, Fragments  # noqa: E402
from .threads import resolve_threads  # noqa: E402

__all__ = ["__version__", "Counters", "declare_counter", "declared_counters", "Fragments", "ATTRIBUTES", "resolve_threads"]
