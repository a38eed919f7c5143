"""Per-stage times of bench-view frames, as JSON: for comparing two trees in one run.

Run it from each tree in turn (alternating, so that a drifting load hits both alike)::

    cd OTHER_TREE && PYTHONPATH=. python /path/to/benchmarks/frame_stages.py offset,layered,exact

It renders ``scenes/bench.toml`` of the current folder with each method at 1 and 2 threads, two
warm-up frames then 11 timed ones, and prints ``{"method/threads": {stage: median ms}}``.  Only the
timings are kept between frames (holding whole results would measure page faults).  Options::

    --threads 1        only these thread counts (comma-separated; default 1,2)
    --frames 9         timed frames per point (default 11)
    --stat min         the statistic printed: median (default) or min
    --params '{iterations = 16, finish = 0}'
                       a TOML inline table: the bench material's parameters for every method
                       (default: each method's own defaults)

The distance-tracer figures of ``docs/performance.md`` ("Distance maps, fifth session") are
``--threads 1 --frames 9 --stat min``, the builds alternated.
"""

import argparse
import json
import sys

import numpy as np

from renderer.pipeline import Pipeline
from renderer.scene import SceneError, load_scene

STATS = {"median": np.median, "min": np.min}


def main(methods: str, threads=(1, 2), frames: int = 11, stat: str = "median", params: str | None = None) -> dict:
    out = {}
    reduce = STATS[stat]
    for method in methods.split(","):
        if params is None:  # every material the method, at its defaults
            scene = lambda: load_scene("scenes/bench.toml", method=method)  # noqa: E731
        else:
            overrides = [("materials.bricks.method", json.dumps(method)), ("materials.bricks.params", params)]
            scene = lambda: load_scene("scenes/bench.toml", overrides=overrides)  # noqa: E731
        for n in threads:
            pipeline = Pipeline(scene(), num_threads=n)
            pipeline.counting = False  # as ``raster render`` without ``--counters`` (older trees: no effect)
            for _ in range(2):
                pipeline.render()
            timings = [dict(pipeline.render().timings) for _ in range(frames)]
            out[f"{method}/{n}"] = {k: float(reduce([t[k] for t in timings])) for k in timings[0]}
    return out


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("methods", nargs="?", default="offset,layered,exact", help="comma-separated registry names")
    parser.add_argument("--threads", default="1,2", help="comma-separated thread counts")
    parser.add_argument("--frames", type=int, default=11, help="timed frames per point")
    parser.add_argument("--stat", choices=sorted(STATS), default="median")
    parser.add_argument("--params", default=None, help="a TOML inline table of the bench material's parameters")
    a = parser.parse_args()
    if a.frames < 1:
        parser.error(f"--frames must be at least 1, got {a.frames}")
    try:
        counts = tuple(int(x) for x in a.threads.split(","))
    except ValueError:
        parser.error(f"--threads must be comma-separated integers, got {a.threads!r}")
    try:
        print(json.dumps(main(a.methods, counts, a.frames, a.stat, a.params)))
    except (SceneError, ValueError) as e:  # an unknown method, parameters the method refuses
        sys.exit(f"frame_stages.py: {e}")
