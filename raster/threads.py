"""Thread count for the parallel kernels."""

from __future__ import annotations

import os

__all__ = ["resolve_threads"]


def resolve_threads(num_threads: int | None = None) -> int:
    """``num_threads`` if given, else ``$RASTER_NUM_THREADS``, else the number of usable cores.

    Every kernel gives identical results for any thread count; this only sets the speed.
    """
    if num_threads is None:
        env = os.environ.get("RASTER_NUM_THREADS")
        if env:
            try:
                num_threads = int(env)
            except ValueError:
                raise ValueError(f"RASTER_NUM_THREADS={env!r} is not an integer") from None
        else:
            try:
                num_threads = len(os.sched_getaffinity(0))
            except AttributeError:  # not Linux
                num_threads = os.cpu_count() or 1
    if isinstance(num_threads, bool) or not isinstance(num_threads, (int,)) and not hasattr(num_threads, "__index__"):
        raise TypeError(f"num_threads must be an integer, got {num_threads!r}")
    num_threads = int(num_threads)
    if num_threads < 1 or num_threads > 1024:
        raise ValueError(f"num_threads must be between 1 and 1024, got {num_threads}")
    return num_threads
