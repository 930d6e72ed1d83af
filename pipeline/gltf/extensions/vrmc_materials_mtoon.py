"""VRMC_materials_mtoon (VRM 1.0 toon shading): carried on its material.

Read: carried in ``Material.extensions``; its texture infos (shade, shading shift,
matcap, rim, outline width, UV-animation mask) are found and remapped like those of
``KHR_materials_*`` (:func:`pipeline.gltf.extensions.khr_materials.texture_infos`).
``merge`` groups materials by their extensions, so MToon and PBR parts never share a
draw.
"""

from pipeline.gltf.extensions import Extension

EXTENSION = Extension(
    names=("VRMC_materials_mtoon",),
    read="carried in Material.extensions",
    write="written back as loaded",
    remap="texture indices inside its textureInfo objects (khr_materials.texture_infos)",
)
