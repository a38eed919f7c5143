"""The bench view, defined once for every benchmark (and the ray-level tests that want real rays).

1280 x 720 pixels, 30 degrees vertical field of view, the camera 60 degrees from the plane's normal,
looking at the centre of a square plane (``Mesh.plane(size=1)``: z = 0, facing +z, uv (0, 0) at
the corner (-0.5, +0.5), u along +x, v along -y) from the distance at which the plane exactly fills
the screen's width at the depth of its centre.  The plane then covers 76.9 % of the screen (709k
fragments), as in the llvmpipe anchor figures (``docs/anchors/llvmpipe.toml``).  One tile of the
1024^2 Bricks076C texture spans the plane: about one texel per pixel at the centre.
"""

from __future__ import annotations

import math
import tomllib
from pathlib import Path

import numpy as np

import parallax
from parallax.heightfield import load_height_image
from renderer.pipeline import Pipeline
from renderer.scene import load_scene

WIDTH, HEIGHT = 1280, 720
FOV_Y_DEG = 30.0
TILT_DEG = 60.0
PLANE_SIZE = 1.0
DEPTH = 0.08
ROOT = Path(__file__).resolve().parent.parent
BRICKS_HEIGHT = ROOT / "scenes" / "textures" / "bricks_ambientcg" / "Bricks076C_height.png"
BRICKS_ALBEDO = ROOT / "scenes" / "textures" / "bricks_ambientcg" / "Bricks076C_diffuse.png"
TEXTURES = ROOT / "scenes" / "textures"
#: name -> (file, invert): every bundled height map, from scenes/textures/height_maps.toml.
HEIGHT_MAPS = {name: (entry["file"], entry["invert"])
               for name, entry in tomllib.loads((TEXTURES / "height_maps.toml").read_text()).items()}
#: Texels a side of a height map in a smoke run (``--benchmark-disable``).
SMOKE_TEXELS = 64


def load_heights(path, invert: bool = False, smoke: bool = False):
    """A height image's heights in ``[0, 1]``; for a smoke run box-averaged down to
    ``SMOKE_TEXELS`` a side (so that no full-resolution map is baked in CI)."""
    h = load_height_image(path, invert=invert)
    if not smoke:
        return h
    n = SMOKE_TEXELS
    fy, fx = h.shape[0] // n, h.shape[1] // n
    return h[: fy * n, : fx * n].reshape(n, fy, n, fx).mean(axis=(1, 3))


def camera_distance() -> float:
    """Eye-to-centre distance at which the plane's width fills the screen at the centre's depth."""
    aspect = WIDTH / HEIGHT
    return (PLANE_SIZE / 2) / (math.tan(math.radians(FOV_Y_DEG) / 2) * aspect)


def eye_target_up():
    """Camera look-at of the bench view (world units)."""
    d = camera_distance()
    tilt = math.radians(TILT_DEG)
    eye = np.array([0.0, -d * math.sin(tilt), d * math.cos(tilt)])
    return eye, np.zeros(3), np.array([0.0, 0.0, 1.0])


def bench_rays(n: int | None = 100_000, seed: int = 0):
    """``(uv0, view)`` of the bench view's fragments, analytically (ray-plane intersection).

    ``uv0`` (N, 2) and tangent-space ``view`` (N, 3, unit, eye -> fragment) float64, in screen order.
    With ``n`` set, an evenly spaced subset of ``n`` fragments (still in screen order).
    """
    eye, target, up = eye_target_up()
    forward = target - eye
    forward /= np.linalg.norm(forward)
    right = np.cross(forward, up)
    right /= np.linalg.norm(right)
    true_up = np.cross(right, forward)
    tan_half = math.tan(math.radians(FOV_Y_DEG) / 2)
    aspect = WIDTH / HEIGHT
    xs = ((np.arange(WIDTH) + 0.5) / WIDTH * 2 - 1) * tan_half * aspect
    ys = (1 - (np.arange(HEIGHT) + 0.5) / HEIGHT * 2) * tan_half
    X, Y = np.meshgrid(xs, ys)
    d = forward[None, None, :] + X[..., None] * right + Y[..., None] * true_up
    t = -eye[2] / d[..., 2]
    p = eye + t[..., None] * d
    inside = (t > 0) & (np.abs(p[..., 0]) < PLANE_SIZE / 2) & (np.abs(p[..., 1]) < PLANE_SIZE / 2)
    p = p[inside]
    d = d[inside]
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    uv0 = np.column_stack([p[:, 0] / PLANE_SIZE + 0.5, 0.5 - p[:, 1] / PLANE_SIZE])
    # Tangent frame of the plane: T = dP/du = +x, B = dP/dv = -y, N = +z.
    view = np.column_stack([d[:, 0], -d[:, 1], d[:, 2]])
    if n is not None and n < uv0.shape[0]:
        idx = np.linspace(0, uv0.shape[0] - 1, n).astype(np.int64)
        uv0, view = uv0[idx], view[idx]
    return np.ascontiguousarray(uv0), np.ascontiguousarray(view)


#: The frame size of a smoke run's scene renders (``--set`` overrides).
SMOKE_SIZE = [("output.width", "160"), ("output.height", "90")]


def scene_pipeline(path, method: str, threads: int, smoke: bool):
    """A pipeline for the scene file ``path`` with every material's method replaced by ``method``
    (its defaults, as ``raster render --method``); a smoke run renders at :data:`SMOKE_SIZE` with
    the method's ``smoke_params`` (small bakes instead of full-resolution maps)."""
    pipeline = Pipeline(load_scene(path, overrides=SMOKE_SIZE if smoke else (), method=method), num_threads=threads)
    smoke_params = parallax.method_class(method).smoke_params
    if smoke and smoke_params:
        for res in pipeline.materials:
            if res.method is not None:
                res.method = parallax.get(method, **smoke_params)
    return pipeline
