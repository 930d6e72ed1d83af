"""Drop what nothing uses any more (meshes, materials, textures, images, samplers).

Ops that replace or remove geometry leave orphans behind; pruning them keeps texture
memory honest in the budget and the output small.  Indices are remapped everywhere
they appear.  Joints are never pruned (skins reference them).
"""

from __future__ import annotations

from pipeline.gltf.asset import Asset
from pipeline.gltf.extensions import remap_texture_images, texture_images
from pipeline.gltf.extensions.khr_materials import texture_infos


def prune(asset: Asset) -> dict:
    """Remove unused meshes/materials/textures/images/samplers; returns counts removed."""
    used_meshes = sorted({n.mesh for n in asset.nodes if n.mesh is not None})
    mesh_map = {old: new for new, old in enumerate(used_meshes)}
    removed = {"meshes": len(asset.meshes) - len(used_meshes)}
    asset.meshes = [asset.meshes[i] for i in used_meshes]
    for n in asset.nodes:
        if n.mesh is not None:
            n.mesh = mesh_map[n.mesh]
    used_mats = sorted({p.material for m in asset.meshes for p in m.primitives if p.material is not None})
    mat_map = {old: new for new, old in enumerate(used_mats)}
    removed["materials"] = len(asset.materials) - len(used_mats)
    asset.materials = [asset.materials[i] for i in used_mats]
    for m in asset.meshes:
        for p in m.primitives:
            if p.material is not None:
                p.material = mat_map[p.material]
    used_tex = sorted({ref.index for mat in asset.materials for ref in mat.texture_refs().values()} | _ext_texture_indices(asset))
    tex_map = {old: new for new, old in enumerate(used_tex)}
    removed["textures"] = len(asset.textures) - len(used_tex)
    asset.textures = [asset.textures[i] for i in used_tex]
    for mat in asset.materials:
        for ref in mat.texture_refs().values():
            ref.index = tex_map[ref.index]
        _remap_ext_textures(mat.extensions, tex_map)
    used_img = sorted(set().union(*(texture_images(t) for t in asset.textures)))
    img_map = {old: new for new, old in enumerate(used_img)}
    removed["images"] = len(asset.images) - len(used_img)
    asset.images = [asset.images[i] for i in used_img]
    used_smp = sorted({t.sampler for t in asset.textures if t.sampler is not None})
    smp_map = {old: new for new, old in enumerate(used_smp)}
    removed["samplers"] = len(asset.samplers) - len(used_smp)
    asset.samplers = [asset.samplers[i] for i in used_smp]
    for t in asset.textures:
        remap_texture_images(t, img_map)
        if t.source is not None:
            t.source = img_map[t.source]
        if t.sampler is not None:
            t.sampler = smp_map[t.sampler]
    return removed


def _ext_texture_indices(asset: Asset) -> set[int]:
    """Textures referenced from material extensions (KHR_materials_* textureInfo objects)."""
    return {ti["index"] for mat in asset.materials for ti in texture_infos(mat.extensions) if 0 <= ti["index"] < len(asset.textures)}


def _remap_ext_textures(ext: dict, tex_map: dict[int, int]) -> None:
    for ti in texture_infos(ext):
        if ti["index"] in tex_map:
            ti["index"] = tex_map[ti["index"]]
