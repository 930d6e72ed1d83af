"""KTX2 / Basis Universal images (KHR_texture_basisu) decoded to pixels with ``alktx2``.

``alktx2`` wraps Basis Universal's transcoder, which trusts the KTX2 header: the container
is checked first (:func:`pipeline.gltf.images.ktx2_header`), so that a corrupt file is a
``ValueError`` the caller locates instead of gigabytes allocated or garbage pixels.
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
