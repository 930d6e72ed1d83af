"""Linear blend skinning and morph targets on the CPU (vectorised numpy).

pyrender does no skinning, so renders, silhouette guards and error checks pose
meshes here.  Pure numpy: nothing from rendering is imported.
"""

from __future__ import annotations

import numpy as np

from pipeline.gltf.asset import Asset, Primitive, SubMesh


def apply_morphs(prim: Primitive, weights, attr: str = "POSITION") -> np.ndarray:
    """Base attribute plus the weighted sum of its target deltas.

    ``weights`` is a sequence aligned with ``prim.targets`` (missing entries are 0).
    """
    base = prim.attributes[attr].astype(np.float64)
    if not prim.targets or weights is None:
        return base
    w = np.zeros(len(prim.targets))
    w[: min(len(weights), len(w))] = np.asarray(weights, dtype=np.float64)[: len(w)]
    out = base.copy()
    for wi, t in zip(w, prim.targets):
        if wi != 0.0 and attr in t:
            out += wi * t[attr]
    return out


def morph_weights_by_name(asset: Asset, mesh_index: int, named: dict[str, float] | None) -> list[float] | None:
    """Morph weight vector for a mesh from ``{"blink_L": 1.0}`` (names from targetNames)."""
    mesh = asset.meshes[mesh_index]
    n = max((len(p.targets) for p in mesh.primitives), default=0)
    if n == 0:
        return None
    w = list(mesh.weights or [0.0] * n) + [0.0] * n
    w = w[:n]
    if named:
        names = mesh.target_names or []
        for k, v in named.items():
            if k in names:
                w[names.index(k)] = float(v)
    return w


def joint_matrices(asset: Asset, skin_index: int, world: np.ndarray) -> np.ndarray:
    """Skinning matrices ``world[joint] @ inverse_bind`` per joint, ``(j, 4, 4)``."""
    skin = asset.skins[skin_index]
    return world[np.asarray(skin.joints)] @ skin.inverse_bind_matrices


def skin_points(points: np.ndarray, joints: np.ndarray, weights: np.ndarray, mats: np.ndarray) -> np.ndarray:
    """Blend ``points`` (n, 3) by per-vertex ``joints``/``weights`` (n, 4) and ``mats`` (j, 4, 4)."""
    w = weights.astype(np.float64)
    s = w.sum(axis=1, keepdims=True)
    w = np.where(s > 0, w / np.where(s > 0, s, 1), w)
    blended = np.einsum("nk,nkij->nij", w, mats[joints.astype(np.int64)])  # (n, 4, 4)
    p = np.concatenate([points, np.ones((len(points), 1))], axis=1)
    return np.einsum("nij,nj->ni", blended, p)[:, :3]


def posed_positions(
    asset: Asset,
    sm: SubMesh,
    world: np.ndarray | None = None,
    morphs: dict[str, float] | None = None,
) -> np.ndarray:
    """World-space positions of a sub-mesh for a pose.

    ``world`` holds every node's world matrix for the pose (``Asset.world_matrices``
    with local overrides); ``None`` means the rest pose.  Skinned primitives use the
    skin (the node's own transform is ignored, as glTF requires); others use the
    node's world matrix.
    """
    if world is None:
        world = asset.world_matrices()
    prim = asset.primitive(sm)
    node = asset.nodes[sm.node]
    pts = apply_morphs(prim, morph_weights_by_name(asset, sm.mesh, morphs))
    if node.skin is not None and "JOINTS_0" in prim.attributes and "WEIGHTS_0" in prim.attributes:
        mats = joint_matrices(asset, node.skin, world)
        return skin_points(pts, prim.attributes["JOINTS_0"], prim.attributes["WEIGHTS_0"], mats)
    m = world[sm.node]
    return pts @ m[:3, :3].T + m[:3, 3]
