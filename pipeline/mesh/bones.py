"""Skin joints that move nothing or little, and taking them out of a skin.

Platforms count a skin's joints (VRChat's *bones*), and exporters list joints no vertex
follows: MakeHuman's default rig has 51 of its 163 with zero weight (toes, face muscle
helpers).  Dropping a joint from the skin's list leaves its node in the hierarchy, so
children, animations, poses and humanoid maps that name the node are untouched; only
the skin's joint list, its inverse bind matrices and the primitives' ``JOINTS_n``
indices change.

Joints that move little (MakeHuman's breast, tongue-side and lip-corner helpers) can give
their weight to their ancestor joint first (:func:`plan_leaf_merges`, :func:`move_weights`):
where the rest pose is the bind pose, a vertex then sits where it sat in every pose that
does not move the merged joint against its ancestor, and nothing drives such joints.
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


# --------------------------------------------------------------------------- merging
def skin_parents(asset: Asset, skin: int) -> tuple[np.ndarray, list[list[int]]]:
    """Per joint, the skin position of its nearest ancestor joint (-1 for none) and the nodes
    in between: a joint whose node parent left the skin (``drop_joints``) still has one."""
    joints = asset.skins[skin].joints
    pos = {j: k for k, j in enumerate(joints)}
    par = asset.parents()
    out, between = np.full(len(joints), -1, np.int64), []
    for k, j in enumerate(joints):
        i, path = int(par[j]), []
        while i >= 0 and i not in pos:
            path.append(i)
            i = int(par[i])
        out[k] = pos.get(i, -1)
        between.append(path)
    return out, between


def _skin_vertices(asset: Asset, skin: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Bind-space positions, joints and weights of every vertex drawn with ``skin``, slots padded to the widest."""
    rows = [(p.positions, np.hstack([p.attributes[j] for j, _ in _slots(p)]), np.hstack([p.attributes[w] for _, w in _slots(p)]))
            for mi in sorted(skinned_meshes(asset, skin)[0]) for p in asset.meshes[mi].primitives if _slots(p)]
    if not rows:
        return np.zeros((0, 3)), np.zeros((0, 4), np.int64), np.zeros((0, 4))
    width = max(j.shape[1] for _, j, _ in rows)
    pad = [(np.pad(j.astype(np.int64), ((0, 0), (0, width - j.shape[1]))), np.pad(w.astype(np.float64), ((0, 0), (0, width - w.shape[1])))) for _, j, w in rows]
    return np.concatenate([p for p, _, _ in rows]).astype(np.float64), np.concatenate([j for j, _ in pad]), np.concatenate([w for _, w in pad])


def rest_shift(verts, skin_mats: np.ndarray, member: int, target: int) -> float:
    """Largest distance (model units) a vertex of joint ``member`` moves at rest when
    ``target`` takes its weight: zero when both joints' rest skin matrices agree (rest
    pose = bind pose), the same in any pose that leaves ``member`` where it is relative
    to ``target``."""
    points, joints, weights = verts
    w = np.where(joints == member, weights, 0.0).sum(axis=1)
    rows = w > 0
    if not rows.any():
        return 0.0
    d = skin_mats[member] - skin_mats[target]
    delta = points[rows] @ d[:3, :3].T + d[:3, 3]
    return float((w[rows] * np.linalg.norm(delta, axis=1)).max())


def plan_leaf_merges(asset: Asset, skin: int, protected: set[int], max_share: float, max_shift: float) -> tuple[np.ndarray, list[dict], list[dict]]:
    """Which joints give their weight to which: ``(into, merged, refused)``.

    Deepest joints first, so a chain or a small subtree folds upward as far as its summed
    weight share (what it and everything merged into it moves, over the skin's vertex
    count) stays within ``max_share``.  A joint is a candidate only once no joint below it
    is left, when neither it nor a node between it and its ancestor joint is
    ``protected``, and when the move shifts no vertex at rest by more than ``max_shift``.
    ``into[k]`` is the joint that takes joint ``k``'s weight (``k`` itself when kept).
    """
    s = asset.skins[skin]
    verts = _skin_vertices(asset, skin)
    share = joint_weights(asset, skin) / max(len(verts[0]), 1)
    parent, between = skin_parents(asset, skin)
    mats = asset.world_matrices()[np.asarray(s.joints)] @ np.asarray(s.inverse_bind_matrices)
    into, group = np.arange(len(s.joints)), [[k] for k in range(len(s.joints))]
    below = np.bincount(parent[parent >= 0], minlength=len(s.joints))
    depth = [asset.node_path(j).count("/") for j in s.joints]
    merged, refused = [], []
    name = asset.joint_names(skin)
    for k in sorted(range(len(s.joints)), key=lambda k: -depth[k]):
        t = int(parent[k])
        if t < 0 or below[k] or s.joints[k] in protected or protected.intersection(between[k]):
            continue
        total = float(share[group[k]].sum())
        if total > max_share:
            continue
        shift = max(rest_shift(verts, mats, m, t) for m in group[k])
        if shift > max_shift:
            refused.append({"bone": name[k], "into": name[t], "rest_shift": round(shift, 6)})
            continue
        into[group[k]] = t
        group[t] += group[k]
        below[t] -= 1
        merged.append({"bone": name[k], "into": name[t], "share": round(total, 6), "bones": len(group[k])})
    return into, merged, refused


def move_weights(asset: Asset, skin: int, into: np.ndarray) -> None:
    """Give each joint's weight to ``into[joint]``: summed into that joint's slot where the
    vertex already has it (so no vertex gains an influence), renormalised to one."""
    for mi in skinned_meshes(asset, skin)[0]:
        for prim in asset.meshes[mi].primitives:
            slots = _slots(prim)
            if not slots:
                continue
            j = into[np.minimum(np.hstack([prim.attributes[a] for a, _ in slots]).astype(np.int64), len(into) - 1)]
            w = np.hstack([prim.attributes[b] for _, b in slots]).astype(np.float64)
            _sum_duplicates(j, w)
            total = w.sum(axis=1, keepdims=True)
            w = np.where(total > 0, w / np.where(total > 0, total, 1.0), w)
            for c, (a, b) in enumerate(slots):
                prim.attributes[a] = j[:, 4 * c : 4 * c + 4].astype(prim.attributes[a].dtype)
                prim.attributes[b] = w[:, 4 * c : 4 * c + 4].astype(prim.attributes[b].dtype)


def _sum_duplicates(joints: np.ndarray, weights: np.ndarray) -> None:
    """Fold every slot into the earlier weighted slot of the same joint (in place); a slot
    left without weight points at joint 0, as glTF's unused slots do."""
    n, m = joints.shape
    for b in range(1, m):
        first = np.full(n, -1)
        for a in range(b - 1, -1, -1):
            first = np.where((joints[:, a] == joints[:, b]) & (weights[:, a] > 0), a, first)
        rows = np.flatnonzero(first >= 0)
        weights[rows, first[rows]] += weights[rows, b]
        weights[rows, b] = 0.0
    joints[weights == 0] = 0
