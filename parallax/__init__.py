"""Plug-in parallax methods, the distance-map bakers they trace, and their cost counters.

Public API: :class:`HeightField`, :class:`ParallaxMethod`, :class:`TraceResult`, :func:`methods`,
:func:`get`, :func:`register`.  Built-in methods live one per module in :mod:`parallax.methods`.
"""

from .errors import ParallaxError, ParameterError, UnknownMethodError
from .heightfield import HeightField
from .method import ParallaxMethod, RayBuffers, TraceResult
from .registry import get, method_class, methods, register

from . import methods as _builtin_methods  # noqa: E402,F401  (registers the built-in methods)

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
