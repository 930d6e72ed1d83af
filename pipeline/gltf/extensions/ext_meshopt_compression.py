"""EXT_meshopt_compression / KHR_meshopt_compression: meshoptimizer-compressed buffer views.

Read: decoded on load with the ``meshoptimizer`` package (vertex and index codecs, then
the octahedral, quaternion or exponential filter), so the reader sees a plain buffer
view of ``count * byteStride`` bytes; fallback buffers (``fallback: true``, usually no
data) are never read.  Ready Player Me, VRoid Hub and gltfpack deliver avatars this
way, so refusing them would refuse most avatars users bring.
Written: never; the output holds plain buffer views and the name leaves
``extensionsUsed``/``extensionsRequired``.
"""

from __future__ import annotations

import numpy as np

from pipeline.gltf.extensions import Extension

NAMES = ("EXT_meshopt_compression", "KHR_meshopt_compression")
EXTENSION = Extension(
    names=NAMES,
    read="decoded",
    write="never written: outputs hold plain buffer views (the name is dropped on load)",
)
MODES = {"ATTRIBUTES", "TRIANGLES", "INDICES"}
FILTERS = {"NONE", "OCTAHEDRAL", "QUATERNION", "EXPONENTIAL"}


def compression(obj: dict) -> dict | None:
    """The extension object on a buffer view or buffer, or None."""
    ext = obj.get("extensions", {})
    return next((ext[n] for n in NAMES if n in ext), None)


def decode(ext: dict, data: bytes) -> bytes:
    """The ``count * byteStride`` bytes a compressed view stands for.

    Raises
    ------
    ValueError
        When the compressed bytes do not decode (the codec reports an error code).
    """
    import meshoptimizer

    count, stride, mode = ext["count"], ext["byteStride"], ext["mode"]
    try:
        if mode == "ATTRIBUTES":
            out = meshoptimizer.decode_vertex_buffer(count, stride, data)
        elif mode == "TRIANGLES":
            out = meshoptimizer.decode_index_buffer(count, stride, data)
        else:
            out = meshoptimizer.decode_index_sequence(count, stride, data)
        raw = np.frombuffer(np.ascontiguousarray(out).tobytes(), np.uint8)
        filt = ext.get("filter", "NONE")
        if filt != "NONE":
            fn = {"OCTAHEDRAL": meshoptimizer.decode_filter_oct, "QUATERNION": meshoptimizer.decode_filter_quat, "EXPONENTIAL": meshoptimizer.decode_filter_exp}[filt]
            raw = fn(raw.copy(), count, stride)
    except RuntimeError as e:
        raise ValueError(str(e)) from None
    return np.ascontiguousarray(raw).tobytes()
