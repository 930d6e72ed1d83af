"""KHR_draco_mesh_compression: Draco-compressed primitives, decoded on load with DracoPy.

The primitive's accessors describe the decoded data (type, count, min/max) but hold none;
the Draco stream in ``extensions.KHR_draco_mesh_compression.bufferView`` maps each
attribute semantic to a Draco attribute id.  Decoding gives the attributes and the
triangle list; the reader then checks them as it checks any accessor.
Written: never; outputs are uncompressed and the name is dropped on load.
"""

from __future__ import annotations

import numpy as np

from pipeline.gltf.extensions import Extension

NAME = "KHR_draco_mesh_compression"
EXTENSION = Extension(
    names=(NAME,),
    read="decoded",
    write="never written: primitives are written uncompressed (the name is dropped on load)",
)


def decode(data: bytes, ids: dict[str, int]) -> tuple[dict[str, np.ndarray], np.ndarray]:
    """``(semantic -> array as stored, flat triangle indices)`` of a Draco stream.

    Raises
    ------
    ValueError
        When the stream does not decode or lacks an attribute id the primitive names.
    """
    import DracoPy

    try:
        mesh = DracoPy.decode(bytes(data))
    except Exception as e:  # noqa: BLE001 - the decoder raises its own types for any corrupt stream
        raise ValueError(f"{type(e).__name__}: {e}") from None
    out = {}
    for semantic, uid in ids.items():
        attr = mesh.get_attribute_by_unique_id(uid)
        if attr is None:
            raise ValueError(f"no Draco attribute {uid} for {semantic}")
        out[semantic] = np.asarray(attr["data"]).reshape(len(mesh.points), -1)
    faces = np.asarray(mesh.faces, dtype=np.uint32).reshape(-1) if getattr(mesh, "faces", None) is not None else np.zeros(0, np.uint32)
    return out, faces
