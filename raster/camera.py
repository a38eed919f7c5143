"""A look-at pinhole camera."""

from __future__ import annotations

import numpy as np

from .transform import look_at, perspective

__all__ = ["Camera"]


def _vec3(value, name):
    a = np.asarray(value, dtype=np.float64)
    if a.shape != (3,) or not np.isfinite(a).all():
        raise ValueError(f"Camera: {name} must be 3 finite numbers, got {value!r}")
    return a


class Camera:
    """Perspective camera (immutable: its matrices are computed once, at construction).

    Parameters
    ----------
    eye, target : 3 floats
        Eye position and the point it looks at (scene units).
    up : 3 floats
        Approximate up direction (need not be perpendicular to the view direction).
    fov_y : float
        Vertical field of view in degrees, in (0, 180).
    aspect : float
        Width / height of the image.
    near, far : float
        Clip distances along the view direction (scene units), ``0 < near < far``.
    """

    def __init__(self, eye=(0.0, 0.0, 3.0), target=(0.0, 0.0, 0.0), up=(0.0, 1.0, 0.0), fov_y=60.0,
                 aspect=16 / 9, near=0.01, far=100.0):
        self.eye = _vec3(eye, "eye")
        self.target = _vec3(target, "target")
        self.up = _vec3(up, "up")
        forward = self.target - self.eye
        if np.linalg.norm(forward) == 0.0:
            raise ValueError("Camera: eye and target are the same point")
        if np.linalg.norm(np.cross(forward, self.up)) <= 1e-12 * np.linalg.norm(forward) * np.linalg.norm(self.up):
            raise ValueError("Camera: up is parallel to the view direction (or zero)")
        for name, value in (("fov_y", fov_y), ("aspect", aspect), ("near", near), ("far", far)):
            if not np.isfinite(value) or value <= 0:
                raise ValueError(f"Camera: {name} must be a positive finite number, got {value!r}")
        if not fov_y < 180.0:
            raise ValueError(f"Camera: fov_y must be below 180 degrees, got {fov_y!r}")
        if not near < far:
            raise ValueError(f"Camera: near ({near}) must be smaller than far ({far})")
        self.fov_y = float(fov_y)
        self.aspect = float(aspect)
        self.near = float(near)
        self.far = float(far)
        # The matrices are computed once: rasterize reads them every frame, and a dozen small NumPy
        # calls right after a multi-megabyte kernel (cold caches) cost ~0.4 ms of serial time.
        view = look_at(self.eye, self.target, self.up)
        projection = perspective(self.fov_y, self.aspect, self.near, self.far)
        view_projection = projection @ view
        for m in (view, projection, view_projection, self.eye, self.target, self.up):
            m.flags.writeable = False
        self._matrices = (view, projection, view_projection)
        self._frozen = True

    def __setattr__(self, name, value):
        if getattr(self, "_frozen", False):
            raise AttributeError(f"Camera is immutable (its matrices are precomputed); make a new one "
                                 f"instead of setting {name!r}")
        object.__setattr__(self, name, value)

    @property
    def view_matrix(self) -> np.ndarray:
        """World to eye space (4x4, read-only)."""
        return self._matrices[0]

    @property
    def projection_matrix(self) -> np.ndarray:
        """Eye to clip space (4x4, OpenGL convention, read-only)."""
        return self._matrices[1]

    @property
    def view_projection(self) -> np.ndarray:
        """World to clip space, ``projection_matrix @ view_matrix`` (4x4, read-only)."""
        return self._matrices[2]

    def with_aspect(self, aspect: float) -> "Camera":
        return Camera(self.eye, self.target, self.up, self.fov_y, aspect, self.near, self.far)

    def ray_directions(self, width: int, height: int) -> np.ndarray:
        """(height, width, 3) unit world-space directions through the pixel centres (for tests)."""
        inv = np.linalg.inv(self.view_projection)
        xs = (np.arange(width) + 0.5) / width * 2 - 1
        ys = 1 - (np.arange(height) + 0.5) / height * 2
        X, Y = np.meshgrid(xs, ys)
        far_pts = np.stack([X, Y, np.ones_like(X), np.ones_like(X)], axis=-1) @ inv.T
        far_pts = far_pts[..., :3] / far_pts[..., 3:4]
        d = far_pts - self.eye
        return d / np.linalg.norm(d, axis=-1, keepdims=True)

    def __repr__(self) -> str:
        return (f"Camera(eye={self.eye.tolist()}, target={self.target.tolist()}, up={self.up.tolist()}, "
                f"fov_y={self.fov_y:g}, aspect={self.aspect:g}, near={self.near:g}, far={self.far:g})")
