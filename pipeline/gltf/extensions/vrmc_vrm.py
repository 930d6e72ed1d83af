"""VRMC_vrm (VRM 1.0): humanoid map, expressions, first-person annotations, look-at, meta.

Read: carried verbatim in ``Asset.extensions["VRMC_vrm"]``; the humanoid map drives the
animation runtime's bone map (:func:`pipeline.anim.skeleton.resolve_bone_map`) and the
expressions drive ``expr:`` poses.  Kept through ops by :func:`remap_references`, which
:func:`pipeline.gltf.references.keep_references` calls after each op:

* ``humanoid.humanBones.*.node`` and ``firstPerson.meshAnnotations[].node`` follow their
  nodes (an annotation moves to the node its mesh was merged into);
* ``expressions.*.morphTargetBinds`` follow their morph target by name into the merged
  mesh (by index where ``prune_morphs`` removed targets around it, which keeps bound ones), so each expression still moves the same vertices; binds to parts that are gone
  are dropped with a warning;
* ``materialColorBinds`` / ``textureTransformBinds`` follow their material while it is
  still its own; ``merge`` leaves parts with such materials unmerged
  (:func:`pinned_materials`), because a colour or UV animation on a shared atlas
  material would animate every part on it.
"""

from __future__ import annotations

from pipeline.gltf.asset import Asset
from pipeline.gltf.extensions import Extension

NAME = "VRMC_vrm"
EXTENSION = Extension(
    names=(NAME,),
    read="carried in Asset.extensions; humanoid map -> bone map, expressions -> expr: poses",
    write="written back, every index remapped to the output (remap_references)",
    remap="humanoid and first-person nodes, expression morph binds (by target name), material binds",
)
MATERIAL_BINDS = ("materialColorBinds", "textureTransformBinds")


def expressions(vrm: dict) -> dict[str, dict]:
    """Every expression, preset and custom, by name."""
    ex = vrm.get("expressions") or {}
    return {**(ex.get("custom") or {}), **(ex.get("preset") or {})}


def pinned_materials(asset: Asset) -> dict[int, str]:
    """Materials an expression animates (colour or UV), with why, for ``merge`` to leave alone."""
    vrm = asset.extensions.get(NAME)
    if not isinstance(vrm, dict):
        return {}
    out = {}
    for name, e in expressions(vrm).items():
        for kind in MATERIAL_BINDS:
            for b in e.get(kind) or []:
                if isinstance(b, dict) and isinstance(b.get("material"), int):
                    out[b["material"]] = f"VRM expression {name!r} animates its material ({kind})"
    return out


def referenced_morphs(asset: Asset) -> dict[tuple[int, int], str]:
    """``(mesh, target)`` of every expression's morph binds (by node), for ``prune_morphs`` to keep."""
    vrm = asset.extensions.get(NAME)
    if not isinstance(vrm, dict):
        return {}
    out = {}
    for name, e in expressions(vrm).items():
        for b in e.get("morphTargetBinds") or []:
            node, k = b.get("node"), b.get("index")
            if isinstance(node, int) and 0 <= node < len(asset.nodes) and asset.nodes[node].mesh is not None and isinstance(k, int):
                out[(asset.nodes[node].mesh, k)] = f"VRM expression {name!r}"
    return out


def _morph_binds(binds: list, maps, where: str, warn) -> list:
    out: dict[tuple[int, int], dict] = {}
    for b in binds:
        new = maps.morph_by_node(b.get("node", -1), b.get("index", -1))
        if not new:
            warn(f"{where}: morph bind on node {b.get('node')} target {b.get('index')} dropped: that part is gone")
        for n, k in new:
            prev = out.get((n, k))
            if prev is None or b.get("weight", 1.0) > prev.get("weight", 1.0):
                out[(n, k)] = {**b, "node": n, "index": k}
    return list(out.values())


def _material_binds(binds: list, maps, where: str, warn) -> list:
    out = []
    for b in binds:
        m = b.get("material", -1)
        new = maps.materials.get(m, [])
        if not new or m in maps.merged_materials:
            warn(f"{where}: bind on material {m} dropped: the material is gone or shared with other parts")
            continue
        out.append({**b, "material": new[0]})
    return out


def _annotations(items: list, maps, warn) -> list:
    out: dict[int, dict] = {}
    for a in items:
        for n in maps.nodes.get(a.get("node", -1), []):
            if maps.new_asset.nodes[n].mesh is None:
                continue
            if n in out and out[n].get("type") != a.get("type"):
                warn(f"VRMC_vrm.firstPerson: node {n} merges parts annotated {out[n].get('type')!r} and {a.get('type')!r}; kept the first")
                continue
            out[n] = {**a, "node": n}
    return list(out.values())


def remap_references(asset: Asset, maps, warn) -> None:
    """Point every index of the VRMC_vrm object at what it referenced before the op."""
    vrm = asset.extensions.get(NAME)
    if not isinstance(vrm, dict):
        return
    bones = (vrm.get("humanoid") or {}).get("humanBones") or {}
    for bone, v in list(bones.items()):
        new = maps.node(v.get("node", -1)) if isinstance(v, dict) else None
        if new is None:
            warn(f"VRMC_vrm.humanoid.{bone}: its node is gone; bone dropped")
            del bones[bone]
        else:
            v["node"] = new
    fp = vrm.get("firstPerson")
    if isinstance(fp, dict) and isinstance(fp.get("meshAnnotations"), list):
        fp["meshAnnotations"] = _annotations(fp["meshAnnotations"], maps, warn)
    for name, e in expressions(vrm).items():
        where = f"VRMC_vrm.expressions.{name}"
        if isinstance(e.get("morphTargetBinds"), list):
            e["morphTargetBinds"] = _morph_binds(e["morphTargetBinds"], maps, where, warn)
        for kind in MATERIAL_BINDS:
            if isinstance(e.get(kind), list):
                e[kind] = _material_binds(e[kind], maps, where, warn)
