"""Taking morph targets out of a mesh, everywhere its target indices appear.

glTF addresses a mesh's targets only by position: every primitive's ``targets`` list, the
mesh's and each instancing node's default ``weights``, ``extras.targetNames`` and the
animation ``weights`` channels of the nodes that draw it.  All of these shrink together,
or the next target would take the removed one's place.  Extension JSON that names targets
by index (VRM expression binds) follows through ``Asset.morph_remaps``
(:func:`pipeline.gltf.references.keep_references`).
"""

from __future__ import annotations

import numpy as np

from pipeline.gltf.asset import Asset


def target_count(asset: Asset, mesh: int) -> int:
    return max((len(p.targets) for p in asset.meshes[mesh].primitives), default=0)


def weights_samplers(asset: Asset) -> dict[int, tuple[object, set[int]]]:
    """``id(sampler) -> (sampler, meshes whose weights it animates)``."""
    out: dict[int, tuple[object, set[int]]] = {}
    for anim in asset.animations:
        for ch in anim.channels:
            mesh = asset.nodes[ch.node].mesh if ch.path == "weights" and ch.node is not None else None
            if mesh is not None and 0 <= ch.sampler < len(anim.samplers):
                s = anim.samplers[ch.sampler]
                out.setdefault(id(s), (s, set()))[1].add(mesh)
    return out


def drop_targets(asset: Asset, mesh: int, keep: np.ndarray) -> list[int]:
    """Keep only the targets ``keep`` marks in mesh ``mesh``; returns the new index of each
    old target (-1 when removed) and records it in ``Asset.morph_remaps``.

    A weights sampler of the mesh must animate no other mesh (the caller checks,
    :func:`weights_samplers`): its output is cut to the kept columns.
    """
    m = asset.meshes[mesh]
    n = target_count(asset, mesh)
    idx = np.flatnonzero(keep)
    remap = np.full(n, -1)
    remap[idx] = np.arange(len(idx))
    for p in m.primitives:
        p.targets = [p.targets[k] for k in idx if k < len(p.targets)]
    m.weights = _cut(m.weights, idx)
    m.target_names = _cut(m.target_names, idx)
    for node in asset.nodes:
        if node.mesh == mesh:
            node.weights = _cut(node.weights, idx)
    for sampler, meshes in weights_samplers(asset).values():
        if meshes == {mesh}:
            sampler.output = np.ascontiguousarray(np.asarray(sampler.output).reshape(-1, n)[:, idx].reshape(-1))
    asset.morph_remaps.append((m, remap.tolist()))
    return remap.tolist()


def _cut(values: list | None, idx: np.ndarray) -> list | None:
    """The kept entries; ``None`` when none is left (glTF forbids empty ``weights``)."""
    out = [values[k] for k in idx if k < len(values)] if values is not None else []
    return out or None
