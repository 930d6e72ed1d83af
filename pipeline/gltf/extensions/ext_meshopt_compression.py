"""EXT_meshopt_compression / KHR_meshopt_compression: meshoptimizer-compressed buffer views.

Refused for now: the reader has no meshopt decoder, and reading the fallback buffer (if
any) would give zeros instead of the mesh.  The refusal names the buffer view so the user
knows the file, not the tool, is the reason.
"""

from pipeline.gltf.extensions import Extension

EXTENSION = Extension(
    names=("EXT_meshopt_compression", "KHR_meshopt_compression"),
    read="refused",
    write="never written",
    refused_as="meshopt-compressed",
)
