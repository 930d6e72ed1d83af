"""What the document layer knows of an encoded image without decoding it: its size.

Images stay encoded in the :class:`~pipeline.gltf.asset.Asset` so that saving is lossless;
stats and budgets need only the header.  Image codecs added by extensions (WebP, KTX2)
teach this module their headers.
"""

from __future__ import annotations

import io
import struct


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
    if data[:12] == b"\xabKTX 20\xbb\r\n\x1a\n" and len(data) >= 28:
        w, h = struct.unpack("<II", data[20:28])
        return int(w), int(h)
    from PIL import Image as _PIL

    with _PIL.open(io.BytesIO(data)) as im:
        return im.size
