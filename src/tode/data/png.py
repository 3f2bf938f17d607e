"""PNG decoding for the readers: ``cv2.imread``'s pixels, about twice as fast.

Decoding the four PNGs is nearly all of a TransCG frame's read time, and inflating the
compressed stream is most of decoding. libdeflate inflates about twice as fast as zlib and
faster than Wuffs' own inflater here, but no PNG library pairs it with PNG's row filters, so
this module does that part itself (one reason to hand-write it, measured in
``benchmarks/data_speed.py``): it inflates 16-bit grey and 8-bit RGB images with libdeflate
and undoes the None/Sub/Up row filters (the ones OpenCV writes) with numpy running sums.
Images whose rows use the Average or Paeth filters are handed to Wuffs re-wrapped in an
uncompressed stream, so Wuffs only unfilters them. Everything else (8-bit grey, palette,
interlaced, alpha, or a file either path rejects) goes to Wuffs as it is, which also gives
OpenCV's pixels. :func:`decode_png` returns None where none of these applies, and the
caller falls back to OpenCV.
"""

from __future__ import annotations

import itertools
import struct

import cv2
import deflate
import numpy as np
from pywuffs import ImageDecoderQuirks, ImageDecoderType, PixelFormat
from pywuffs.aux import ImageDecoder, ImageDecoderConfig

#: PNG signature, the IHDR fields' layout after the signature and the chunk header
SIGNATURE = b"\x89PNG\r\n\x1a\n"
_IHDR_BIT_DEPTH, _IHDR_COLOUR_TYPE = 24, 25
#: IHDR body: width, height, bit depth, colour type, compression, filter and interlace methods
_IHDR = struct.Struct(">IIBBBBB")
_CHUNK_HEAD = struct.Struct(">I4s")  # length, type
_CHUNK_OVERHEAD = 12  # length, type and CRC around a chunk's body
_GREY, _RGB, _PALETTE = 0, 2, 3
#: bytes per pixel of the (colour type, bit depth) pairs unfiltered here
_BYTES_PER_PIXEL = {(_GREY, 16): 2, (_RGB, 8): 3}
#: row filter types (PNG spec 9.2)
_NONE, _SUB, _UP, _PAETH = 0, 1, 2, 4
#: largest payload of one uncompressed ("stored") deflate block
_STORED_BLOCK = 65535
#: a zlib header that announces deflate data with a 32 KiB window and no preset dictionary
_ZLIB_HEADER = b"\x78\x01"


def pixel_format(header: bytes, flag: int, rgb: bool) -> PixelFormat | None:
    """The Wuffs output format that gives ``cv2.imread(path, flag)``'s pixels for a PNG
    with this header (its first 26 bytes or more), or None when the file is not such a PNG."""
    if not header.startswith(SIGNATURE) or len(header) <= _IHDR_COLOUR_TYPE:
        return None
    depth, colour = header[_IHDR_BIT_DEPTH], header[_IHDR_COLOUR_TYPE]
    unchanged = flag == cv2.IMREAD_UNCHANGED
    if colour == _GREY and depth == 16 and unchanged:
        return PixelFormat.Y_16LE
    if colour == _GREY and unchanged and depth <= 8:
        return PixelFormat.Y
    if depth <= 8 and (colour == _RGB or (not unchanged and colour in (_GREY, _PALETTE))):
        return PixelFormat.RGB if rgb else PixelFormat.BGR
    return None


def decode_png(data: bytes, flag: int, rgb: bool = False) -> np.ndarray | None:
    """PNG bytes decoded as ``cv2.imdecode(data, flag)`` would (IMREAD_UNCHANGED or
    IMREAD_COLOR): (H, W) uint8/uint16 grey or (H, W, 3) uint8 colour, BGR order, or RGB
    with ``rgb``. None when the bytes are not a PNG these decoders take, or are corrupt."""
    fmt = pixel_format(data[:_IHDR_COLOUR_TYPE + 1], flag, rgb)
    if fmt is None:
        return None
    image = _inflate_and_unfilter(data, fmt)
    return image if image is not None else wuffs_decode(data, fmt)


def _shaped(pixbuf: np.ndarray, fmt: PixelFormat) -> np.ndarray:
    """Wuffs' (H, W, bytes per pixel) buffer as OpenCV's array."""
    if fmt == PixelFormat.Y_16LE:
        return pixbuf.view("<u2")[..., 0]
    return pixbuf[..., 0] if fmt == PixelFormat.Y else pixbuf


def wuffs_decode(data: bytes, fmt: PixelFormat, ignore_checksums: bool = False
                 ) -> np.ndarray | None:
    """PNG bytes decoded by Wuffs into ``fmt`` (see :func:`pixel_format`), checksums
    verified unless ``ignore_checksums``; None when Wuffs rejects them."""
    config = ImageDecoderConfig()
    config.enabled_decoders = [ImageDecoderType.PNG]
    config.pixel_format = fmt
    # pywuffs skips checksums unless told otherwise: a corrupt file must not decode
    config.quirks = {ImageDecoderQuirks.IGNORE_CHECKSUM: int(ignore_checksums)}
    result = ImageDecoder(config).decode(data)
    return None if result.error_message else _shaped(result.pixbuf, fmt)


def _chunks(data: bytes) -> tuple[bytes, bytes, list[bytes]] | None:
    """IHDR body, the joined IDAT bodies and the names of all other chunks; None if the
    chunk structure is broken."""
    ihdr, idat, others = b"", [], []
    offset = len(SIGNATURE)
    while offset + _CHUNK_OVERHEAD <= len(data):
        length, kind = _CHUNK_HEAD.unpack_from(data, offset)
        body = data[offset + 8:offset + 8 + length]
        if len(body) != length:
            return None
        if kind == b"IHDR":
            ihdr = body
        elif kind == b"IDAT":
            idat.append(body)
        elif kind == b"IEND":
            return (ihdr, b"".join(idat), others) if len(ihdr) == _IHDR.size else None
        else:
            others.append(kind)
        offset += _CHUNK_OVERHEAD + length
    return None


def _inflate_and_unfilter(data: bytes, fmt: PixelFormat) -> np.ndarray | None:
    """16-bit grey or 8-bit RGB PNG: libdeflate inflate, then unfilter. None hands the
    file to Wuffs as it is."""
    bpp = _BYTES_PER_PIXEL.get((data[_IHDR_COLOUR_TYPE], data[_IHDR_BIT_DEPTH]))
    if bpp is None:
        return None  # 8-bit grey, palette, or grey read as colour: Wuffs expands it
    parts = _chunks(data)
    if parts is None:
        return None
    ihdr, idat, others = parts
    width, height, _, _, compression, filtering, interlace = _IHDR.unpack(ihdr)
    if interlace or compression or filtering or b"tRNS" in others or width * height == 0:
        return None
    expected = height * (1 + width * bpp)
    try:
        raw = deflate.zlib_decompress(idat, expected)
    except deflate.DeflateError:
        return None
    if len(raw) != expected:  # fewer rows than the header claims: Wuffs refuses it
        return None
    rows = np.frombuffer(raw, np.uint8).reshape(height, 1 + width * bpp)
    filters = rows[:, 0]
    if filters.max() > _PAETH:
        return None
    if filters.max() > _UP:
        return wuffs_decode(_stored_png(ihdr, raw), fmt, ignore_checksums=True)
    image = np.empty((height, width, bpp), np.uint8)
    # PNG stores 16-bit samples big-endian and colour as RGB: reversing the byte lanes of a
    # pixel gives little-endian samples or BGR order in the same pass
    target = image[..., ::-1] if fmt in (PixelFormat.Y_16LE, PixelFormat.BGR) else image
    _unfilter(rows[:, 1:].reshape(height, width, bpp), filters, target)
    return _shaped(image, fmt)


def _unfilter(lanes: np.ndarray, filters: np.ndarray, out: np.ndarray) -> None:
    """Undo the None/Sub/Up filters of (H, W, bytes per pixel) uint8 rows into ``out``.

    Sub adds the same byte of the pixel to the left, Up the byte above, both modulo 256, so
    a run of Sub rows is a running sum along the row and a run of Up rows one down the
    column, seeded by the row above the run.
    """
    height = len(filters)
    bounds = [0, *(np.flatnonzero(np.diff(filters)) + 1).tolist(), height]
    for start, stop in itertools.pairwise(bounds):
        kind, src, dst = filters[start], lanes[start:stop], out[start:stop]
        if kind == _NONE:
            dst[...] = src
        elif kind == _SUB:
            np.cumsum(src, axis=1, dtype=np.uint8, out=dst)
        else:
            np.cumsum(src, axis=0, dtype=np.uint8, out=dst)
            if start:
                dst += out[start - 1]


def _stored_png(ihdr: bytes, raw: bytes) -> bytes:
    """A PNG of these IHDR fields holding the inflated rows ``raw`` in uncompressed deflate
    blocks. Checksums are left zero (decode with IGNORE_CHECKSUM): libdeflate has verified
    the original stream's Adler-32."""
    view, blocks = memoryview(raw), [_ZLIB_HEADER]
    for start in range(0, len(raw), _STORED_BLOCK):
        piece = view[start:start + _STORED_BLOCK]
        final = start + _STORED_BLOCK >= len(raw)
        blocks += [struct.pack("<BHH", final, len(piece), len(piece) ^ 0xFFFF), piece]
    blocks.append(bytes(4))
    stream = b"".join(blocks)
    crc = bytes(4)
    return b"".join([SIGNATURE, _CHUNK_HEAD.pack(len(ihdr), b"IHDR"), ihdr, crc,
                     _CHUNK_HEAD.pack(len(stream), b"IDAT"), stream, crc,
                     _CHUNK_HEAD.pack(0, b"IEND"), crc])
