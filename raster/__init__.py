"""A reference software scanline rasterizer for parallax-mapping research and teaching."""

import os as _os

__version__ = "0.1.0"

# OpenMP threads spin at the end of each parallel loop before they sleep.  libgomp's default spin
# (300,000 polls) starved the partner thread on a shared machine (a 2-thread frame measured 5x
# slower than 1 thread under load), while never spinning (OMP_WAIT_POLICY=passive) costs a ~0.1 ms
# wake-up per loop, ~1 ms a frame.  A short spin keeps the threads warm between the back-to-back
# loops of one frame and yields the core soon after.  Only a default, set before the first kernel
# module loads libgomp; OMP_WAIT_POLICY or GOMP_SPINCOUNT in the environment take precedence.
if "OMP_WAIT_POLICY" not in _os.environ and "GOMP_SPINCOUNT" not in _os.environ:
    _os.environ["GOMP_SPINCOUNT"] = "20000"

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
