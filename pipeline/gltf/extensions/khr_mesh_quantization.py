"""KHR_mesh_quantization: integer (normalized or not) vertex attributes.

Read: the accessor reader decodes every component type and ``normalized`` flag to float
arrays, so kernels never see quantized data.  Written: attributes are written as float
(JOINTS_* as unsigned integers), which the extension permits, and its name is carried in
``extensionsUsed``/``extensionsRequired`` as loaded.
"""

from pipeline.gltf.extensions import Extension

EXTENSION = Extension(
    names=("KHR_mesh_quantization",),
    read="decoded",
    write="float attributes; the extension name is carried as loaded",
)
