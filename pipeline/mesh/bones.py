"""Skin joints that move nothing, and taking them out of a skin.

Platforms count a skin's joints (VRChat's *bones*), and exporters list joints no vertex
follows: MakeHuman's default rig has 51 of its 163 with zero weight (toes, face muscle
helpers).  Dropping a joint from the skin's list leaves its node in the hierarchy, so
children, animations, poses and humanoid maps that name the node are untouched; only
the skin's joint list, its inverse bind matrices and the primitives' ``JOINTS_n``
indices change.
"""

from __future__ import annotations

import numpy as np

from pipeline.gltf.asset import Asset


def skinned_meshes(asset: Asset, skin: int) -> tuple[set[int], set[int]]:
    """``(meshes drawn with this skin, those of them also drawn with another skin)``."""
    mine = {n.mesh for n in asset.nodes if n.mesh is not None and n.skin == skin}
    shared = {n.mesh for n in asset.nodes if n.mesh in mine and n.skin is not None and n.skin != skin}
    return mine, shared


def _slots(prim) -> list[tuple[str, str]]:
    return [(f"JOINTS_{k}", f"WEIGHTS_{k}") for k in range(8) if f"JOINTS_{k}" in prim.attributes and f"WEIGHTS_{k}" in prim.attributes]


def joint_weights(asset: Asset, skin: int) -> np.ndarray:
    """Summed vertex weight of each joint of ``skin`` over the primitives drawn with it."""
    total = np.zeros(len(asset.skins[skin].joints))
    for mi in skinned_meshes(asset, skin)[0]:
        for prim in asset.meshes[mi].primitives:
            for j, w in _slots(prim):
                idx = prim.attributes[j].astype(np.int64).reshape(-1)
                ok = idx < len(total)
                total += np.bincount(idx[ok], weights=prim.attributes[w].astype(np.float64).reshape(-1)[ok], minlength=len(total))
    return total


def drop_joints(asset: Asset, skin: int, drop: np.ndarray) -> None:
    """Remove the joints ``drop`` marks from ``skin`` and renumber ``JOINTS_n``.

    A slot that pointed at a dropped joint carries no weight (only unweighted joints are
    dropped), so it is pointed at joint 0, which keeps every index in range.
    """
    s = asset.skins[skin]
    keep = np.flatnonzero(~drop)
    new = np.zeros(len(s.joints), np.int64)
    new[keep] = np.arange(len(keep))
    for mi in skinned_meshes(asset, skin)[0]:
        for prim in asset.meshes[mi].primitives:
            for j, _ in _slots(prim):
                old = prim.attributes[j]
                prim.attributes[j] = new[np.minimum(old.astype(np.int64), len(new) - 1)].astype(old.dtype)
    s.joints = [s.joints[i] for i in keep]
    s.inverse_bind_matrices = np.ascontiguousarray(np.asarray(s.inverse_bind_matrices)[keep])
