"""A reference software scanline rasterizer for parallax-mapping research and teaching."""

import os as _os

__version__ = "0.1.0"

# OpenMP threads that spin at the end of each parallel loop starve their partner when the machine
# is shared (a 2-thread frame measured 5x slower than 1 thread under load); sleeping costs a few
# microseconds per loop instead.  Only a default: set OMP_WAIT_POLICY=active to override.  It must
# be set before the first kernel module loads libgomp.
_os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

from .counters import Counters, declare_counter, declared_counters  # noqa: E402
from .fragments import ATTRIBUTES, Fragments  # noqa: E402
from .threads import resolve_threads  # noqa: E402

__all__ = ["__version__", "Counters", "declare_counter", "declared_counters", "Fragments", "ATTRIBUTES", "resolve_threads"]

from .camera import Camera  # noqa: E402
from .mesh import Mesh, MeshError  # noqa: E402
from .rasterizer import rasterize  # noqa: E402
from . import transform  # noqa: E402

__all__ += ["Camera", "Mesh", "MeshError", "rasterize", "transform"]

from .texture import Texture  # noqa: E402
from .shading import DirectionalLight, albedo_to_srgb8, compose, encode_srgb8, shade, to_srgb8  # noqa: E402
from .io import write_png  # noqa: E402

__all__ += ["Texture", "DirectionalLight", "albedo_to_srgb8", "shade", "compose", "encode_srgb8", "to_srgb8", "write_png"]
