"""Skin weights from bone segments, grouped into chains with region ownership.

Plain nearest-bone weights fail on an avatar in two places: neighbouring fingers
(a finger's side is nearly as close to the next finger's bone) and the torso under
an A-pose arm.  So each vertex first chooses *chains* (a finger, the palm, the
spine, an arm) by the signed distance of the chain's own body region at that vertex
(the SDF primitives it was built from), which is sharp between parts that merely
touch; within a chain, weights blend along the bones with a falloff proportional to
the distance from the bone, which is smooth across joints.  At most four influences
are kept, tiny ones are dropped and the rest renormalised to sum to one.
"""

from __future__ import annotations

import numpy as np

AXIAL = 3.0  # how much faster weight falls off past a bone's ends than around it


def segment_distance(p, a, b):
    """Anisotropic distance to segment ``a-b``: distance past the ends counts ``AXIAL`` times."""
    ba = b - a
    L2 = max(float(ba @ ba), 1e-12)
    t = ((p - a) @ ba) / L2
    foot = a + t[:, None] * ba
    radial = np.linalg.norm(p - foot, axis=1)
    out = np.maximum(np.maximum(-t, t - 1.0), 0.0) * np.sqrt(L2)
    return np.sqrt(radial**2 + (AXIAL * out) ** 2)


def chain_weights(p, bones, chains, region_sigma=0.003, keep=4, floor=0.02, groups=None, group_sigma=None):
    W, jids = chain_dense(p, bones, chains, region_sigma, groups, group_sigma)
    return top_k(W, jids, keep, floor)


def chain_dense(p, bones, chains, region_sigma=0.003, groups=None, group_sigma=None):
    """Per-vertex ``(joints, weights)`` of shape ``(n, 4)``.

    Parameters
    ----------
    p : (n, 3) vertex positions.
    bones : dict joint index -> (head, tail) world positions of the bone segment.
    chains : list of (joint indices, region distance (n,) or None).  A vertex's affinity
        to a chain is ``exp(-(dr / region_sigma)^2)`` where ``dr`` is how far the chain's
        region distance exceeds the smallest one at that vertex.
    """
    n = len(p)
    jids = sorted(bones)
    col = {j: i for i, j in enumerate(jids)}
    D = np.stack([segment_distance(p, *bones[j]) for j in jids], axis=1)  # (n, B)
    regions = []
    for js, reg in chains:
        if reg is None:
            reg = D[:, [col[j] for j in js]].min(axis=1)
        regions.append(reg)
    R = np.stack(regions, axis=1)
    aff = np.exp(-(((R - R.min(axis=1, keepdims=True)) / region_sigma) ** 2))
    if group_sigma:
        # chains of one group (the fingers) separate more sharply among themselves
        for g, sg in group_sigma.items():
            cols = [i for i, c in enumerate(groups or []) if c == g]
            Rg = R[:, cols]
            aff[:, cols] *= np.exp(-(((Rg - Rg.min(axis=1, keepdims=True)) / sg) ** 2))
    W = np.zeros((n, len(jids)))
    for ci, (js, _) in enumerate(chains):
        cols = [col[j] for j in js]
        d = D[:, cols]
        dmin = d.min(axis=1, keepdims=True)
        sig = 0.3 * dmin + 0.006
        w = np.exp(-(((d - dmin) / sig) ** 2)) * aff[:, ci : ci + 1]
        W[:, cols] = np.maximum(W[:, cols], w)
    return W, np.array(jids)


def top_k(W, joint_ids, keep=4, floor=0.02):
    """Keep the ``keep`` largest weights per row, drop those under ``floor``, renormalise."""
    n = len(W)
    order = np.argsort(-W, axis=1, kind="stable")[:, :keep]
    w = np.take_along_axis(W, order, axis=1)
    w = w / np.maximum(w.sum(axis=1, keepdims=True), 1e-12)
    w = np.where(w < floor, 0.0, w)
    w = w / np.maximum(w.sum(axis=1, keepdims=True), 1e-12)
    j = joint_ids[order]
    j = np.where(w > 0, j, 0)
    if order.shape[1] < 4:
        pad = 4 - order.shape[1]
        j = np.concatenate([j, np.zeros((n, pad), dtype=j.dtype)], axis=1)
        w = np.concatenate([w, np.zeros((n, pad))], axis=1)
    return j.astype(np.uint16), w


def rigid(n, joint):
    j = np.zeros((n, 4), dtype=np.uint16)
    j[:, 0] = joint
    w = np.zeros((n, 4))
    w[:, 0] = 1.0
    return j, w
