"""EXT_texture_webp: a texture whose image is WebP (``extensions.EXT_texture_webp.source``).

Read: carried in ``Texture.extensions``; the WebP image is the one decoders use (Pillow
decodes WebP), the core ``source`` being only an optional PNG/JPEG fallback.  gltfpack
``-tw`` and glTF-Transform's ``webp`` write avatars this way, so reading only the fallback
(or nothing when there is none) rendered them white and merged them into blank atlases.
Which image a texture shows, and the remapping an op that drops or reorders images must
do, are shared with the other image extensions
(:func:`pipeline.gltf.extensions.texture_image`, ``texture_images``, ``remap_texture_images``).

Written: as loaded, and by ``encode_textures`` with ``format = "webp"``
(:mod:`pipeline.ops.encode_textures`: lossy colour, lossless normal maps, with Pillow).
"""

from __future__ import annotations

from pipeline.gltf.extensions import Extension

NAME = "EXT_texture_webp"
EXTENSION = Extension(
    names=(NAME,),
    read="carried in Texture.extensions; its source is the image decoders read",
    write="written back as loaded; encode_textures writes it (format = webp)",
    remap="the image index in the texture's extension object (remap_texture_images)",
    image_mime="image/webp",
)
