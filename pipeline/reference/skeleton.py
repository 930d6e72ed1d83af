"""The reference avatar's skeleton: VRM humanoid bone names, rest = bind pose.

Pose choice: a relaxed **A-pose**, upper arms 45 degrees below horizontal.  Renders of
an A-pose read as a person standing naturally (a T-pose looks like a scarecrow in
before/after diffs), shoulders deform less, and the animation runtime's IK works from
joint positions, not from an assumed T-pose.  Every joint has an identity rest
rotation (only translations), the VRM 1.0 convention, so a joint's world matrix is a
pure translation and its inverse bind matrix is the opposite translation.

Axes: metres, +Y up, the avatar faces +Z, its left is +X (glTF/VRM).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

ARM_DOWN_DEG = 45.0
FINGERS = ("Thumb", "Index", "Middle", "Ring", "Little")
SEGMENTS = ("Proximal", "Intermediate", "Distal")

# face layout shared with the face builders (head-local numbers are added to these)
HEAD_ORIGIN = np.array([0.0, 1.58, 0.0])
EYE_OFFSET = np.array([0.0315, 0.018, 0.066])  # left eye centre relative to HEAD_ORIGIN
EYE_RADIUS = 0.0122
JAW_PIVOT = np.array([0.0, 1.568, -0.004])


def _arm_dir(side: float) -> np.ndarray:
    t = np.radians(ARM_DOWN_DEG)
    return np.array([side * np.cos(t), -np.sin(t), 0.0])


def hand_frame(side: float) -> np.ndarray:
    """3x3 matrix mapping hand-local axes (x along fingers, y back of hand, z thumb side) to world."""
    t = np.radians(ARM_DOWN_DEG)
    c, s = np.cos(t), np.sin(t)
    # left: rotate the T-pose frame (x out, y up, z forward) about +Z by -45 deg
    rz = np.array([[c, s, 0], [-s, c, 0], [0, 0, 1.0]])
    if side < 0:
        mirror = np.diag([-1.0, 1.0, 1.0])
        return mirror @ rz
    return rz


# hand-local finger layout: base (knuckle / thumb CMC), phalanx lengths, radii, curl (deg)
FINGER_LAYOUT = {
    "Thumb": dict(base=(0.024, -0.010, 0.018), dir=(0.62, -0.28, 0.73), lengths=(0.040, 0.032, 0.026), radii=(0.0115, 0.0098, 0.0088), curl=(8, 12, 12)),
    "Index": dict(base=(0.092, 0.0, 0.0265), dir=(1.0, 0.0, 0.10), lengths=(0.042, 0.025, 0.020), radii=(0.0083, 0.0076, 0.0069), curl=(10, 18, 12)),
    "Middle": dict(base=(0.095, 0.001, 0.0075), dir=(1.0, 0.0, 0.01), lengths=(0.046, 0.028, 0.021), radii=(0.0086, 0.0079, 0.0072), curl=(12, 20, 12)),
    "Ring": dict(base=(0.090, 0.0, -0.0115), dir=(1.0, 0.0, -0.09), lengths=(0.043, 0.027, 0.020), radii=(0.0081, 0.0074, 0.0067), curl=(14, 22, 12)),
    "Little": dict(base=(0.082, -0.002, -0.0295), dir=(1.0, 0.0, -0.20), lengths=(0.034, 0.020, 0.018), radii=(0.0071, 0.0065, 0.0059), curl=(16, 24, 12)),
}


def finger_chain(name: str) -> np.ndarray:
    """Hand-local joint positions of a finger: 3 joints plus the tip, ``(4, 3)``."""
    lay = FINGER_LAYOUT[name]
    p = np.array(lay["base"], dtype=np.float64)
    d = np.array(lay["dir"], dtype=np.float64)
    d /= np.linalg.norm(d)
    # curl about the axis perpendicular to the finger within the palm plane
    axis = np.cross(d, [0.0, 1.0, 0.0]) if name != "Thumb" else np.cross(d, [0.25, 1.0, -0.2])
    axis /= np.linalg.norm(axis)
    out = [p.copy()]
    ang = 0.0
    for length, curl in zip(lay["lengths"], lay["curl"]):
        ang += np.radians(curl)
        dd = _rotate(d, axis, -ang)
        p = p + length * dd
        out.append(p.copy())
    return np.array(out)


def _rotate(v, axis, ang):
    axis = axis / np.linalg.norm(axis)
    return v * np.cos(ang) + np.cross(axis, v) * np.sin(ang) + axis * (axis @ v) * (1 - np.cos(ang))


@dataclass
class Bone:
    name: str
    parent: str | None
    head: np.ndarray  # world position of the joint
    tail: np.ndarray  # world position of the segment end (for weights)


def build_bones() -> list[Bone]:
    """All bones, parents before children."""
    B: list[Bone] = []

    def add(name, parent, head, tail):
        B.append(Bone(name, parent, np.asarray(head, dtype=np.float64), np.asarray(tail, dtype=np.float64)))

    hips = (0.0, 0.95, 0.0)
    spine = (0.0, 1.05, -0.005)
    chest = (0.0, 1.17, -0.01)
    upper = (0.0, 1.30, -0.012)
    neck = (0.0, 1.435, -0.018)
    head = (0.0, 1.522, -0.012)
    add("hips", None, hips, spine)
    add("spine", "hips", spine, chest)
    add("chest", "spine", chest, upper)
    add("upperChest", "chest", upper, neck)
    add("neck", "upperChest", neck, head)
    add("head", "neck", head, (0.0, 1.70, 0.0))
    eye_l = HEAD_ORIGIN + EYE_OFFSET
    for side, tag in ((1.0, "left"), (-1.0, "right")):
        e = eye_l * np.array([side, 1, 1])
        add(f"{tag}Eye", "head", e, e + np.array([0, 0, EYE_RADIUS]))
    add("jaw", "head", JAW_PIVOT, (0.0, 1.495, 0.085))
    for side, tag in ((1.0, "left"), (-1.0, "right")):
        S = np.array([side, 1.0, 1.0])
        sh = np.array((0.022, 1.392, -0.004)) * S
        ua = np.array((0.168, 1.388, -0.014)) * S
        d = _arm_dir(side)
        la = ua + 0.280 * d
        hd = la + 0.250 * d
        add(f"{tag}Shoulder", "upperChest", sh, ua)
        add(f"{tag}UpperArm", f"{tag}Shoulder", ua, la)
        add(f"{tag}LowerArm", f"{tag}UpperArm", la, hd)
        R = hand_frame(side)
        add(f"{tag}Hand", f"{tag}LowerArm", hd, hd + R @ np.array([0.085, 0.0, 0.004]))
        for fname in FINGERS:
            ch = finger_chain(fname) @ R.T + hd
            parent = f"{tag}Hand"
            for k, seg in enumerate(SEGMENTS):
                nm = f"{tag}{fname}{seg}"
                add(nm, parent, ch[k], ch[k + 1])
                parent = nm
    for side, tag in ((1.0, "left"), (-1.0, "right")):
        x = 0.088 * side
        add(f"{tag}UpperLeg", "hips", (x, 0.905, 0.0), (x, 0.48, 0.006))
        add(f"{tag}LowerLeg", f"{tag}UpperLeg", (x, 0.48, 0.006), (x * 1.02, 0.078, -0.024))
        add(f"{tag}Foot", f"{tag}LowerLeg", (x * 1.02, 0.078, -0.024), (x * 1.05, 0.022, 0.105))
        add(f"{tag}Toes", f"{tag}Foot", (x * 1.05, 0.022, 0.105), (x * 1.06, 0.015, 0.16))
    return B


def bone_index(bones: list[Bone]) -> dict[str, int]:
    return {b.name: i for i, b in enumerate(bones)}
