"""KTX2 / Basis Universal images (KHR_texture_basisu) decoded to pixels and encoded, with ``alktx2``.

``alktx2`` wraps Basis Universal's transcoder, which trusts the KTX2 header: the container
is checked first (:func:`pipeline.gltf.images.ktx2_header`), so that a corrupt file is a
``ValueError`` the caller locates instead of gigabytes allocated or garbage pixels.
Encoding (:func:`encode_ktx2`) uses the same library's Basis Universal encoder.
"""

from __future__ import annotations

import io

import numpy as np
from PIL import Image as _PIL

from pipeline.gltf.images import ktx2_header


def decode_ktx2(data: bytes) -> np.ndarray:
    """Decode the first mip level of a KTX2 image to an ``(h, w, 4)`` float32 array in [0, 1].

    Texel values are returned as stored (sRGB-encoded for colour maps, as a PNG's are) with
    the first row at the top, KHR_texture_basisu's orientation.  The transcoder pads sides
    to whole 4x4 blocks, so the result is cut back to the header's size.

    Raises
    ------
    ValueError
        For a malformed container or data the transcoder rejects.
    """
    import alktx2

    head = ktx2_header(data)
    try:
        png, _ = alktx2.decode_ktx2_to_bytes(data, format="png")
    except RuntimeError as e:
        raise ValueError(f"KTX2: Basis Universal cannot transcode it ({e})") from None
    with _PIL.open(io.BytesIO(png)) as im:
        rgba = np.asarray(im.convert("RGBA"), dtype=np.float32) / 255.0
    if rgba.shape[0] < head.height or rgba.shape[1] < head.width:
        raise ValueError(f"KTX2: transcoded {rgba.shape[1]}x{rgba.shape[0]} pixels for a {head.width}x{head.height} image")
    return rgba[: head.height, : head.width]


def encode_ktx2(pixels: np.ndarray, *, codec: str, srgb: bool, quality: int, effort: int, mipmaps: bool, threads: int) -> bytes:
    """KTX2 bytes of an ``(h, w, 4)`` uint8 image, first row at the top (KHR_texture_basisu's orientation).

    Parameters
    ----------
    codec
        ``"etc1s"`` (small, blocky at low quality: colour maps) or ``"uastc"`` (about 8 bits
        per texel before Zstandard: normal maps, whose blocks ETC1S would smear).
    srgb
        Whether the texels are sRGB-encoded (colour maps) or linear data; it sets the
        data format descriptor clients read the colour space from, and the encoder's metric.
    quality, effort
        Basis Universal's 1..100 quality and 0..10 effort.
    mipmaps
        Generate the full mip chain (a real-time texture needs one: minification without
        it shimmers, and three.js then samples only level 0).
    threads
        Encoder threads.  UASTC output depends on the thread count (its Zstandard
        stream is cut per job), so it is fixed rather than taken from the machine:
        the same input and options give the same bytes everywhere.

    An image whose alpha is all 255 is stored without alpha (ETC1S then has one slice).
    """
    import alktx2

    h, w = pixels.shape[:2]
    alpha = bool((pixels[..., 3] < 255).any())
    zstd = {"zstd_supercompression_level": 18} if codec == "uastc" else {}
    try:
        return alktx2.encode_raw_rgba_to_ktx2(
            np.ascontiguousarray(pixels, dtype=np.uint8).tobytes(), w, h, alpha, codec=codec, quality=quality, effort=effort,
            srgb=srgb, linear=not srgb, mipmaps=mipmaps, threads=threads, check_for_alpha=False, force_alpha=alpha, **zstd,
        )
    except RuntimeError as e:
        raise ValueError(f"KTX2: Basis Universal cannot encode a {w}x{h} image ({e})") from None
