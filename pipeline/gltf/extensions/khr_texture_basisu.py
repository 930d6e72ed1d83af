"""KHR_texture_basisu: a texture whose image is KTX2 / Basis Universal (``extensions.KHR_texture_basisu.source``).

Read: carried in ``Texture.extensions``; the KTX2 image is the one decoders use, the core
``source`` being only an optional PNG/JPEG fallback (gltfpack ``-tc`` and glTF-Transform's
``etc1s``/``uastc`` write none).  KTX2 is transcoded to RGBA8 with ``alktx2`` (Basis
Universal) after its container is checked (:func:`pipeline.gltf.images.ktx2_header`), so
renders, atlases and card bakes see the texture rather than a white one.  Ops that merge
textures write PNG atlases; the writer then drops the extension with the last KTX2 image.

Written: as loaded, and by the ``encode_textures`` op (:mod:`pipeline.ops.encode_textures`:
ETC1S or UASTC with ``alktx2``'s Basis Universal encoder, no fallback unless asked), which
also declares it in ``extensionsUsed`` (and ``extensionsRequired`` without a fallback).
"""

from __future__ import annotations

from pipeline.gltf.extensions import Extension

NAME = "KHR_texture_basisu"
EXTENSION = Extension(
    names=(NAME,),
    read="carried in Texture.extensions; its source is the image decoders read (KTX2 transcoded to RGBA8)",
    write="written back as loaded; encode_textures writes it (KTX2 images, required unless a PNG fallback is kept)",
    remap="the image index in the texture's extension object (remap_texture_images)",
    image_mime="image/ktx2",
)
