"""Index references inside extension JSON, kept right across an op.

Vendor extensions (VRM above all) point at nodes, meshes, morph targets, materials and
textures by index from JSON the document model does not interpret.  Ops remove, merge
and re-order those objects, so after an op every such index could name the wrong
thing.  Rather than teach every op every extension, :func:`keep_references` notes which
objects sat at which index before an op and, after it, finds each object again by
identity (or the objects it was merged into, recorded by the op in
``Asset.successors``; morph targets it removed from a mesh, in ``Asset.morph_remaps``) and hands the old -> new index maps to every extension module
that defines ``remap_references(asset, maps, warn)``.  What an extension cannot keep (a bind on a
part that is gone) is dropped through ``warn``, never silently.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from functools import cache

from pipeline.gltf.asset import Asset
from pipeline.gltf.extensions import EXTENSION_MODULES


@dataclass
class Maps:
    """Old index -> new indices (several when an object was split or merged; none when gone)."""

    nodes: dict[int, list[int]]
    meshes: dict[int, list[int]]
    materials: dict[int, list[int]]
    textures: dict[int, list[int]]
    merged_materials: set[int]  # old materials that now live in a material other parts share
    old_meshes: list
    old_names: list[list[str]]  # morph target labels of each old mesh (Mesh.target_labels)
    old_node_mesh: list[int | None]
    new_asset: Asset
    morphs: dict[int, list[int]]  # old mesh -> new index of each old target (-1: removed), for meshes an op pruned

    def node(self, i: int) -> int | None:
        """The node ``i`` now is (itself when it survives, else the first it was merged into)."""
        new = self.nodes.get(i, [])
        return new[0] if new else None

    def _morph_in(self, old_mesh: int, k: int, new_mesh: int) -> int | None:
        """Target ``k`` of old mesh ``old_mesh`` in new mesh ``new_mesh``: in the same mesh
        object the same index (or where pruning moved it), else by label (merged meshes keep
        the parts' target labels)."""
        if self.new_asset.meshes[new_mesh] is self.old_meshes[old_mesh]:
            remap = self.morphs.get(old_mesh)
            if remap is None:
                return k
            return remap[k] if 0 <= k < len(remap) and remap[k] >= 0 else None
        names, target = self.old_names[old_mesh], self.new_asset.meshes[new_mesh].target_labels(new_mesh)
        return target.index(names[k]) if k < len(names) and names[k] in target else None

    def morph_by_mesh(self, mesh: int, k: int) -> list[tuple[int, int]]:
        """``(new mesh, new target)`` pairs that morph target ``k`` of old ``mesh`` became (by name)."""
        out = []
        for j in self.meshes.get(mesh, []):
            nk = self._morph_in(mesh, k, j)
            if nk is not None:
                out.append((j, nk))
        return out

    def morph_by_node(self, node: int, k: int) -> list[tuple[int, int]]:
        """``(new node, new target)`` pairs for target ``k`` of the mesh old ``node`` drew."""
        old_mesh = self.old_node_mesh[node] if 0 <= node < len(self.old_node_mesh) else None
        if old_mesh is None:
            return []
        out = []
        for n in self.nodes.get(node, []):
            m = self.new_asset.nodes[n].mesh
            if m is None:
                continue
            nk = self._morph_in(old_mesh, k, m)
            if nk is not None:
                out.append((n, nk))
        return out


def _follow(obj, successors: list[tuple[object, object]]) -> list:
    """``obj`` and everything it was merged into, transitively, in order."""
    out, todo, seen = [], [obj], set()
    while todo:
        o = todo.pop(0)
        if id(o) in seen:
            continue
        seen.add(id(o))
        out.append(o)
        todo += [new for old, new in successors if old is o]
    return out


def _index_map(old: list, new: list, successors) -> dict[int, list[int]]:
    where = {id(o): i for i, o in enumerate(new)}
    return {i: [where[id(o)] for o in _follow(obj, successors) if id(o) in where] for i, obj in enumerate(old)}


@cache
def _hooks(name: str) -> tuple[Callable, ...]:
    mods = (importlib.import_module(f"pipeline.gltf.extensions.{m}") for m in EXTENSION_MODULES)
    return tuple(getattr(m, name) for m in mods if hasattr(m, name))


def pinned_materials(asset: Asset) -> dict[int, str]:
    """Materials an extension animates by index (VRM expression colour/UV binds), with why:
    merging them into a shared atlas material would animate every part on it."""
    out: dict[int, str] = {}
    for hook in _hooks("pinned_materials"):
        out.update(hook(asset))
    return out


def driven_nodes(asset: Asset) -> set[int]:
    """Nodes an extension moves at run time (VRM spring bones, constraints): never unused joints."""
    out: set[int] = set()
    for hook in _hooks("driven_nodes"):
        out |= hook(asset)
    return out


def referenced_morphs(asset: Asset) -> dict[tuple[int, int], str]:
    """``(mesh, target)`` pairs an extension addresses (VRM expression binds), with why:
    removing such a target would break the expression."""
    out: dict[tuple[int, int], str] = {}
    for hook in _hooks("referenced_morphs"):
        out.update(hook(asset))
    return out


def _maps(asset: Asset, before: dict[str, list]) -> Maps:
    succ = asset.successors
    where = {id(m): i for i, m in enumerate(before["meshes"])}
    mats = _index_map(before["materials"], asset.materials, succ)
    shared = {i for i, new in mats.items() if new and asset.materials[new[0]] is not before["materials"][i]}
    return Maps(
        nodes=_index_map(before["nodes"], asset.nodes, succ),
        meshes=_index_map(before["meshes"], asset.meshes, succ),
        materials=mats,
        textures=_index_map(before["textures"], asset.textures, succ),
        merged_materials=shared,
        old_meshes=before["meshes"],
        old_names=before["names"],
        old_node_mesh=before["node_mesh"],
        new_asset=asset,
        morphs={where[id(m)]: list(remap) for m, remap in asset.morph_remaps if id(m) in where},
    )


def _unchanged(asset: Asset, before: dict[str, list]) -> bool:
    if asset.successors or asset.morph_remaps or before["node_mesh"] != [n.mesh for n in asset.nodes]:
        return False
    for key in ("nodes", "meshes", "materials", "textures"):
        now = getattr(asset, key)
        if len(now) != len(before[key]) or any(a is not b for a, b in zip(now, before[key])):
            return False
    return before["names"] == [m.target_labels(i) for i, m in enumerate(asset.meshes)]


@contextmanager
def keep_references(asset: Asset, warnings: list[str] | None = None) -> Iterator[None]:
    """Run an op inside this and the extensions' index references still hold after it.

    Parameters
    ----------
    asset : Asset
        The asset the op modifies.
    warnings : list of str, optional
        Gets one line for each reference an extension had to drop.
    """
    before = {
        "nodes": list(asset.nodes),
        "meshes": list(asset.meshes),
        "materials": list(asset.materials),
        "textures": list(asset.textures),
        "names": [m.target_labels(i) for i, m in enumerate(asset.meshes)],
        "node_mesh": [n.mesh for n in asset.nodes],
    }
    asset.successors = []
    asset.morph_remaps = []
    yield
    if not _unchanged(asset, before):
        maps = _maps(asset, before)
        sink = warnings.append if warnings is not None else asset.warnings.append
        for remap in _hooks("remap_references"):
            remap(asset, maps, sink)
    asset.successors = []
    asset.morph_remaps = []
