"""Hands: SDF palm and three-phalanx fingers in a hand-local frame, mirrored for the right.

Hand-local axes: +x along the fingers from the wrist, +y the back of the hand, +z the
thumb side.  The same finger chains place the finger joints (skeleton) and the
capsules here, so joints sit inside the knuckles they bend.
"""

from __future__ import annotations

import numpy as np

from pipeline.reference import sdf as S
from pipeline.reference.geometry import Part
from pipeline.reference.skeleton import FINGER_LAYOUT, FINGERS, finger_chain


def finger_sdf(q, name):
    ch = finger_chain(name)
    r = FINGER_LAYOUT[name]["radii"]
    d = None
    for k in range(3):
        tip_r = r[k] * 0.92 if k < 2 else r[k] * 0.78
        a, b = ch[k], ch[k + 1]
        if k == 2:  # pad of the fingertip: pull the end back by its radius
            b = b - (b - a) / np.linalg.norm(b - a) * tip_r * 0.6
        c = S.capsule(q, a, b, r[k], tip_r)
        d = c if d is None else S.smin(d, c, 0.003)
    if name == "Thumb":  # thenar pad joining the thumb to the palm
        d = S.smin(d, S.ellipsoid(q, (0.032, -0.006, 0.016), (0.030, 0.014, 0.016), rot=S.rot_y(-30)), 0.006)
    return d


def palm_sdf(q):
    d = S.box(q, (0.050, 0.0, -0.002), (0.046, 0.0115, 0.040), rounding=0.011)
    d = S.smin(d, S.capsule(q, (-0.045, 0.0, -0.002), (0.012, 0.0, -0.002), 0.026, 0.028), 0.012)  # wrist
    d = S.smax(d, -S.ellipsoid(q, (0.05, -0.024, 0.0), (0.032, 0.012, 0.026)), 0.01)  # cupped palm
    return d


def hand_sdf(q):
    fingers = np.min([finger_sdf(q, f) for f in FINGERS[1:]], axis=0)
    d = S.smin(palm_sdf(q), fingers, 0.006)  # webbing only where fingers meet the palm
    return S.smin(d, finger_sdf(q, "Thumb"), 0.008)


def build_hand_local(target_tris: int, h: float = 0.0013):
    lo = np.array([-0.06, -0.04, -0.055])
    hi = np.array([0.20, 0.032, 0.10])
    return S.mesh_surface(hand_sdf, lo, hi, h, target_tris)


def region_distances(q):
    """Chain regions for skin weights: palm plus each finger's own capsules."""
    out = {"palm": palm_sdf(q)}
    for f in FINGERS:
        out[f] = finger_sdf(q, f)
    return out


def build_hands(target_tris, frames, wrists) -> list[tuple[Part, dict]]:
    """Both hands; ``frames[side]`` 3x3 hand-local -> world, ``wrists[side]`` world wrist."""
    v, f, n = build_hand_local(target_tris)
    regions = region_distances(v)
    uv = np.stack([v[:, 0] / 0.12 + 0.5, 0.5 - v[:, 2] / 0.12 + 0.5 * (v[:, 1] < 0)], axis=1) * 0.5 + np.array([0.5, 0.0])
    out = []
    for side, tag in ((1.0, "L"), (-1.0, "R")):
        p = v @ frames[side].T + wrists[side]
        faces = f if side > 0 else f[:, ::-1]
        nw = n @ frames[side].T
        out.append((Part(f"Hand.{tag}", "skin", p, faces.copy(), uv.copy(), normals=nw / np.linalg.norm(nw, axis=1, keepdims=True)), regions))
    return out
