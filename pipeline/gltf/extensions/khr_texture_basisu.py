"""KHR_texture_basisu: KTX2 / Basis Universal textures.

Refused for now: no maintained PyPI package here transcodes KTX2 to pixels, so renders,
atlases and card bakes could not see the texture (a white or constant texture would be
a silent loss).  The refusal says what to do instead; texture sizes are still read from
the KTX2 header (:func:`pipeline.gltf.images.image_size`) for when a decoder lands.
"""

from pipeline.gltf.extensions import Extension

EXTENSION = Extension(
    names=("KHR_texture_basisu",),
    read="refused",
    write="never written",
    refused_as="KTX2/Basis-compressed texture",
)
