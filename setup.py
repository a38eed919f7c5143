"""Build the Cython kernels of `raster` and `parallax`.

Build switches (environment variables, read at build time):

``RASTER_ARCH``
    ``native`` (default for a local build: ``-march=native``, the kernels use the build machine's
    widest vector unit), ``avx2`` (``-mavx2 -mfma``) or ``portable`` (baseline x86-64 / the
    compiler's default target; use this for wheels that run on other machines).
``RASTER_OPENMP``
    ``auto`` (default: use OpenMP when the compiler accepts ``-fopenmp``), ``0`` (serial build:
    ``prange`` runs on one thread, every result is the same).
``RASTER_BUILD_ONLY``
    Comma-separated module-name prefixes; only matching extensions are built. A convenience for
    developers who rebuild one kernel while another is being edited.
"""

import glob
import os
import shutil
import subprocess
import sys
import sysconfig
import tempfile

import numpy
from Cython.Build import cythonize
from setuptools import Extension, setup

HERE = os.path.dirname(os.path.abspath(__file__))


def _compiler_accepts(flags):
    """True when the C compiler builds and links a small OpenMP/vector program with ``flags``."""
    cc = os.environ.get("CC") or sysconfig.get_config_var("CC") or "cc"
    cc = cc.split()
    source = "#include <stdio.h>\nint main(void){\n#ifdef _OPENMP\n#pragma omp parallel\n#endif\n{}\nreturn 0;}\n"
    tmp = tempfile.mkdtemp()
    try:
        path = os.path.join(tmp, "probe.c")
        with open(path, "w") as f:
            f.write(source)
        cmd = cc + flags + [path, "-o", os.path.join(tmp, "probe")]
        return subprocess.run(cmd, capture_output=True).returncode == 0
    except OSError:
        return False
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


#: Kernels measured faster with 512-bit vectors where the target has them (gcc otherwise prefers
#: 256-bit ones on AVX-512 machines): the ray tracers' tile loops, whose gathers and selects fill the
#: wider registers, and the frame's streaming kernels (rasterizer, texture sampling and encoding,
#: offset), whose per-fragment loops are as wide as the data.  Measured on the bench view
#: (docs/performance.md, "Distance maps, fourth session: bin bakes and wider vectors" and "Whole
#: frames, fifth session"); a kernel joins this list when a measurement shows it gains.  The flag only
#: changes how many elements one instruction handles, never an operation's rounding.
WIDE_VECTOR_MODULES = ("parallax.methods._distance_trace", "parallax.methods._cone_trace", "raster._raster",
                       "raster._texture", "parallax.methods._offset", "parallax.methods._layered")
WIDE_VECTOR_FLAGS = ["-mprefer-vector-width=512"]


def _flags():
    compile_args = ["-O3", "-fno-math-errno", "-fno-trapping-math"]
    link_args = []
    arch = os.environ.get("RASTER_ARCH", "native")
    arch_flags = {"native": ["-march=native"], "avx2": ["-mavx2", "-mfma"], "portable": []}
    if arch not in arch_flags:
        sys.exit(f"setup.py: RASTER_ARCH={arch!r} is not one of {sorted(arch_flags)}")
    if arch_flags[arch] and _compiler_accepts(arch_flags[arch]):
        compile_args += arch_flags[arch]
    wide = arch == "native" and _compiler_accepts(arch_flags[arch] + WIDE_VECTOR_FLAGS)
    openmp = os.environ.get("RASTER_OPENMP", "auto")
    if openmp not in ("auto", "0"):
        sys.exit(f"setup.py: RASTER_OPENMP={openmp!r} is not 'auto' or '0'")
    if openmp == "auto" and _compiler_accepts(["-fopenmp"]):
        compile_args.append("-fopenmp")
        link_args.append("-fopenmp")
    return compile_args, link_args, wide


def _extensions():
    compile_args, link_args, wide = _flags()
    only = [p for p in os.environ.get("RASTER_BUILD_ONLY", "").split(",") if p]
    extensions = []
    for pyx in sorted(glob.glob("raster/**/*.pyx", recursive=True) + glob.glob("parallax/**/*.pyx", recursive=True)):
        module = pyx[:-4].replace(os.sep, ".")
        if only and not any(module.startswith(p) for p in only):
            continue
        extensions.append(
            Extension(
                module,
                [pyx],
                include_dirs=[numpy.get_include(), HERE],
                depends=sorted(glob.glob(os.path.join(os.path.dirname(pyx), "*.h"))),  # rebuild on header edits
                define_macros=[("NPY_NO_DEPRECATED_API", "NPY_1_7_API_VERSION")],
                extra_compile_args=compile_args + (WIDE_VECTOR_FLAGS if wide and module in WIDE_VECTOR_MODULES else []),
                extra_link_args=link_args,
            )
        )
    return extensions


setup(
    ext_modules=cythonize(
        _extensions(),
        language_level=3,
        compiler_directives={
            "boundscheck": False,
            "wraparound": False,
            "cdivision": True,
            "initializedcheck": False,
            "nonecheck": False,
            "embedsignature": True,
        },
        annotate=bool(os.environ.get("RASTER_ANNOTATE")),
    ),
    zip_safe=False,
)
