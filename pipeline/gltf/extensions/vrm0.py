"""VRM (VRM 0.x, UniVRM 0.x exports and VRoid Studio before 1.0).

Read: carried in ``Asset.extensions["VRM"]``; the humanoid map drives the animation
runtime's bone map.  Kept through ops by :func:`remap_references`:

* ``humanoid.humanBones[].node``, ``firstPerson.firstPersonBone``,
  ``secondaryAnimation`` bone groups, centres and collider groups follow their nodes;
* ``firstPerson.meshAnnotations[].mesh`` and ``blendShapeMaster`` binds
  (``{mesh, index, weight}``) follow their mesh and morph target (by name) into merged
  meshes, so each blend shape still moves the same vertices;
* ``materialProperties`` (one per material, matched by name) follow their material's
  textures; ``blendShapeMaster`` material values name materials, so ``merge`` leaves
  those materials unmerged (:func:`pinned_materials`).
"""

from __future__ import annotations

from pipeline.gltf.asset import Asset
from pipeline.gltf.extensions import Extension

NAME = "VRM"
EXTENSION = Extension(
    names=(NAME,),
    read="carried in Asset.extensions; humanoid map -> bone map",
    write="written back, every index remapped to the output (remap_references)",
    remap="humanoid and spring-bone nodes, mesh annotations, blend shape binds (by target name), material texture indices",
)


def _groups(vrm: dict) -> list[dict]:
    return [g for g in ((vrm.get("blendShapeMaster") or {}).get("blendShapeGroups") or []) if isinstance(g, dict)]


def pinned_materials(asset: Asset) -> dict[int, str]:
    """Materials a blend shape group animates (``materialValues``, by material name)."""
    vrm = asset.extensions.get(NAME)
    if not isinstance(vrm, dict):
        return {}
    named = {m.name: i for i, m in enumerate(asset.materials) if m.name}
    out = {}
    for g in _groups(vrm):
        for v in g.get("materialValues") or []:
            if isinstance(v, dict) and v.get("materialName") in named:
                out[named[v["materialName"]]] = f"VRM blend shape {g.get('name')!r} animates its material"
    return out


def referenced_morphs(asset: Asset) -> dict[tuple[int, int], str]:
    """``(mesh, target)`` of every blend shape group's binds, for ``prune_morphs`` to keep."""
    vrm = asset.extensions.get(NAME)
    if not isinstance(vrm, dict):
        return {}
    return {(b["mesh"], b["index"]): f"VRM blend shape {g.get('name')!r}" for g in _groups(vrm) for b in g.get("binds") or []
            if isinstance(b, dict) and isinstance(b.get("mesh"), int) and isinstance(b.get("index"), int)}


def driven_nodes(asset: Asset) -> set[int]:
    """Nodes the secondary animation (spring bones) moves."""
    vrm = asset.extensions.get(NAME)
    sa = (vrm.get("secondaryAnimation") or {}) if isinstance(vrm, dict) else {}
    out: set = set()
    for g in sa.get("boneGroups") or []:
        out |= set(g.get("bones") or [])
    return {i for i in out if isinstance(i, int)}


def _node(maps, i, where: str, warn):
    new = maps.node(i) if isinstance(i, int) else None
    if new is None:
        warn(f"{where}: node {i} is gone")
    return new


def _binds(group: dict, maps, warn) -> list:
    out: dict[tuple[int, int], dict] = {}
    for b in group.get("binds") or []:
        new = maps.morph_by_mesh(b.get("mesh", -1), b.get("index", -1))
        if not new:
            warn(f"VRM.blendShapeMaster {group.get('name')!r}: bind on mesh {b.get('mesh')} target {b.get('index')} dropped: that part is gone")
        for m, k in new:
            out.setdefault((m, k), {**b, "mesh": m, "index": k})
    return list(out.values())


def _annotations(items: list, maps) -> list:
    out: dict[int, dict] = {}
    for a in items:
        for m in maps.meshes.get(a.get("mesh", -1), []):
            out.setdefault(m, {**a, "mesh": m})
    return list(out.values())


def _secondary(sa: dict, maps, warn) -> None:
    for gi, g in enumerate(sa.get("boneGroups") or []):
        g["bones"] = [n for n in (_node(maps, b, f"VRM.secondaryAnimation.boneGroups[{gi}]", warn) for b in g.get("bones") or []) if n is not None]
        if isinstance(g.get("center"), int) and g["center"] >= 0:
            centre = maps.node(g["center"])
            g["center"] = -1 if centre is None else centre
    for ci, c in enumerate(sa.get("colliderGroups") or []):
        new = _node(maps, c.get("node"), f"VRM.secondaryAnimation.colliderGroups[{ci}]", warn)
        if new is not None:
            c["node"] = new


def _material_properties(vrm: dict, asset: Asset, maps, warn) -> None:
    """One entry per output material, in material order (UniVRM and three-vrm read them by
    index): a material that is still its own keeps its entry, textures remapped; a merged
    one says to use its glTF material (UniVRM's ``VRM_USE_GLTFSHADER``)."""
    old = vrm.get("materialProperties")
    if not isinstance(old, list):
        return
    by_new = {new[0]: i for i, new in maps.materials.items() if new and i not in maps.merged_materials and i < len(old)}
    for i in sorted(maps.merged_materials):
        if i < len(old) and isinstance(old[i], dict) and old[i].get("shader") not in (None, "VRM_USE_GLTFSHADER"):
            warn(f"VRM.materialProperties[{i}] ({old[i].get('name')!r}, {old[i].get('shader')}): merged into an atlas; the merged material uses its glTF material")
    out = []
    for j, mat in enumerate(asset.materials):
        p = old[by_new[j]] if j in by_new and isinstance(old[by_new[j]], dict) else None
        if p is None:
            out.append({"name": mat.name or f"material{j}", "shader": "VRM_USE_GLTFSHADER", "renderQueue": -1, "floatProperties": {},
                        "vectorProperties": {}, "textureProperties": {}, "keywordMap": {}, "tagMap": {}})
            continue
        tex = p.get("textureProperties") or {}
        out.append({**p, "textureProperties": {k: maps.textures[v][0] for k, v in tex.items() if isinstance(v, int) and maps.textures.get(v)}})
    vrm["materialProperties"] = out


def remap_references(asset: Asset, maps, warn) -> None:
    """Point every index of the VRM object at what it referenced before the op."""
    vrm = asset.extensions.get(NAME)
    if not isinstance(vrm, dict):
        return
    hb = (vrm.get("humanoid") or {}).get("humanBones")
    if isinstance(hb, list):
        kept = [{**b, "node": n} for b in hb if (n := _node(maps, b.get("node"), f"VRM.humanoid.{b.get('bone')}", warn)) is not None]
        vrm["humanoid"]["humanBones"] = kept
    fp = vrm.get("firstPerson")
    if isinstance(fp, dict):
        if isinstance(fp.get("firstPersonBone"), int) and fp["firstPersonBone"] >= 0:
            head = _node(maps, fp["firstPersonBone"], "VRM.firstPerson.firstPersonBone", warn)
            fp["firstPersonBone"] = -1 if head is None else head
        if isinstance(fp.get("meshAnnotations"), list):
            fp["meshAnnotations"] = _annotations(fp["meshAnnotations"], maps)
    for g in _groups(vrm):
        g["binds"] = _binds(g, maps, warn)
    if isinstance(vrm.get("secondaryAnimation"), dict):
        _secondary(vrm["secondaryAnimation"], maps, warn)
    _material_properties(vrm, asset, maps, warn)
