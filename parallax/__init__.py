"""Plug-in parallax methods, the distance-map bakers they trace, and their cost counters.

Public API: :class:`HeightField`, :class:`ParallaxMethod`, :class:`TraceResult`, :func:`methods`,
:func:`get`, :func:`register`.  Built-in methods live one per module in :mod:`parallax.methods`.
"""

from .errors import ParallaxError, ParameterError, UnknownMethodError
from .heightfield import HeightField
from .method import ParallaxMethod, RayBuffers, TraceResult
from .registry import get, method_class, methods, register

# Register the built-in methods.  ``from . import methods`` would return the ``methods`` function
# imported above without importing the subpackage, so import it by name; importing it binds the
# attribute ``parallax.methods`` to the subpackage, so re-bind the public function afterwards.
import importlib as _importlib  # noqa: E402

_importlib.import_module(f"{__name__}.methods")
from .registry import methods  # noqa: E402,F811

__all__ = [
    "HeightField",
    "ParallaxMethod",
    "RayBuffers",
    "TraceResult",
    "methods",
    "get",
    "method_class",
    "register",
    "ParallaxError",
    "ParameterError",
    "UnknownMethodError",
]
