"""KHR_materials_* (clearcoat, sheen, transmission, volume, specular, ior, ...): carried.

The material model keeps each extension's JSON object in ``Material.extensions``.  Those
objects hold ``textureInfo`` objects (``{"index": ..., "texCoord": ...}``) that reference
textures by index, so an op that drops or re-orders textures must find and remap them:
:func:`texture_infos` walks an extensions dict for them.
"""

from __future__ import annotations

from collections.abc import Iterator

from pipeline.gltf.extensions import Extension

EXTENSION = Extension(
    names=("KHR_materials_",),
    read="carried in Material.extensions",
    write="written back as loaded",
    remap="texture indices inside textureInfo objects (see texture_infos)",
)

_TEXTURE_INFO_KEYS = {"index", "texCoord", "scale", "strength", "extensions", "extras"}


def texture_infos(obj) -> Iterator[dict]:
    """Every ``textureInfo``-shaped dict inside ``obj`` (an extensions dict), depth first."""
    if isinstance(obj, dict):
        if "index" in obj and isinstance(obj["index"], int) and any(k in obj for k in ("texCoord", "scale", "strength", "extensions")) or (set(obj) <= _TEXTURE_INFO_KEYS and "index" in obj):
            yield obj
        for v in obj.values():
            if isinstance(v, (dict, list)):
                yield from texture_infos(v)
    elif isinstance(obj, list):
        for v in obj:
            yield from texture_infos(v)
