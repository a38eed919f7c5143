"""4x4 affine model transforms (column vectors: ``p' = M @ p``); angles in degrees."""

from __future__ import annotations

import math

import numpy as np

__all__ = ["identity", "translate", "scale", "rotate", "compose", "look_at", "perspective"]


def identity() -> np.ndarray:
    return np.eye(4)


def translate(x: float = 0.0, y: float = 0.0, z: float = 0.0) -> np.ndarray:
    """Translation by ``(x, y, z)`` scene units."""
    m = np.eye(4)
    m[:3, 3] = (x, y, z)
    return m


def scale(x: float = 1.0, y: float | None = None, z: float | None = None) -> np.ndarray:
    """Scale by ``x`` (uniform) or by ``(x, y, z)``."""
    y = x if y is None else y
    z = x if z is None else z
    return np.diag([float(x), float(y), float(z), 1.0])


def rotate(axis, degrees: float) -> np.ndarray:
    """Right-handed rotation by ``degrees`` about ``axis`` (a 3-vector, or "x", "y", "z")."""
    if isinstance(axis, str):
        axis = {"x": (1, 0, 0), "y": (0, 1, 0), "z": (0, 0, 1)}[axis]
    a = np.asarray(axis, dtype=np.float64)
    n = np.linalg.norm(a)
    if not np.isfinite(n) or n == 0.0:
        raise ValueError(f"rotate: axis {axis!r} must be a non-zero finite vector")
    x, y, z = a / n
    c, s = math.cos(math.radians(degrees)), math.sin(math.radians(degrees))
    C = 1 - c
    m = np.eye(4)
    m[:3, :3] = [
        [c + x * x * C, x * y * C - z * s, x * z * C + y * s],
        [y * x * C + z * s, c + y * y * C, y * z * C - x * s],
        [z * x * C - y * s, z * y * C + x * s, c + z * z * C],
    ]
    return m


def compose(*matrices) -> np.ndarray:
    """``compose(A, B, C) = A @ B @ C``: C is applied first."""
    m = np.eye(4)
    for mat in matrices:
        m = m @ np.asarray(mat, dtype=np.float64)
    return m


def look_at(eye, target, up) -> np.ndarray:
    """World-to-eye matrix: the eye at the origin looking down -z, ``up`` towards +y."""
    eye = np.asarray(eye, dtype=np.float64)
    f = np.asarray(target, dtype=np.float64) - eye
    f /= np.linalg.norm(f)
    r = np.cross(f, np.asarray(up, dtype=np.float64))
    r /= np.linalg.norm(r)
    u = np.cross(r, f)
    m = np.eye(4)
    m[0, :3], m[1, :3], m[2, :3] = r, u, -f
    m[:3, 3] = -m[:3, :3] @ eye
    return m


def perspective(fov_y_degrees: float, aspect: float, near: float, far: float) -> np.ndarray:
    """OpenGL-style projection: eye space to clip space, ``-w <= z <= w`` between near and far."""
    f = 1.0 / math.tan(math.radians(fov_y_degrees) / 2)
    m = np.zeros((4, 4))
    m[0, 0] = f / aspect
    m[1, 1] = f
    m[2, 2] = (far + near) / (near - far)
    m[2, 3] = 2 * far * near / (near - far)
    m[3, 2] = -1.0
    return m
