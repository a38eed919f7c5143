"""Per-stage medians of bench-view frames, as JSON: for comparing two trees in one run.

Run it from each tree in turn (alternating, so that a drifting load hits both alike)::

    cd OTHER_TREE && PYTHONPATH=. python /path/to/benchmarks/frame_stages.py offset,layered,exact

It renders ``scenes/bench.toml`` of the current folder with each method at 1 and 2 threads, two
warm-up frames then 11 timed ones, and prints ``{"method/threads": {stage: median ms}}``.  Only the
timings are kept between frames (holding whole results would measure page faults).
"""

import json
import sys

import numpy as np

from renderer.pipeline import Pipeline
from renderer.scene import load_scene


def main(methods: str) -> dict:
    out = {}
    for method in methods.split(","):
        for threads in (1, 2):
            pipeline = Pipeline(load_scene("scenes/bench.toml", method=method), num_threads=threads)
            pipeline.counting = False  # as ``raster render`` without ``--counters`` (older trees: no effect)
            for _ in range(2):
                pipeline.render()
            timings = [dict(pipeline.render().timings) for _ in range(11)]
            out[f"{method}/{threads}"] = {k: float(np.median([t[k] for t in timings])) for k in timings[0]}
    return out


if __name__ == "__main__":
    print(json.dumps(main(sys.argv[1] if len(sys.argv) > 1 else "offset,layered,exact")))
