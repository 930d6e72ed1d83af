"""EXT_texture_webp: a texture whose image is WebP (``extensions.EXT_texture_webp.source``).

Read: carried in ``Texture.extensions``; the WebP image is the one decoders use (Pillow
decodes WebP), the core ``source`` being only an optional PNG/JPEG fallback.  gltfpack
``-tw`` and glTF-Transform's ``webp`` write avatars this way, so reading only the fallback
(or nothing when there is none) rendered them white and merged them into blank atlases.
An op that drops or reorders images must remap ``source`` here too (:func:`remap`).
"""

from __future__ import annotations

from pipeline.gltf.asset import Texture
from pipeline.gltf.extensions import Extension

NAME = "EXT_texture_webp"
EXTENSION = Extension(
    names=(NAME,),
    read="carried in Texture.extensions; its source is the image decoders read",
    write="written back as loaded",
    remap="the image index in the texture's extension object (remap)",
)


def image_of(tex: Texture) -> int | None:
    """The image to decode for ``tex``: the WebP source when there is one, else the core source."""
    ext = tex.extensions.get(NAME)
    return ext["source"] if isinstance(ext, dict) and ext.get("source") is not None else tex.source


def images_of(tex: Texture) -> set[int]:
    """Every image ``tex`` refers to (fallback and WebP), for pruning."""
    ext = tex.extensions.get(NAME)
    webp = ext.get("source") if isinstance(ext, dict) else None
    return {i for i in (tex.source, webp) if i is not None}


def remap(tex: Texture, img_map: dict[int, int]) -> None:
    """Rewrite the WebP image index after images were dropped or reordered."""
    ext = tex.extensions.get(NAME)
    if isinstance(ext, dict) and ext.get("source") is not None:
        ext["source"] = img_map[ext["source"]]
