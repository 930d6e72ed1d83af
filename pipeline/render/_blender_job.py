"""Render glTF files with Blender's own glTF importer and Cycles (runs *inside* Blender's Python).

Run as ``python _blender_job.py job.json`` by an interpreter that has ``bpy``
(:mod:`pipeline.render.cycles` writes the job and starts it).  It imports only ``bpy``,
``mathutils``, ``json``, ``os`` and ``sys``: it must not import the project (whose numpy pin may
differ from the one ``bpy`` brings).  Every render starts from factory settings, so one
render cannot leak a material, light or colour setting into the next.

The job file holds ``{"renders": [{...}, ...]}``; each render has ``gltf``, ``png``,
``size`` (pixels), ``samples``, ``seed``, ``camera`` (4x4 camera-to-world in Blender's
z-up world, row-major), ``yfov`` (radians), ``znear``, ``zfar``, ``background``
(linear RGB that camera rays see), ``environment`` (linear RGB that every other ray
sees), ``specular`` (the Principled BSDFs' Specular IOR Level; 0 removes the specular
lobe) and ``sun`` (``null`` or ``{"matrix": 4x4, "strength": W/m^2}``).
"""

import json
import os
import sys

import bpy
from mathutils import Matrix


def _world(background, environment) -> None:
    """Camera rays see ``background``; lighting rays see ``environment`` (a uniform sky)."""
    world = bpy.data.worlds.new("crosscheck")
    world.use_nodes = True
    nt = world.node_tree
    nt.nodes.clear()
    out = nt.nodes.new("ShaderNodeOutputWorld")
    seen, lit = nt.nodes.new("ShaderNodeBackground"), nt.nodes.new("ShaderNodeBackground")
    seen.inputs["Color"].default_value = (*background, 1.0)
    lit.inputs["Color"].default_value = (*environment, 1.0)
    path, mix = nt.nodes.new("ShaderNodeLightPath"), nt.nodes.new("ShaderNodeMixShader")
    nt.links.new(path.outputs["Is Camera Ray"], mix.inputs["Fac"])
    nt.links.new(lit.outputs["Background"], mix.inputs[1])
    nt.links.new(seen.outputs["Background"], mix.inputs[2])
    nt.links.new(mix.outputs["Shader"], out.inputs["Surface"])
    bpy.context.scene.world = world


def _camera(r) -> None:
    data = bpy.data.cameras.new("crosscheck")
    data.sensor_fit = "VERTICAL"
    data.angle_y = r["yfov"]
    data.clip_start, data.clip_end = r["znear"], r["zfar"]
    cam = bpy.data.objects.new("crosscheck", data)
    bpy.context.scene.collection.objects.link(cam)
    cam.matrix_world = Matrix(r["camera"])
    bpy.context.scene.camera = cam


def _sun(sun) -> None:
    if not sun:
        return
    data = bpy.data.lights.new("crosscheck", "SUN")
    data.energy = sun["strength"]
    data.angle = 0.0  # a point-like sun: hard shadows and no sampling noise, as a GL directional light
    light = bpy.data.objects.new("crosscheck", data)
    bpy.context.scene.collection.objects.link(light)
    light.matrix_world = Matrix(sun["matrix"])


def _specular(level) -> None:
    if level is None:
        return
    for mat in bpy.data.materials:
        for node in mat.node_tree.nodes if mat.node_tree else ():
            if node.type == "BSDF_PRINCIPLED":
                node.inputs["Specular IOR Level"].default_value = level


def _settings(r) -> None:
    scene = bpy.context.scene
    scene.render.engine = "CYCLES"
    scene.cycles.device = "CPU"
    scene.cycles.samples = r["samples"]
    scene.cycles.seed = r["seed"]
    scene.cycles.use_adaptive_sampling = False
    scene.cycles.use_denoising = False
    scene.cycles.pixel_filter_type = "BOX"  # one-pixel box: what supersampling + box downsampling is
    scene.cycles.filter_width = 1.0
    scene.render.resolution_x = scene.render.resolution_y = r["size"]
    scene.render.resolution_percentage = 100
    scene.render.film_transparent = False
    scene.display_settings.display_device = "sRGB"
    scene.view_settings.view_transform = "Standard"  # no Filmic/AgX curve: plain sRGB encoding
    scene.view_settings.look = "None"
    scene.view_settings.exposure = 0.0
    scene.view_settings.gamma = 1.0
    scene.render.image_settings.file_format = "PNG"
    scene.render.image_settings.color_mode = "RGB"
    scene.render.image_settings.color_depth = "8"
    scene.render.filepath = r["png"]


def render(r) -> None:
    """One render of one glTF file from factory settings."""
    bpy.ops.wm.read_factory_settings(use_empty=True)
    bpy.ops.import_scene.gltf(filepath=r["gltf"])
    _world(r["background"], r["environment"])
    _camera(r)
    _sun(r["sun"])
    _specular(r["specular"])
    _settings(r)
    bpy.ops.render.render(write_still=True)


def main(argv) -> int:
    with open(argv[1]) as f:
        job = json.load(f)
    for r in job["renders"]:
        render(r)
    return 0


if __name__ == "__main__":
    code = main(sys.argv)
    sys.stdout.flush()
    sys.stderr.flush()
    # bpy 4.2 as a module can segfault while the interpreter tears it down, after
    # everything is written: leave without the teardown.
    os._exit(code)
