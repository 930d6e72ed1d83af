"""Measure an asset: the figures ``inspect``, budgets and reports share.

How each figure is counted (so CI numbers are reproducible and comparable with the
platforms' own counters):

* ``triangles``: triangles of every drawn primitive, once per mesh instance (a mesh
  used by two nodes counts twice); points and lines count 0.
* ``vertices``: vertex count of every drawn primitive, once per instance.
* ``draw_calls``: primitives drawn per mesh instance (= ``material_slots``, VRChat's
  count).
* ``materials``: distinct materials referenced by drawn primitives.
* ``textures``: distinct textures referenced by those materials.
* ``texture_bytes``: for each distinct image used, width x height x 4 bytes x 4/3
  (a full mip chain, uncompressed RGBA8, as a GPU holds it); ``texture_mb`` is that
  in MiB (2**20 bytes).
* ``vrchat_pc_texture_mb`` / ``vrchat_mobile_texture_mb``: the same images as VRChat's
  SDK counts them, in the formats Unity imports them to (:data:`VRCHAT_BITS`), in
  decimal MB; the VRChat presets gate on these.
* ``bones``: distinct joints of the skins used by drawn nodes.
* ``morph_targets``: distinct morph target names over drawn meshes (unnamed targets
  count by index).
* ``meshes``: nodes that draw a mesh; ``skinned_meshes``: those with a skin (VRChat's
  counts).
* ``max_influences``: the most non-zero skin weights on any vertex.
* ``max_texture_size``: the largest image side; ``non_power_of_two_textures``: images
  whose sides are not powers of two.
"""

from __future__ import annotations

from pipeline.gltf.asset import Asset, SubMesh
from pipeline.gltf.extensions import texture_image
from pipeline.gltf.images import has_alpha
from pipeline.gltf.roles import roles


def _prim_influences(prim) -> int:
    import numpy as np

    ws = [prim.attributes[f"WEIGHTS_{k}"] for k in range(4) if f"WEIGHTS_{k}" in prim.attributes]
    if not ws:
        return 0
    w = np.concatenate(ws, axis=1)
    return int((w > 1e-6).sum(axis=1).max()) if len(w) else 0


def mesh_row(asset: Asset, sm: SubMesh) -> dict:
    prim = asset.primitive(sm)
    mat = asset.material_of(prim)
    node = asset.nodes[sm.node]
    return {
        "name": sm.name,
        "node_path": sm.node_path,
        "triangles": prim.triangle_count,
        "vertices": prim.vertex_count,
        "material": None if mat is None else (mat.name or f"material{prim.material}"),
        "alpha_mode": "OPAQUE" if mat is None else mat.alpha_mode,
        "skinned": node.skin is not None and "JOINTS_0" in prim.attributes,
        "morph_targets": len(prim.targets),
    }


# Bits per texel of the formats Unity imports glTF textures to for VRChat, as the SDK's
# texture-memory estimate counts them (DESIGN.md: DXT1/BC4 4, DXT5/BC5/BC7 8, RGBA32 32;
# the mip chain adds 1/3; decimal MB).  PC: RGB -> DXT1 (4), RGBA -> DXT5 (8), normal maps
# -> BC5 (8).  Mobile (Quest, Android): ASTC 6x6, 128 bits per 36 texels, alpha or not
# (the block size VRChat's Quest guide recommends; an avatar imported at 4x4 costs 2.25x).
VRCHAT_BITS = {"pc": {"rgb": 4, "rgba": 8, "normal": 8}, "mobile": {"rgb": 128 / 36, "rgba": 128 / 36, "normal": 128 / 36}}


def platform_texture_mb(asset: Asset, images: set[int], normal_maps: set[int]) -> dict[str, float]:
    """``vrchat_pc_texture_mb`` and ``vrchat_mobile_texture_mb``: texture memory as VRChat counts it."""
    out = {}
    for platform, bits in VRCHAT_BITS.items():
        total = 0.0
        for i in images:
            w, h = asset.images[i].size()
            kind = "normal" if i in normal_maps else ("rgba" if has_alpha(asset.images[i].data) else "rgb")
            total += w * h * bits[kind] / 8 * 4 / 3
        out[f"vrchat_{platform}_texture_mb"] = round(total / 1e6, 3)
    return out


def totals(asset: Asset, subs: list[SubMesh] | None = None) -> dict:
    """Totals over ``subs`` (default: everything drawn)."""
    if subs is None:
        subs = asset.submeshes()
    tri = vert = 0
    mats: set[int] = set()
    textures: set[int] = set()
    images: set[int] = set()
    normal_maps: set[int] = set()
    joints: set[int] = set()
    morphs: set[str] = set()
    nodes: set[int] = set()
    skinned_nodes: set[int] = set()
    max_infl = 0
    for sm in subs:
        prim = asset.primitive(sm)
        tri += prim.triangle_count
        vert += prim.vertex_count
        nodes.add(sm.node)
        node = asset.nodes[sm.node]
        if node.skin is not None:
            skinned_nodes.add(sm.node)
            joints.update(asset.skins[node.skin].joints)
        max_infl = max(max_infl, _prim_influences(prim))
        names = asset.meshes[sm.mesh].target_names or []
        for k in range(len(prim.targets)):
            morphs.add(names[k] if k < len(names) else f"{sm.mesh}#{k}")
        if prim.material is not None:
            mats.add(prim.material)
            for slot, ref in asset.materials[prim.material].texture_refs().items():
                textures.add(ref.index)
                src = texture_image(asset.textures[ref.index])
                if src is not None:
                    images.add(src)
                    if slot == "normalTexture":
                        normal_maps.add(src)
    tex_bytes = 0
    max_side = 0
    npot = 0
    for i in sorted(images):
        w, h = asset.images[i].size()
        tex_bytes += int(round(w * h * 4 * 4 / 3))
        max_side = max(max_side, w, h)
        if w & (w - 1) or h & (h - 1):
            npot += 1
    platform = platform_texture_mb(asset, images, normal_maps)
    return {
        "triangles": tri,
        "vertices": vert,
        "draw_calls": len(subs),
        "materials": len(mats),
        "textures": len(textures),
        "texture_bytes": tex_bytes,
        "texture_mb": round(tex_bytes / 2**20, 3),
        **platform,
        "bones": len(joints),
        "morph_targets": len(morphs),
        "meshes": len(nodes),
        "skinned_meshes": len(skinned_nodes),
        "material_slots": len(subs),
        "max_influences": max_infl,
        "max_texture_size": max_side,
        "non_power_of_two_textures": npot,
    }


def measure(asset: Asset, file: str | None = None, with_roles: bool = False) -> dict:
    """The ``inspect --json`` document: per sub-mesh rows and totals.

    ``with_roles`` adds ``"role"`` and ``"role_by"`` (what gave the role away) to each row;
    off by default because classifying unnamed parts reads their geometry.
    """
    subs = asset.submeshes()
    rows = [mesh_row(asset, sm) for sm in subs]
    if with_roles:
        found = roles(asset)
        for row, sm in zip(rows, subs):
            row.update(role=found[sm.key].role, role_by=found[sm.key].by)
    out = {
        "file": file if file is not None else (asset.source_path or ""),
        "meshes": rows,
        "totals": totals(asset, subs),
    }
    if asset.warnings:
        out["warnings"] = list(asset.warnings)
    return out
