"""Read a PNG colour image with numpy and the standard library (zlib), for a robot without OpenCV.

Decodes what cameras and ``cv2.imwrite`` store: 8- or 16-bit greyscale, RGB, grey + alpha, RGBA and
palette images, non-interlaced, with every row filter. The result is what ``cv2.imread(path,
cv2.IMREAD_COLOR)`` then ``cv2.cvtColor(..., COLOR_BGR2RGB)`` gives: H x W x 3 uint8 RGB (grey copied to
the three channels, alpha dropped, 16-bit samples shifted to 8 bits). :func:`read_rgb` uses OpenCV when it
is importable (faster on full-size frames) and this decoder otherwise.
"""

from __future__ import annotations

import struct
import zlib
from pathlib import Path

import numpy as np

SIGNATURE = b"\x89PNG\r\n\x1a\n"
_CHANNELS = {0: 1, 2: 3, 3: 1, 4: 2, 6: 4}  # colour type -> samples per pixel


class PngError(ValueError):
    """A file that is not a PNG this decoder reads: names the file and what is wrong."""


def _chunks(data: bytes, path: Path):
    pos = len(SIGNATURE)
    while pos + 8 <= len(data):
        length, kind = struct.unpack(">I4s", data[pos : pos + 8])
        body = data[pos + 8 : pos + 8 + length]
        crc = data[pos + 8 + length : pos + 12 + length]
        if len(body) != length or len(crc) != 4:
            raise PngError(f"{path}: PNG chunk {kind!r} cut short (truncated file?)")
        if zlib.crc32(kind + body) != struct.unpack(">I", crc)[0]:
            raise PngError(f"{path}: PNG chunk {kind!r} fails its CRC (corrupt file)")
        yield kind, body
        if kind == b"IEND":
            return
        pos += 12 + length
    raise PngError(f"{path}: PNG ends without an IEND chunk (truncated file?)")


def _paeth_row(raw: bytearray, prev: bytes, bpp: int) -> None:
    for x in range(len(raw)):
        a = raw[x - bpp] if x >= bpp else 0
        b = prev[x]
        c = prev[x - bpp] if x >= bpp else 0
        p = a + b - c
        pa, pb, pc = abs(p - a), abs(p - b), abs(p - c)
        pred = a if pa <= pb and pa <= pc else b if pb <= pc else c
        raw[x] = (raw[x] + pred) & 0xFF


def _average_row(raw: bytearray, prev: bytes, bpp: int) -> None:
    for x in range(len(raw)):
        a = raw[x - bpp] if x >= bpp else 0
        raw[x] = (raw[x] + ((a + prev[x]) >> 1)) & 0xFF


def _unfilter(data: bytes, height: int, stride: int, bpp: int, path: Path) -> np.ndarray:
    """Undo the per-row filters (None, Sub, Up, Average, Paeth); rows of ``stride`` bytes."""
    if len(data) != height * (stride + 1):
        raise PngError(
            f"{path}: PNG image data has {len(data)} bytes, expected {height * (stride + 1)} "
            f"for {height} rows of {stride} bytes (truncated or corrupt?)"
        )
    rows = np.frombuffer(data, dtype=np.uint8).reshape(height, stride + 1)
    out = np.empty((height, stride), dtype=np.uint8)
    prev = np.zeros(stride, dtype=np.uint8)
    for y in range(height):
        kind, raw = int(rows[y, 0]), rows[y, 1:]
        if kind == 0:
            row = raw.copy()
        elif kind == 1:  # Sub: a running sum per byte of a pixel, mod 256
            row = np.cumsum(raw.reshape(-1, bpp), axis=0, dtype=np.uint8).reshape(-1)
        elif kind == 2:  # Up
            row = raw + prev
        elif kind in (3, 4):
            buf = bytearray(raw.tobytes())
            (_average_row if kind == 3 else _paeth_row)(buf, prev.tobytes(), bpp)
            row = np.frombuffer(bytes(buf), dtype=np.uint8)
        else:
            raise PngError(f"{path}: PNG row {y} has filter type {kind}; expected 0..4 (corrupt file)")
        out[y] = row
        prev = out[y]
    return out


def decode_png(path: str | Path) -> np.ndarray:
    """The image of a PNG file as H x W x 3 uint8 RGB (see the module docstring)."""
    path = Path(path)
    data = path.read_bytes()
    if not data.startswith(SIGNATURE):
        raise PngError(f"{path}: not a PNG file (no PNG signature; {len(data)} bytes)")
    header, palette, idat = None, None, []
    for kind, body in _chunks(data, path):
        if kind == b"IHDR":
            header = struct.unpack(">IIBBBBB", body)
        elif kind == b"PLTE":
            palette = np.frombuffer(body, dtype=np.uint8).reshape(-1, 3)
        elif kind == b"IDAT":
            idat.append(body)
    if header is None or not idat:
        raise PngError(f"{path}: PNG without {'IHDR' if header is None else 'IDAT'} chunk")
    width, height, depth, colour, _compression, _filter, interlace = header
    if colour not in _CHANNELS or depth not in ((1, 2, 4, 8) if colour == 3 else (8, 16)):
        raise PngError(
            f"{path}: PNG colour type {colour} at bit depth {depth} is not read here; "
            "expected 8/16-bit grey, RGB, grey+alpha, RGBA or a palette image"
        )
    if interlace:
        raise PngError(f"{path}: interlaced PNG is not read here; store frames non-interlaced")
    if colour == 3 and palette is None:
        raise PngError(f"{path}: palette PNG without a PLTE chunk")
    try:
        raw = zlib.decompress(b"".join(idat))
    except zlib.error as e:
        raise PngError(
            f"{path}: PNG image data cannot be decompressed ({e}; truncated or corrupt?)"
        ) from None
    channels = _CHANNELS[colour]
    bits = depth * channels
    stride = (width * bits + 7) // 8
    rows = _unfilter(raw, height, stride, max(1, bits // 8), path)
    if colour == 3:
        if depth < 8:  # several indices per byte, most significant bits first
            shifts = np.arange(8 - depth, -1, -depth, dtype=np.uint8)
            idx = ((rows[:, :, None] >> shifts) & ((1 << depth) - 1)).reshape(height, -1)[:, :width]
        else:
            idx = rows[:, :width]
        if int(idx.max(initial=0)) >= len(palette):
            raise PngError(f"{path}: palette index beyond the {len(palette)} PLTE entries")
        return palette[idx]
    if depth == 16:
        samples = (rows.reshape(height, width, channels, 2)[..., 0]).astype(np.uint8)  # high byte = >> 8
    else:
        samples = rows.reshape(height, width, channels)
    if channels in (1, 2):
        return np.repeat(samples[..., :1], 3, axis=2)
    return np.ascontiguousarray(samples[..., :3])


def read_rgb(path: str | Path) -> np.ndarray:
    """An RGB frame as H x W x 3 uint8: OpenCV when installed, else :func:`decode_png` (PNG only)."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: missing rgb file")
    try:
        import cv2
    except ImportError:
        return decode_png(path)
    bgr = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if bgr is None or bgr.ndim != 3 or bgr.shape[2] != 3:
        raise ValueError(f"{path}: rgb: cannot decode; expected an 8-bit colour PNG (corrupt or truncated?)")
    return cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)
