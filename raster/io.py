"""Image input (one reader with one set of errors for textures and height maps), and output through
the package's one writer, :mod:`raster.outputs`: a failed or interrupted write never leaves a
truncated file, never replaces a good one, and never replaces anything but a regular file (the rules
are in :mod:`raster.outputs`; these helpers write one file each, a command's several outputs go
through one :class:`~raster.outputs.OutputSet`)."""

from __future__ import annotations

import io
import os
import stat
import warnings
from pathlib import Path

import numpy as np

from . import limits
from .outputs import write_file
from .text import file_kind, one_line

__all__ = ["read_image", "open_regular_file", "read_regular_file", "atomic_write_bytes", "atomic_write_text", "write_png", "save_heatmap",
           "png_bytes", "heatmap_png"]


def read_image(path, what: str):
    """``(pixels, full_scale)`` of an 8- or 16-bit image file: the array as stored (uint8 or uint16,
    (H, W) or (H, W, C) with C of 2, 3 or 4) and 255 or 65535.  ``what`` ("texture", "height") names
    the image in the errors, each of which names the file.

    The file must be a regular file holding one frame (an animated PNG or GIF, or a multi-page TIFF,
    is refused rather than read as extra channels).  Its declared pixel count is read from the header
    and checked against :data:`raster.limits.MAX_IMAGE_PIXELS` before anything is decoded, so a tiny
    file that declares a huge image costs nothing.  Palette images (GIF) decode to RGB(A).
    """
    import imageio.v3 as iio

    path = Path(path)
    width, height, file_format = _image_header(path, what)
    try:
        img = np.asarray(iio.imread(path, index=0))
    except Exception as exc:  # imageio raises many types; all mean "not a readable image"
        raise ValueError(f"{path}: cannot read {what} image ({file_format}: {one_line(exc)})") from None
    if img.ndim == 4 and img.shape[0] == 1:
        img = img[0]
    if img.ndim not in (2, 3) or (img.ndim == 3 and img.shape[2] not in (2, 3, 4)) or img.shape[:2] != (height, width):
        raise ValueError(f"{path}: {what} image decodes to shape {img.shape}; expected {height}x{width} "
                         "pixels of 1 to 4 channels")
    if img.dtype == np.uint8:
        return img, 255.0
    if img.dtype == np.uint16:
        return img, 65535.0
    raise ValueError(f"{path}: {what} image must be 8- or 16-bit, got dtype {img.dtype}")


def _image_header(path: Path, what: str) -> tuple[int, int, str]:
    """``(width, height, format)`` from the header of the image file ``path``, after the checks of
    :func:`read_image` that need no decoding (regular file, one frame, pixel count)."""
    from PIL import Image, UnidentifiedImageError

    with open_regular_file(path, f"{what} image") as f:  # a regular file, or a one-line refusal
        try:
            with warnings.catch_warnings():
                # Pillow warns above 89 M pixels; the check below, against a lower limit, replaces it.
                warnings.simplefilter("ignore", Image.DecompressionBombWarning)
                with Image.open(f) as header:  # reads the header only
                    width, height = header.size
                    frames = int(getattr(header, "n_frames", 1))
                    file_format = header.format
        except Image.DecompressionBombError:  # Pillow refuses headers above 179 M pixels itself
            raise ValueError(f"{path}: " + limits.limit_error(f"the {what} image's pixel count", "over 178956970",
                                                              "MAX_IMAGE_PIXELS", limits.MAX_IMAGE_PIXELS)) from None
        except UnidentifiedImageError:
            empty = os.fstat(f.fileno()).st_size == 0
            raise ValueError(f"{path}: {what} image: " + ("the file is empty" if empty else
                             "not an image file (PNG, JPEG, TIFF, GIF, BMP or another format Pillow reads)")) from None
        except Exception as exc:  # Pillow raises many types for a damaged header
            raise ValueError(f"{path}: cannot read {what} image ({one_line(exc)})") from None
    if frames != 1:
        raise ValueError(f"{path}: {what} image has {frames} frames (an animation or a multi-page file); "
                         "use a single-frame image")
    if width * height > limits.MAX_IMAGE_PIXELS:
        raise ValueError(f"{path}: " + limits.limit_error(f"the {what} image's pixel count ({width}x{height})",
                                                          width * height, "MAX_IMAGE_PIXELS", limits.MAX_IMAGE_PIXELS))
    if width * height == 0:
        raise ValueError(f"{path}: {what} image is empty ({width}x{height})")
    return width, height, file_format


def open_regular_file(path, what: str, mode: str = "rb"):
    """Open ``path`` for reading if it is a regular file; a directory, FIFO, device or socket is
    refused with a ValueError naming the file and ``what`` it should be (opening with O_NONBLOCK,
    so a FIFO without a writer cannot block the check)."""
    path = Path(path)
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK)
    except FileNotFoundError:
        raise FileNotFoundError(f"{path}: {what} not found") from None
    except IsADirectoryError:
        raise ValueError(f"{path}: {what} is a directory, not a regular file") from None
    except OSError as exc:
        raise ValueError(f"{path}: cannot read {what} ({exc.strerror})") from None
    try:
        st_mode = os.fstat(fd).st_mode
        if not stat.S_ISREG(st_mode):
            raise ValueError(f"{path}: {what} is {file_kind(st_mode)}, not a regular file")
        os.set_blocking(fd, True)
        return os.fdopen(fd, mode, **({} if "b" in mode else {"encoding": "utf-8", "errors": "replace"}))
    except BaseException:
        os.close(fd)
        raise


def read_regular_file(path, what: str, max_bytes: int, limit_name: str) -> bytes:
    """The bytes of the regular file ``path`` (see :func:`open_regular_file`), refusing a file larger
    than ``max_bytes`` (the limit ``limit_name`` of :mod:`raster.limits`) without reading all of it."""
    with open_regular_file(path, what) as f:
        data = f.read(max_bytes + 1)
    if len(data) > max_bytes:
        raise ValueError(f"{path}: " + limits.limit_error(f"the {what}'s size", f"over {max_bytes} bytes",
                                                          limit_name, max_bytes))
    return data


def atomic_write_bytes(path, data: bytes, what: str = "output") -> None:
    """Write ``data`` to ``path`` under :mod:`raster.outputs`' rules (any extension; a temporary file
    beside the target, fsync-ed, renamed over it).  Raises :class:`raster.outputs.OutputError` (an
    ``OSError``) naming ``path``."""
    write_file(path, data, None, what)


def atomic_write_text(path, text: str, what: str = "output") -> None:
    atomic_write_bytes(path, text.encode("utf-8"), what)


def png_bytes(image: np.ndarray) -> bytes:
    """An ``(H, W)``, ``(H, W, 3)`` or ``(H, W, 4)`` uint8/uint16 image encoded as PNG."""
    import imageio.v3 as iio

    image = np.asarray(image)
    if image.dtype not in (np.uint8, np.uint16):
        raise TypeError(f"write_png: image dtype must be uint8 or uint16, got {image.dtype}")
    return iio.imwrite("<bytes>", image, extension=".png")


def write_png(path, image: np.ndarray, what: str = "image") -> None:
    """Write an ``(H, W)``, ``(H, W, 3)`` or ``(H, W, 4)`` uint8/uint16 image as PNG, atomically; the
    name must end in ``.png`` (:data:`raster.outputs.KINDS`)."""
    write_file(path, png_bytes(image), "png", what)


def heatmap_png(data: np.ndarray, title: str, cmap: str = "magma") -> bytes:
    """``data`` (NaN = no fragment) drawn with a colour bar and ``title``, as PNG bytes."""
    import matplotlib  # imported where a figure is drawn: it costs 0.3 s that other work need not pay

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
    return buf.getvalue()


def save_heatmap(path, data: np.ndarray, title: str, cmap: str = "magma") -> None:
    """Draw ``data`` (NaN = no fragment) with a colour bar and ``title``; write a PNG atomically (the
    name must end in ``.png``)."""
    write_file(path, heatmap_png(data, title, cmap), "png", "heat map")
