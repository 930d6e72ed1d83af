"""KHR_draco_mesh_compression: Draco-compressed primitives.

Refused for now: without a Draco decoder the primitive's uncompressed accessors are
placeholders, so reading them would silently give a wrong mesh.
"""

from pipeline.gltf.extensions import Extension

EXTENSION = Extension(
    names=("KHR_draco_mesh_compression",),
    read="refused",
    write="never written",
    refused_as="Draco-compressed",
)
