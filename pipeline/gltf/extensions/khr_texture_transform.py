"""KHR_texture_transform: offset, rotation, scale and texCoord override on a textureInfo.

Carried in ``TextureRef.extensions``.  An op that bakes or atlases textures must apply it
to the UVs it samples with (:func:`matrix`, :func:`tex_coord`), because the renderer
applies it at draw time and the baked texture no longer needs it.
"""

from __future__ import annotations

import math

import numpy as np

from pipeline.gltf.asset import TextureRef
from pipeline.gltf.extensions import Extension

NAME = "KHR_texture_transform"
EXTENSION = Extension(
    names=(NAME,),
    read="carried in TextureRef.extensions",
    write="written back as loaded",
    remap="atlasing applies the transform to the UVs it bakes through (matrix, tex_coord)",
)


def matrix(ref: TextureRef | None) -> np.ndarray:
    """3x3 UV matrix of a reference's transform (identity without one)."""
    m = np.eye(3)
    if ref is None:
        return m
    t = ref.extensions.get(NAME)
    if not t:
        return m
    ox, oy = t.get("offset", (0.0, 0.0))
    r = float(t.get("rotation", 0.0))
    sx, sy = t.get("scale", (1.0, 1.0))
    c, s = math.cos(r), math.sin(r)
    return np.array([[1, 0, ox], [0, 1, oy], [0, 0, 1]]) @ np.array([[c, s, 0], [-s, c, 0], [0, 0, 1]]) @ np.diag([sx, sy, 1.0])


def tex_coord(ref: TextureRef) -> int:
    """The UV set a reference samples: the transform's ``texCoord`` override wins."""
    t = ref.extensions.get(NAME) or {}
    return int(t.get("texCoord", ref.tex_coord))
