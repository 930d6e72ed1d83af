"""What the document layer knows of an encoded image without decoding it: its size.

Images stay encoded in the :class:`~pipeline.gltf.asset.Asset` so that saving is lossless;
stats and budgets need only the header.  Image codecs added by extensions (WebP, KTX2)
teach this module their headers.
"""

from __future__ import annotations

import io
import struct
from typing import NamedTuple

KTX2_IDENTIFIER = b"\xabKTX 20\xbb\r\n\x1a\n"
MAX_KTX2_SIDE = 16384
"""Largest KTX2 side accepted (the largest texture GPUs take); Basis Universal trusts the
header's size and allocates for it, so a corrupt side was gigabytes of memory."""
BASIS_MODELS = {1: 163, 0: 166, 2: 166}
"""The codecs KHR_texture_basisu allows, as supercompression scheme -> data format
descriptor colour model: ETC1S with BasisLZ (1 -> 163), UASTC LDR 4x4 without or with
Zstandard (0, 2 -> 166)."""


class Ktx2Header(NamedTuple):
    """The fields of a KTX2 header that decoding and stats rely on."""

    width: int
    height: int
    levels: int
    supercompression: int


def image_size(data: bytes) -> tuple[int, int]:
    """(width, height) of a PNG, JPEG, KTX2 (or, through Pillow, WebP) from its header (no pixel decode)."""
    if data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) >= 24:
        w, h = struct.unpack(">II", data[16:24])
        return int(w), int(h)
    if data[:2] == b"\xff\xd8":
        i = 2
        while i + 9 < len(data):
            if data[i] != 0xFF:
                i += 1
                continue
            marker = data[i + 1]
            if marker in (0xC0, 0xC1, 0xC2, 0xC3, 0xC5, 0xC6, 0xC7, 0xC9, 0xCA, 0xCB, 0xCD, 0xCE, 0xCF):
                h, w = struct.unpack(">HH", data[i + 5 : i + 9])
                return int(w), int(h)
            seg = struct.unpack(">H", data[i + 2 : i + 4])[0]
            i += 2 + seg
    if data[:12] == KTX2_IDENTIFIER and len(data) >= 28:
        w, h = struct.unpack("<II", data[20:28])
        return int(w), int(h)
    from PIL import Image as _PIL

    with _PIL.open(io.BytesIO(data)) as im:
        return im.size


def has_alpha(data: bytes) -> bool:
    """Whether an image carries an alpha channel (RGBA, grey+alpha, a tRNS key), from its header.

    Platforms compress a texture by it (Unity imports RGB as DXT1 at 4 bits per texel and
    RGBA as DXT5 at 8), so the platform texture memory needs it; no pixel is decoded.
    """
    if data[:12] == KTX2_IDENTIFIER:
        return _ktx2_alpha(data)
    from PIL import Image as _PIL

    with _PIL.open(io.BytesIO(data)) as im:
        return im.mode in ("RGBA", "LA", "PA", "La", "RGBa") or "transparency" in im.info


def _ktx2_alpha(data: bytes) -> bool:
    """Alpha from the KTX2 data format descriptor's channels, without the transcoder (which
    fails on corrupt payloads): ETC1S has an AAA sample (15), UASTC says RGBA (3) or RRRG (5).
    A descriptor too short to tell counts as alpha, the dearer format."""
    if len(data) < 56:
        return True
    off, length = struct.unpack_from("<II", data, 48)
    if length < 44 or off + length > len(data):
        return True
    block = struct.unpack_from("<H", data, off + 10)[0]
    model = data[off + 12]
    channels = [data[off + 4 + 24 + 16 * k + 3] & 0x0F for k in range(max(0, (min(block, length - 4) - 24) // 16))]
    return 15 in channels if model == 163 else bool({3, 5} & set(channels))


def ktx2_header(data: bytes) -> Ktx2Header:
    """The header of a KTX2 image that KHR_texture_basisu allows, its index checked against the data.

    Basis Universal's transcoder takes the header on trust: a flipped bit in a side or in
    a level's uncompressed length made it allocate gigabytes, and a wrong level count
    decoded garbage.  So everything it will index (descriptor, key/value, global and level
    data) must lie inside ``data``; the texture must be one 2D image (no depth, array or
    cube) of sane size and mip count, in ETC1S or UASTC (``vkFormat`` 0); and UASTC levels
    must hold exactly the 16-byte 4x4 blocks their size needs.

    Raises
    ------
    ValueError
        Saying which field is wrong, for the caller to locate.
    """
    if len(data) < 80 or data[:12] != KTX2_IDENTIFIER:
        raise ValueError(f"KTX2: {len(data)} bytes with no complete KTX2 header")
    vk_format, _, width, height, depth, layers, faces, levels, scheme = struct.unpack_from("<9I", data, 12)
    if vk_format != 0:
        raise ValueError(f"KTX2: vkFormat {vk_format} is not Basis Universal (KHR_texture_basisu needs vkFormat 0)")
    if not (1 <= width <= MAX_KTX2_SIDE and 1 <= height <= MAX_KTX2_SIDE):
        raise ValueError(f"KTX2: size {width}x{height} is outside 1..{MAX_KTX2_SIDE}")
    if depth or layers > 1 or faces != 1:
        raise ValueError(f"KTX2: not a single 2D image (depth {depth}, layers {layers}, faces {faces})")
    if levels > max(width, height).bit_length():
        raise ValueError(f"KTX2: {levels} mip levels for a {width}x{height} image")
    if scheme not in BASIS_MODELS:
        raise ValueError(f"KTX2: supercompression scheme {scheme} is not one KHR_texture_basisu allows (BasisLZ, none, Zstandard)")
    head = Ktx2Header(width, height, max(levels, 1), scheme)
    level_index = _ktx2_ranges(data, head.levels)
    model = data[struct.unpack_from("<I", data, 48)[0] + 12]
    if model != BASIS_MODELS[scheme]:
        raise ValueError(f"KTX2: colour model {model} with supercompression scheme {scheme} is neither ETC1S nor UASTC")
    if scheme != 1:
        _uastc_levels(head, level_index)
    return head


def _ktx2_ranges(data: bytes, levels: int) -> list[tuple[int, int, int]]:
    """The level index ``(offset, length, uncompressed length)``; every range the index names lies inside ``data``."""
    dfd_off, dfd_len, kvd_off, kvd_len, sgd_off, sgd_len = struct.unpack_from("<4I2Q", data, 48)
    if 80 + 24 * levels > len(data):
        raise ValueError(f"KTX2: the level index of {levels} levels runs past the end ({len(data)} bytes)")
    index = [struct.unpack_from("<3Q", data, 80 + 24 * i) for i in range(levels)]
    ranges = {"data format descriptor": (dfd_off, dfd_len), "key/value data": (kvd_off, kvd_len), "supercompression global data": (sgd_off, sgd_len)}
    ranges.update({f"level {i}": (off, length) for i, (off, length, _) in enumerate(index)})
    for what, (off, length) in ranges.items():
        if off + length > len(data):
            raise ValueError(f"KTX2: {what} (bytes {off}..{off + length}) runs past the end ({len(data)} bytes)")
        if length == 0 and what.startswith("level"):
            raise ValueError(f"KTX2: {what} is empty")
    if dfd_len < 28:
        raise ValueError(f"KTX2: data format descriptor of {dfd_len} bytes is too short")
    return index


def _uastc_levels(head: Ktx2Header, index: list[tuple[int, int, int]]) -> None:
    """Each UASTC level's (uncompressed) length is its 4x4 block count x 16 bytes."""
    for i, (_, length, full) in enumerate(index):
        w, h = max(1, head.width >> i), max(1, head.height >> i)
        need = -(-w // 4) * -(-h // 4) * 16
        if full != need or (head.supercompression == 0 and length != need):
            raise ValueError(f"KTX2: UASTC level {i} ({w}x{h}) declares {full} bytes, not {need}")
