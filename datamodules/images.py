"""Reading depth images and label text files from disk, with errors that name the file."""
from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from zoo.errors import DataError

__all__ = ["read_depth_image", "read_rgb_image", "read_text_lines", "image_header_problem"]


def read_text_lines(path: str | Path, what: str) -> list[str]:
    """Lines of a text file, trailing blank lines dropped; ``what`` names the file's role in errors."""
    path = Path(path)
    if not path.is_file():
        raise DataError(f"{path}: {what} not found")
    try:
        lines = path.read_text().splitlines()
    except (OSError, UnicodeDecodeError) as exc:
        raise DataError(f"{path}: not a readable text file ({exc})") from None
    while lines and not lines[-1].strip():
        lines.pop()
    return lines


def read_depth_image(path: str | Path) -> np.ndarray:
    """Read a depth image as float32 metres, 0 where missing.

    ``.tiff``/``.tif``: float values in metres (Cornell's and Jacquard's depth files), or integer
    values in millimetres; ``.png``: 16-bit (or 8-bit) millimetres; ``.npy``: metres.
    """
    path = Path(path)
    if not path.is_file():
        raise DataError(f"{path}: depth image not found")
    suffix = path.suffix.lower()
    if suffix == ".npy":
        try:
            d = np.load(path, allow_pickle=False)
        except Exception as exc:
            raise DataError(f"{path}: not a readable .npy array ({exc})") from None
        if not (np.issubdtype(d.dtype, np.floating) or np.issubdtype(d.dtype, np.integer)):
            raise DataError(f"{path}: expected a real-valued (float or integer) array, got dtype {d.dtype}")
        d = d.astype(np.float32)
    elif suffix in (".tif", ".tiff", ".png", ".exr"):
        d = cv2.imread(str(path), cv2.IMREAD_ANYDEPTH | cv2.IMREAD_UNCHANGED)
        if d is None:
            raise DataError(f"{path}: not a readable image (corrupt or unsupported encoding)")
        if np.issubdtype(d.dtype, np.integer):
            d = d.astype(np.float32) / 1000.0  # integer depth images are in millimetres
        d = d.astype(np.float32)
    else:
        raise DataError(f"{path}: unsupported depth format {suffix!r}; expected .tiff, .png (mm) or .npy")
    if d.ndim == 3 and d.shape[-1] == 1:
        d = d[..., 0]
    if d.ndim != 2 or d.size == 0:
        raise DataError(f"{path}: expected a single-channel (H, W) depth image, got shape {d.shape}")
    d = np.where(np.isfinite(d), d, 0.0).astype(np.float32)
    if not (d > 0).any():
        raise DataError(f"{path}: depth image has no valid (positive, finite) pixel")
    if (d < 0).any():
        raise DataError(f"{path}: depth image has negative values (min {float(d.min()):.4g})")
    return d


def read_rgb_image(path: str | Path) -> np.ndarray:
    """Read an image file as RGB uint8 (H, W, 3)."""
    path = Path(path)
    if not path.is_file():
        raise DataError(f"{path}: RGB image not found")
    img = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if img is None:
        raise DataError(f"{path}: not a readable image (corrupt or unsupported encoding)")
    return cv2.cvtColor(img, cv2.COLOR_BGR2RGB)


#: the first bytes of each image format the readers take
_MAGIC = {
    ".png": (b"\x89PNG\r\n\x1a\n",),
    ".tif": (b"II*\x00", b"MM\x00*", b"II+\x00", b"MM\x00+"),
    ".tiff": (b"II*\x00", b"MM\x00*", b"II+\x00", b"MM\x00+"),
    ".jpg": (b"\xff\xd8\xff",),
    ".jpeg": (b"\xff\xd8\xff",),
    ".npy": (b"\x93NUMPY",),
    ".exr": (b"\x76\x2f\x31\x01",),
}


def image_header_problem(path: str | Path) -> str | None:
    """Why the image at ``path`` cannot be read, judged from its first bytes only (cheap enough to
    run on every file when a dataset is indexed), or ``None`` when its header is that of its format."""
    path = Path(path)
    magic = _MAGIC.get(path.suffix.lower())
    try:
        size = path.stat().st_size
        with open(path, "rb") as f:
            head = f.read(8)
    except OSError as exc:
        return f"cannot be read ({exc.strerror or exc})"
    if size == 0:
        return "empty file"
    if magic is not None and not any(head.startswith(m) for m in magic):
        return f"not a {path.suffix.lower()[1:].upper()} file (corrupt header)"
    return None

