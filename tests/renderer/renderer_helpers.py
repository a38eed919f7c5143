"""Constants and scene text shared by the renderer tests (imported by name: tests have no packages)."""

from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
SCENES = ROOT / "scenes"
BUNDLED = sorted(SCENES.glob("*.toml"))

MINIMAL = """format = 1
description = "test"
[output]
width = 48
height = 32
[camera]
eye = [0.0, -1.2, 1.0]
[materials.m]
albedo = "{albedo}"
height = "{height}"
depth = 0.05
method = "layered"
[[objects]]
shape = "plane"
material = "m"
"""


def tiny_bench_scene(albedo: str, height: str, method: str | None = None) -> str:
    """Scene text: the bench view's camera (60° from the normal) on one plane, a 64 x 36 frame, so
    that a trade-off sweep of it takes seconds; ``method``: the material's, else the default."""
    method_line = f'method = "{method}"\n' if method else ""
    return f"""format = 1
description = "the bench view's camera on a small height map"
[output]
width = 64
height = 36
[camera]
eye = [0.0, -0.9090142896287468, 0.5248196448143735]
fov_y = 30.0
[materials.m]
albedo = "{albedo}"
height = "{height}"
depth = 0.08
{method_line}[[objects]]
shape = "plane"
material = "m"
"""
