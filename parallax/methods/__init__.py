"""Built-in parallax methods, one module each; importing this package registers them."""

# Each module registers its method with parallax.register on import.
from . import donnelly, exact, layered, offset, refined, steep  # noqa: F401
from . import cone, relaxed_cone  # noqa: F401  (cone step mapping, relaxed cone stepping)
