"""The one registry of parallax methods: scene files, the CLI and user code all go through it.

>>> import parallax
>>> parallax.methods()                        # doctest: +SKIP
['donnelly', 'exact', 'layered', 'offset', 'refined']
>>> pom = parallax.get("layered", max_layers=32, refine="linear")   # doctest: +SKIP

User code adds a method with the same decorator the built-in ones use::

    @parallax.register("my_method")
    class MyMethod(parallax.ParallaxMethod):
        ...
"""

from __future__ import annotations

from .errors import UnknownMethodError, did_you_mean
from .method import ParallaxMethod

__all__ = ["register", "methods", "get", "method_class"]

_REGISTRY: dict[str, type] = {}


def register(name: str, *, replace: bool = False):
    """Class decorator: add a :class:`~parallax.ParallaxMethod` subclass under ``name``.

    Registering a taken name is an error unless ``replace=True`` (so a typo cannot silently shadow a
    built-in method).
    """
    if not isinstance(name, str) or not name.isidentifier():
        raise ValueError(f"method name must be an identifier-like string, got {name!r}")

    def decorate(cls):
        if not (isinstance(cls, type) and issubclass(cls, ParallaxMethod)):
            raise TypeError(f"register({name!r}): {cls!r} is not a ParallaxMethod subclass")
        if name in _REGISTRY and _REGISTRY[name] is not cls and not replace:
            raise ValueError(f"a parallax method named {name!r} is already registered ({_REGISTRY[name].__module__})")
        cls.name = name
        _REGISTRY[name] = cls
        return cls

    return decorate


def methods() -> list[str]:
    """Names of every registered method, sorted."""
    return sorted(_REGISTRY)


def method_class(name: str) -> type:
    """The class registered under ``name``; an unknown name lists the known ones."""
    try:
        return _REGISTRY[name]
    except (KeyError, TypeError):
        raise UnknownMethodError(
            f"unknown parallax method {name!r}{did_you_mean(name, _REGISTRY)}; known methods: {', '.join(methods())}"
        ) from None


def get(name: str, /, **params):
    """Build the method ``name`` with ``params``; unknown parameters are rejected with the valid ones."""
    return method_class(name).from_params(**params)
