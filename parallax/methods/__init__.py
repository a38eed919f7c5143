"""Built-in parallax methods, one module each; importing this package registers them."""

import importlib

# Each module registers its method with parallax.register on import.
for _module in ("offset", "layered", "exact", "donnelly", "refined"):
    try:
        importlib.import_module(f"{__name__}.{_module}")
    except ModuleNotFoundError as _exc:  # a method still being written: absent, not half-registered
        if _exc.name != f"{__name__}.{_module}":
            raise
