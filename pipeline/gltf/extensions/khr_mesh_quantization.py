"""KHR_mesh_quantization: integer (normalized or not) vertex attributes.

Read: the accessor reader decodes every component type and ``normalized`` flag to float
arrays, so kernels never see quantized data.  Written: attributes are written as float
(JOINTS_* as unsigned integers), so the output does not use the extension and its name is
dropped from ``extensionsUsed``/``extensionsRequired`` on load.
"""

from pipeline.gltf.extensions import Extension

EXTENSION = Extension(
    names=("KHR_mesh_quantization",),
    read="decoded",
    write="float attributes; the name is dropped on load",
)
