"""Reading depth images and label text files from disk, with errors that name the file.

Every image reader sizes the file from its header before decoding (:func:`image_size`: PNG,
JPEG, TIFF / BigTIFF, BMP, WebP, OpenEXR, PNM; ``.npy`` from its array header) and refuses one of
more than ``max_pixels`` (width x height; default :data:`MAX_IMAGE_PIXELS`, 100 megapixels), so
a small file whose header promises a huge image is a one-line :class:`~zoo.errors.DataError`, not
gigabytes of memory. ``zoo predict`` sets the limit with ``max_megapixels=``; library users pass
``max_pixels=`` or change :data:`MAX_IMAGE_PIXELS`.
"""
from __future__ import annotations

import struct
from pathlib import Path

import cv2
import numpy as np

from zoo.errors import DataError

__all__ = ["read_depth_image", "read_rgb_image", "read_text_lines", "read_npy", "image_header_problem",
           "image_size", "check_image_size", "MAX_IMAGE_PIXELS"]

#: the most pixels (width x height) an image file may have to be decoded; read at each call
MAX_IMAGE_PIXELS = 100_000_000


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


def read_depth_image(path: str | Path, max_pixels: int | None = None) -> np.ndarray:
    """Read a depth image as float32 metres, 0 where missing.

    ``.tiff``/``.tif``: float values in metres (Cornell's and Jacquard's depth files), or integer
    values in millimetres; ``.png``: 16-bit (or 8-bit) millimetres; ``.npy``: metres. A file of
    more than ``max_pixels`` pixels (default :data:`MAX_IMAGE_PIXELS`) is refused from its header.
    """
    path = Path(path)
    if not path.is_file():
        raise DataError(f"{path}: depth image not found")
    suffix = path.suffix.lower()
    if suffix == ".npy":
        d = read_npy(path, max_pixels)
        if not (np.issubdtype(d.dtype, np.floating) or np.issubdtype(d.dtype, np.integer)):
            raise DataError(f"{path}: expected a real-valued (float or integer) array, got dtype {d.dtype}")
        d = d.astype(np.float32)
    elif suffix in (".tif", ".tiff", ".png", ".exr"):
        check_image_size(path, max_pixels)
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


def read_rgb_image(path: str | Path, max_pixels: int | None = None) -> np.ndarray:
    """Read an image file as RGB uint8 (H, W, 3); more than ``max_pixels`` pixels (default
    :data:`MAX_IMAGE_PIXELS`) is refused from the header."""
    path = Path(path)
    if not path.is_file():
        raise DataError(f"{path}: RGB image not found")
    check_image_size(path, max_pixels)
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



# -- image sizes from headers -------------------------------------------------------------------------------
_FORMATS = "PNG, JPEG, TIFF, BMP, WebP, EXR or PNM"


def _limit(max_pixels: int | None) -> int:
    return int(MAX_IMAGE_PIXELS if max_pixels is None else max_pixels)


def _refuse_size(path: Path, width: int, height: int, max_pixels: int | None) -> None:
    limit = _limit(max_pixels)
    if width * height > limit:
        raise DataError(f"{path}: {width}x{height} pixels ({width * height / 1e6:.4g} megapixels) is over the limit of "
                        f"{limit / 1e6:.4g} megapixels (zoo predict max_megapixels=, or "
                        "datamodules.images.MAX_IMAGE_PIXELS)")


def check_image_size(path: str | Path, max_pixels: int | None = None) -> tuple[int, int]:
    """``(width, height)`` of the image file from its header; a :class:`DataError` naming the file
    when it has more than ``max_pixels`` pixels (default :data:`MAX_IMAGE_PIXELS`), when its format
    is none whose header :func:`image_size` reads, or when that header is cut short."""
    path = Path(path)
    size = image_size(path)
    if size is None:
        raise DataError(f"{path}: not a {_FORMATS} image (the formats sized before decoding)")
    _refuse_size(path, *size, max_pixels)
    return size


def read_npy(path: str | Path, max_pixels: int | None = None) -> np.ndarray:
    """A ``.npy`` array (no pickles); its first two axes (height, width) are bounded by
    ``max_pixels`` from the header, before the data is read."""
    path = Path(path)
    try:
        view = np.load(path, mmap_mode="r", allow_pickle=False)
        if view.ndim >= 2:
            _refuse_size(path, int(view.shape[1]), int(view.shape[0]), max_pixels)
        return np.array(view)
    except DataError:
        raise
    except Exception as exc:
        raise DataError(f"{path}: not a readable .npy array ({exc})") from None


def image_size(path: str | Path) -> tuple[int, int] | None:
    """``(width, height)`` of an image file read from its first bytes, never decoding the pixels,
    or ``None`` when the file is not one of the formats sized here (told by content, as OpenCV
    does, not by suffix). A header cut short or inconsistent is a :class:`DataError`."""
    path = Path(path)
    try:
        with open(path, "rb") as f:
            head = f.read(64)
            kind = _kind(head)
            if kind is None:
                return None
            f.seek(0)
            try:
                width, height = _SIZERS[kind](f)
            except (struct.error, ValueError, IndexError) as exc:
                raise DataError(f"{path}: corrupt {kind} header ({exc})") from None
    except OSError as exc:
        raise DataError(f"{path}: cannot be read ({exc.strerror or exc})") from None
    if width < 0 or height < 0:
        raise DataError(f"{path}: corrupt {kind} header (size {width}x{height})")
    return int(width), int(height)


def _kind(head: bytes) -> str | None:
    if head.startswith(b"\x89PNG\r\n\x1a\n"):
        return "PNG"
    if head.startswith(b"\xff\xd8"):
        return "JPEG"
    if head[:4] in (b"II*\x00", b"MM\x00*", b"II+\x00", b"MM\x00+"):
        return "TIFF"
    if head.startswith(b"BM"):
        return "BMP"
    if head[:4] == b"RIFF" and head[8:12] == b"WEBP":
        return "WebP"
    if head.startswith(b"\x76\x2f\x31\x01"):
        return "EXR"
    if len(head) > 2 and head[:1] == b"P" and head[1:2] in b"123456fF" and head[2:3].isspace():
        return "PNM"
    return None


def _read(f, n: int) -> bytes:
    data = f.read(n)
    if len(data) != n:
        raise ValueError("file ends inside the header")
    return data


def _png_size(f) -> tuple[int, int]:
    _read(f, 8)
    length, kind = struct.unpack(">I4s", _read(f, 8))
    if kind != b"IHDR" or length != 13:
        raise ValueError("the first chunk is not IHDR")
    return struct.unpack(">II", _read(f, 8))


def _jpeg_size(f) -> tuple[int, int]:
    _read(f, 2)
    while True:
        byte = _read(f, 1)
        if byte != b"\xff":
            raise ValueError(f"expected a marker, got byte {byte[0]:#04x}")
        marker = _read(f, 1)[0]
        while marker == 0xFF:                           # fill bytes
            marker = _read(f, 1)[0]
        if marker in (0x01, *range(0xD0, 0xD8)):         # markers without a segment
            continue
        if marker in (0xD9, 0xDA):
            raise ValueError("no frame header before the image data")
        (length,) = struct.unpack(">H", _read(f, 2))
        if length < 2:
            raise ValueError(f"segment length {length}")
        if 0xC0 <= marker <= 0xCF and marker not in (0xC4, 0xC8, 0xCC):   # SOFn
            _, height, width = struct.unpack(">BHH", _read(f, 5))
            return width, height
        f.seek(length - 2, 1)


def _tiff_size(f) -> tuple[int, int]:
    """The first image file directory's ImageWidth (256) and ImageLength (257): the page OpenCV reads."""
    head = _read(f, 4)
    e = "<" if head[:2] == b"II" else ">"
    big = struct.unpack(e + "H", head[2:4])[0] == 43
    if big:
        _read(f, 4)
        (offset,) = struct.unpack(e + "Q", _read(f, 8))
    else:
        (offset,) = struct.unpack(e + "I", _read(f, 4))
    f.seek(offset)
    (count,) = struct.unpack(e + ("Q" if big else "H"), _read(f, 8 if big else 2))
    entry = 20 if big else 12
    table = _read(f, count * entry)
    found: dict[int, int] = {}
    for i in range(count):
        rec = table[i * entry:(i + 1) * entry]
        tag, typ = struct.unpack(e + "HH", rec[:4])
        if tag in (256, 257):
            value = rec[12:] if big else rec[8:]
            code = {3: "H", 4: "I", 16: "Q"}.get(typ)
            if code is None:
                raise ValueError(f"tag {tag} has type {typ}, not an integer")
            found[tag] = struct.unpack(e + code, value[:struct.calcsize(code)])[0]
    if 256 not in found or 257 not in found:
        raise ValueError("no ImageWidth / ImageLength tag")
    return found[256], found[257]


def _bmp_size(f) -> tuple[int, int]:
    _read(f, 14)
    (size,) = struct.unpack("<I", _read(f, 4))
    if size == 12:                                     # BITMAPCOREHEADER
        return struct.unpack("<HH", _read(f, 4))
    width, height = struct.unpack("<ii", _read(f, 8))
    return width, abs(height)                          # negative height: rows stored top-down


def _webp_size(f) -> tuple[int, int]:
    data = _read(f, 30)
    kind = data[12:16]
    if kind == b"VP8 ":
        width, height = struct.unpack("<HH", data[26:30])
        return width & 0x3FFF, height & 0x3FFF
    if kind == b"VP8L":
        (bits,) = struct.unpack("<I", data[21:25])
        return (bits & 0x3FFF) + 1, ((bits >> 14) & 0x3FFF) + 1
    if kind == b"VP8X":
        return (int.from_bytes(data[24:27], "little") + 1, int.from_bytes(data[27:30], "little") + 1)
    raise ValueError(f"unknown WebP chunk {kind!r}")


def _exr_size(f) -> tuple[int, int]:
    """The ``dataWindow`` attribute of the (first) header: ``box2i`` xMin, yMin, xMax, yMax."""
    _read(f, 8)
    for _ in range(1000):
        name = _cstring(f)
        if not name:
            break
        kind = _cstring(f)
        (size,) = struct.unpack("<i", _read(f, 4))
        if size < 0:
            raise ValueError(f"attribute {name!r} of size {size}")
        if name == b"dataWindow" and kind == b"box2i" and size == 16:
            x0, y0, x1, y1 = struct.unpack("<iiii", _read(f, 16))
            return x1 - x0 + 1, y1 - y0 + 1
        f.seek(size, 1)
    raise ValueError("no dataWindow attribute")


def _cstring(f, limit: int = 256) -> bytes:
    out = bytearray()
    while len(out) <= limit:
        c = _read(f, 1)
        if c == b"\x00":
            return bytes(out)
        out += c
    raise ValueError("attribute name too long")


def _pnm_size(f) -> tuple[int, int]:
    """Netpbm: ``P1``-``P6`` and ``Pf``/``PF`` give width and height as the first two tokens
    after the magic (``#`` comments skipped); ``P7`` (PAM) as ``WIDTH`` / ``HEIGHT`` lines."""
    text = f.read(4096).decode("latin-1")
    lines = [line.split("#", 1)[0] for line in text.splitlines()]
    if text[1] == "7":
        fields = dict(line.split(None, 1) for line in lines[1:] if len(line.split(None, 1)) == 2)
        return int(fields["WIDTH"]), int(fields["HEIGHT"])
    tokens = " ".join(lines).split()
    return int(tokens[1]), int(tokens[2])


_SIZERS = {"PNG": _png_size, "JPEG": _jpeg_size, "TIFF": _tiff_size, "BMP": _bmp_size, "WebP": _webp_size,
           "EXR": _exr_size, "PNM": _pnm_size}
