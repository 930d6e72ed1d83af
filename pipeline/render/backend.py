"""Offscreen OpenGL rendering: one cached pyrender renderer, patched shaders, supersampling.

Why this module exists
----------------------
* Headless CI has no display: ``PYOPENGL_PLATFORM=egl`` (Mesa llvmpipe works without a
  GPU) must be set *before* PyOpenGL is imported, so it is set here when unset and every
  pyrender import in the package goes through :func:`pyrender_module`.
* Creating an EGL context costs far more than a frame, so one ``OffscreenRenderer`` is
  kept per process and resized on demand.
* pyrender has no alpha test (``MASK`` renders like ``BLEND``), shades the back faces of
  double-sided cards with the front normal, ignores vertex tangents (it tests a
  ``HAS_TANGENTS`` define it never sets, so normal maps always take a right-handed
  screen-space frame), encodes its output with a 2.2 power although it decodes textures
  with the sRGB curve (sRGB 20/255 rendered as 27/255 under unit light), scales the
  diffuse lobe by 0.96 on top of glTF's ``1 - F`` (4 % dark), multiplies
  ``emissiveFactor`` in twice, and allows only 4 lights of a kind.  The last three were
  found by the Cycles cross-check (:mod:`pipeline.render.cycles`).  We keep pyrender but
  give *our* renderer instance a shader cache that serves a patched ``mesh.frag`` (an
  alpha test of the sampled alpha against the material's cutoff, compiled in; flipped
  normals on back faces; the vertex TBN wherever tangents are uploaded; the sRGB curve;
  glTF's diffuse and emissive terms) and a depth shader that drops ``MASK``/``BLEND``
  primitives from shadow maps, and we raise the light limit.
  The patch is generated from the installed pyrender shader text, so it follows the
  installed version; if the anchors are missing we fail with a clear message.
"""

from __future__ import annotations

import atexit
import os
import shutil
import tempfile
import types
from pathlib import Path

import numpy as np

MAX_LIGHTS_PER_KIND = 8
"""Per-kind light limit we compile shaders for (pyrender's default is 4; six_point needs 6)."""

_STATE: dict = {}


def pyrender_module():
    """Import pyrender with a headless GL platform chosen when the user chose none."""
    os.environ.setdefault("PYOPENGL_PLATFORM", "egl")
    if "infty" not in np.__dict__:  # pyrender 0.1.45 still uses the alias NumPy 2 removed
        np.infty = np.inf
    import pyrender
    import pyrender.renderer as prr

    prr.MAX_N_LIGHTS = max(prr.MAX_N_LIGHTS, MAX_LIGHTS_PER_KIND)
    return pyrender


_MASK_PATCH = """
#ifdef ALPHA_MASK
    if (frag_color.a < ALPHA_CUTOFF) discard;
    frag_color.a = 1.0;
#endif
"""


_SRGB_ENCODE = """
vec3 srgb_encode(vec3 c)
{
    c = clamp(c, 0.0, 1.0);
    return mix(c * 12.92, 1.055 * pow(c, vec3(1.0 / 2.4)) - 0.055, step(vec3(0.0031308), c));
}
"""

_REPLACEMENTS = (
    # back faces of double-sided cards shade with their own side's normal
    ("vec3 n = normalize(get_normal());", "vec3 n = normalize(gl_FrontFacing ? get_normal() : -get_normal());"),
    # the vertex shader's tbn exists exactly when tangents are uploaded
    ("#ifndef HAS_TANGENTS", "#ifndef TANGENT_LOC"),
    # glTF's BRDF weighs the diffuse lobe by (1 - F) once; pyrender also scaled it by 0.96
    # first, 4 % darker than the spec and than Cycles under the same light
    ("base_color.rgb * (1 - min_roughness)", "base_color.rgb"),
    # encode with the curve textures are decoded with
    ("pow(color.xyz, vec3(1.0/2.2))", "srgb_encode(color.xyz)"),
    ("void main()", _SRGB_ENCODE + "void main()"),
    # ``emissive`` already holds emissiveFactor x texture; pyrender multiplied by the factor twice
    ("color.xyz += emissive * material.emissive_factor;", "color.xyz += emissive;"),
)


def _patched_mesh_frag(text: str, path: Path) -> str:
    """pyrender's ``mesh.frag`` with :data:`_REPLACEMENTS` and the ``MASK`` alpha test applied."""
    anchor_c = "frag_color = clamp("
    missing = [old for old, _ in _REPLACEMENTS if old not in text] + ([anchor_c] if anchor_c not in text else [])
    if missing:
        raise RuntimeError(f"render: unsupported pyrender version: {path} lacks the expected shader lines {missing}")
    for old, new in _REPLACEMENTS:
        text = text.replace(old, new, 1)
    i = text.index(anchor_c)
    j = text.index(";", i) + 1
    return text[:j] + _MASK_PATCH + text[j:]


def _shader_dir() -> Path:
    """Directory holding the patched shaders (written once per process)."""
    if "shader_dir" in _STATE:
        return _STATE["shader_dir"]
    pyrender = pyrender_module()
    src = Path(pyrender.__file__).parent / "shaders"
    text = _patched_mesh_frag((src / "mesh.frag").read_text(), src / "mesh.frag")
    d = Path(tempfile.mkdtemp(prefix="avatar-pipeline-shaders-"))
    atexit.register(shutil.rmtree, d, True)
    (d / "mesh.frag").write_text(text)
    (d / "mesh_depth_noshadow.frag").write_text("#version 330 core\nout vec4 frag_color;\nvoid main()\n{\n    discard;\n}\n")
    _STATE["shader_dir"] = d
    return d


def _install_shader_cache(renderer) -> None:
    """Give one pyrender ``Renderer`` instance our shader cache (other instances untouched)."""
    from pyrender.shader_program import ShaderProgramCache

    d = _shader_dir()

    class _Cache(ShaderProgramCache):
        alpha_mode = "OPAQUE"
        alpha_cutoff = 0.5

        def get_program(self, vertex_shader, fragment_shader, geometry_shader=None, defines=None):
            defines = dict(defines or {})
            if fragment_shader == "mesh.frag":
                fragment_shader = str(d / "mesh.frag")
                if self.alpha_mode == "MASK":
                    # glTF tests factor x texture x vertex alpha, filtered, against the cutoff
                    defines["ALPHA_MASK"] = 1
                    defines["ALPHA_CUTOFF"] = f"{self.alpha_cutoff:.6f}"
            elif fragment_shader == "mesh_depth.frag" and self.alpha_mode in ("MASK", "BLEND"):
                fragment_shader = str(d / "mesh_depth_noshadow.frag")
            return super().get_program(vertex_shader, fragment_shader, geometry_shader, defines)

    cache = _Cache()
    renderer._program_cache = cache
    original = renderer._get_primitive_program

    def _get_primitive_program(self, primitive, flags, program_flags):
        mat = getattr(primitive, "material", None)
        cache.alpha_mode = getattr(mat, "alphaMode", "OPAQUE") or "OPAQUE"
        cache.alpha_cutoff = float(getattr(mat, "alphaCutoff", 0.5))
        return original(primitive, flags, program_flags)

    renderer._get_primitive_program = types.MethodType(_get_primitive_program, renderer)

    original_light_cam = renderer._get_light_cam_matrices

    def _get_light_cam_matrices(self, scene, light_node, flags):
        # pyrender fits shadow maps to the scene's bounds, so deleting the shoes would move
        # every shadow texel on the face; we fit them to the view instead (set per view).
        fixed = getattr(scene, "avatar_shadow_box", None)
        if fixed is None:
            return original_light_cam(scene, light_node, flags)
        from pyrender import DirectionalLight

        centre, s = fixed
        light = light_node.light
        pose = scene.get_pose(light_node).copy()
        P = light._get_shadow_camera(s).get_projection_matrix()
        if isinstance(light, DirectionalLight):
            pose[:3, 3] = np.asarray(centre) + pose[:3, 2] * s
        return np.linalg.inv(pose), P

    renderer._get_light_cam_matrices = types.MethodType(_get_light_cam_matrices, renderer)


def offscreen(width: int, height: int):
    """The process-wide ``OffscreenRenderer``, resized to ``width`` x ``height``."""
    pyrender = pyrender_module()
    r = _STATE.get("renderer")
    if r is None:
        r = pyrender.OffscreenRenderer(width, height)
        _install_shader_cache(r._renderer)
        _STATE["renderer"] = r
    elif (r.viewport_width, r.viewport_height) != (width, height):
        r.viewport_width, r.viewport_height = width, height
    return r


def downsample(img: np.ndarray, factor: int) -> np.ndarray:
    """Box-filter an ``(H*f, W*f, C)`` uint8 image by ``factor`` (supersampling resolve)."""
    if factor <= 1:
        return img
    h, w, c = img.shape
    h2, w2 = h // factor, w // factor
    a = img[: h2 * factor, : w2 * factor].astype(np.float32).reshape(h2, factor, w2, factor, c)
    return np.clip(np.rint(a.mean(axis=(1, 3))), 0, 255).astype(np.uint8)
