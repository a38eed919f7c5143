"""Image input (one reader with one set of errors for textures and height maps), and atomic output:
a failed or interrupted write never leaves a truncated file, never replaces a good one."""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

import numpy as np

__all__ = ["read_image", "atomic_write_bytes", "atomic_write_text", "write_png", "save_heatmap"]


def read_image(path, what: str):
    """``(pixels, full_scale)`` of an 8- or 16-bit image file: the array as stored (uint8 or uint16,
    (H, W) or (H, W, C)) and 255 or 65535.  ``what`` ("texture", "height") names the image in the
    errors, each of which names the file.
    """
    import imageio.v3 as iio

    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: {what} image not found")
    try:
        img = np.asarray(iio.imread(path))
    except Exception as exc:  # imageio raises many types; all mean "not a readable image"
        raise ValueError(f"{path}: cannot read {what} image ({exc})") from None
    if img.size == 0:
        raise ValueError(f"{path}: {what} image is empty")
    if img.dtype == np.uint8:
        return img, 255.0
    if img.dtype == np.uint16:
        return img, 65535.0
    raise ValueError(f"{path}: {what} image must be 8- or 16-bit, got dtype {img.dtype}")


def atomic_write_bytes(path, data: bytes) -> None:
    """Write ``data`` to a temporary file beside ``path``, fsync it, then rename it over ``path``."""
    path = Path(path)
    directory = path.parent if str(path.parent) else Path(".")
    if not directory.is_dir():
        raise FileNotFoundError(f"{path}: directory {directory} does not exist")
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=directory)
    try:
        # mkstemp makes the file private (0600); give it the mode an ordinary open() would.
        umask = os.umask(0)
        os.umask(umask)
        os.fchmod(fd, 0o666 & ~umask)
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        raise


def atomic_write_text(path, text: str) -> None:
    atomic_write_bytes(path, text.encode("utf-8"))


def write_png(path, image: np.ndarray) -> None:
    """Write an ``(H, W)``, ``(H, W, 3)`` or ``(H, W, 4)`` uint8/uint16 image as PNG, atomically."""
    import imageio.v3 as iio

    image = np.asarray(image)
    if image.dtype not in (np.uint8, np.uint16):
        raise TypeError(f"write_png: image dtype must be uint8 or uint16, got {image.dtype}")
    atomic_write_bytes(path, iio.imwrite("<bytes>", image, extension=".png"))


def save_heatmap(path, data: np.ndarray, title: str, cmap: str = "magma") -> None:
    """Draw ``data`` (NaN = no fragment) with a colour bar and ``title``; write a PNG atomically."""
    import io

    import matplotlib

    matplotlib.use("Agg", force=False)
    from matplotlib.figure import Figure

    h, w = data.shape
    fig = Figure(figsize=(max(4.0, 8.0 * w / max(w, h)) + 1.2, max(3.0, 8.0 * h / max(w, h))), dpi=100)
    ax = fig.add_subplot(1, 1, 1)
    im = ax.imshow(data, cmap=cmap, interpolation="nearest")
    ax.set_title(title, fontsize=9)
    ax.set_axis_off()
    fig.colorbar(im, ax=ax, fraction=0.046, pad=0.04)
    buf = io.BytesIO()
    fig.savefig(buf, format="png", bbox_inches="tight")
    atomic_write_bytes(path, buf.getvalue())
