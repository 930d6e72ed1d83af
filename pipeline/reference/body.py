"""Low-poly body (neck, torso, legs, feet) and the sweater over it, from SDFs."""

from __future__ import annotations

import numpy as np

from pipeline.reference import sdf as S
from pipeline.reference.geometry import Part, fix_seam


def torso_sdf(p, grow=0.0):
    e = S.ellipsoid
    d = e(p, (0, 1.25, -0.008), (0.150 + grow, 0.19 + grow, 0.100 + grow))
    d = S.smin(d, e(p, (0, 1.06, 0.0), (0.128 + grow, 0.13 + grow, 0.092 + grow)), 0.05)
    d = S.smin(d, e(p, (0, 0.93, -0.006), (0.160 + grow, 0.12 + grow, 0.108 + grow)), 0.05)
    d = S.smin(d, S.capsule(p, (-0.15, 1.372, -0.016), (0.15, 1.372, -0.016), 0.052 + grow), 0.05)
    for s in (1.0, -1.0):  # a modest bust under the sweater
        d = S.smin(d, S.sphere(p, (s * 0.062, 1.245, 0.065), 0.052 + grow), 0.04)
    return d


def neck_sdf(p, r=0.0505):
    return S.capsule(p, (0, 1.36, -0.022), (0, 1.53, -0.020), r)


def leg_sdf(p, side):
    x = 0.088 * side
    d = S.capsule(p, (x, 0.90, 0.0), (x, 0.48, 0.006), 0.078, 0.053)
    d = S.smin(d, S.capsule(p, (x, 0.48, 0.006), (x * 1.02, 0.085, -0.022), 0.052, 0.036), 0.03)
    d = S.smin(d, S.ellipsoid(p, (x, 0.36, -0.018), (0.048, 0.09, 0.05)), 0.03)  # calf
    d = S.smin(d, S.box(p, (x * 1.04, 0.040, 0.045), (0.045, 0.040, 0.115), rounding=0.035), 0.03)  # shoe
    return d


def body_sdf(p):
    d = S.smin(torso_sdf(p), neck_sdf(p), 0.03)
    for s in (1.0, -1.0):
        d = S.smin(d, leg_sdf(p, s), 0.035)
    return d


def build_body(target_tris) -> tuple[Part, dict]:
    v, f, n = S.mesh_surface(body_sdf, (-0.24, -0.01, -0.17), (0.24, 1.54, 0.25), 0.011, target_tris)
    uv = np.stack([(v[:, 0] + v[:, 2]) * 3.0, 1.0 - v[:, 1] / 1.8], axis=1)
    regions = {"spine": S.smin(torso_sdf(v), neck_sdf(v), 0.03), "leftLeg": leg_sdf(v, 1.0), "rightLeg": leg_sdf(v, -1.0)}
    return Part("Body", "body", v, f, uv, normals=n), regions


def sleeve_sdf(p, bones, tag, grow=0.0):
    ua, la, hd = (bones[f"{tag}UpperArm"].head, bones[f"{tag}LowerArm"].head, bones[f"{tag}Hand"].head)
    cuff = hd - (hd - la) / np.linalg.norm(hd - la) * 0.012
    d = S.capsule(p, ua, la, 0.054 + grow, 0.044 + grow)
    d = S.smin(d, S.capsule(p, la, cuff, 0.044 + grow, 0.037 + grow), 0.01)
    return d


def sweater_sdf_parts(p, bones):
    torso = S.smax(torso_sdf(p, grow=0.014), 0.865 - p[:, 1], 0.01)
    collar = S.capsule(p, (0, 1.36, -0.024), (0, 1.425, -0.022), 0.062)
    torso = S.smin(torso, collar, 0.02)
    torso = np.maximum(torso, p[:, 1] - 1.43)
    return {"spine": torso, "leftArm": sleeve_sdf(p, bones, "left"), "rightArm": sleeve_sdf(p, bones, "right")}


def build_sweater(target_tris, bones) -> tuple[Part, dict]:
    def f(p):
        r = sweater_sdf_parts(p, bones)
        d = S.smin(r["spine"], r["leftArm"], 0.045)
        return S.smin(d, r["rightArm"], 0.045)

    v, fc, n = S.mesh_surface(f, (-0.58, 0.84, -0.16), (0.58, 1.45, 0.17), 0.0075, target_tris)
    regions = sweater_sdf_parts(v, bones)
    # knit UVs: around and along the torso or the nearer sleeve, far outside 0..1 (REPEAT)
    rep_u, rep_v = 10.0, 30.0
    u_t = (np.arctan2(v[:, 0], v[:, 2]) / (2 * np.pi) + 0.5) * rep_u
    v_t = v[:, 1] * rep_v
    u, vv = u_t.copy(), v_t.copy()
    for tag in ("left", "right"):
        ua, hd = bones[f"{tag}UpperArm"].head, bones[f"{tag}Hand"].head
        ax = (hd - ua) / np.linalg.norm(hd - ua)
        rel = v - ua
        along = rel @ ax
        perp = rel - along[:, None] * ax
        ref1 = np.array([0.0, 0.0, 1.0])
        ref2 = np.cross(ax, ref1)
        ang = np.arctan2(perp @ ref2, perp @ ref1)
        own = regions[f"{tag}Arm"] < regions["spine"]
        u = np.where(own, (ang / (2 * np.pi) + 0.5) * rep_u, u)
        vv = np.where(own, 40.0 - along * rep_v, vv)
    v2, fc2, uv2, origin = fix_seam(v, fc, np.stack([u, vv], 1), period=rep_u)
    return Part("Sweater", "sweater", v2, fc2, uv2, normals=n[origin]), {k: r[origin] for k, r in regions.items()}
