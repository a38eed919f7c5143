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
