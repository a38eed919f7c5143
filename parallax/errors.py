"""Errors of the parallax package: each names the method, the key or the value that was wrong."""

from __future__ import annotations

from raster.text import did_you_mean

__all__ = ["ParallaxError", "UnknownMethodError", "ParameterError", "did_you_mean"]


class ParallaxError(ValueError):
    """Base of the package's input errors (a ValueError, so callers may catch either)."""


class UnknownMethodError(ParallaxError, KeyError):
    """A method name that is not in the registry."""

    def __str__(self) -> str:  # KeyError would quote the message
        return str(self.args[0])


class ParameterError(ParallaxError):
    """An unknown parameter name, or a parameter value of the wrong type or out of range."""
