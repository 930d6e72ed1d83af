"""The face: head SDF (sockets, lids, nose, lips, ears, jaw), eyes, lashes, brows.

Everything is laid out in head-local metres (origin :data:`HEAD_ORIGIN`) and shares
one eyelid parametrisation: around each eye centre a point has an azimuth ``az``
(positive towards the temple) and an elevation ``el``; the lid margins are curves
``el_u(az)`` / ``el_l(az)``.  The SDF cuts the aperture with them, the lashes are
rooted on them and the blink/squint morphs rotate lid vertices between them, so the
lids, lashes and morphs agree by construction.
"""

from __future__ import annotations

import numpy as np

from pipeline.reference import sdf as S
from pipeline.reference.geometry import Part, ribbons, superellipsoid, tubes
from pipeline.reference.skeleton import EYE_OFFSET, EYE_RADIUS, HEAD_ORIGIN

MORPHS = ("blink_L", "blink_R", "brow_raise", "brow_furrow", "squint")
"""Morph target names, in the order every face mesh stores them."""

R_IN = EYE_RADIUS + 0.0006  # eye pocket radius
R_OUT = R_IN + 0.0024  # outer surface of the lid shell
LID_W = 1.02  # half-width of the aperture (rad of azimuth)
LID_U = 0.30  # upper margin elevation at the centre (rad)
LID_L = 0.27  # lower margin depression at the centre (rad)
LID_TILT = 0.08  # canthal tilt: outer corner higher
MOUTH_Y = -0.0558  # head-local height of the lip seam
SLIT = 0.0014  # half-height of the lip seam
SQUINT = (0.18, 0.50)  # squint: fractions of the way the upper / lower lids close


def eye_centre(side: float) -> np.ndarray:
    """Head-local centre of the eye on ``side`` (+1 left, -1 right)."""
    return EYE_OFFSET * np.array([side, 1.0, 1.0])


def lid_margins(az):
    """Upper and lower margin elevations for azimuths ``az``."""
    t = np.clip(1.0 - (az / LID_W) ** 2, 0.0, 1.0)
    shape = t**0.8
    skew = 1.0 + 0.12 * np.clip(az / LID_W, -1, 1)  # fuller towards the temple on the upper lid
    base = LID_TILT * az
    return base + LID_U * shape * skew, base - LID_L * shape * (1.1 - 0.2 * np.clip(az / LID_W, -1, 1))


def eye_coords(q, side):
    """(r, az, el) of head-local points ``q`` around the eye on ``side``."""
    rel = q - eye_centre(side)
    x = rel[:, 0] * side
    r = np.linalg.norm(rel, axis=1)
    el = np.arctan2(rel[:, 1], rel[:, 2])
    az = np.arctan2(x, np.hypot(rel[:, 1], rel[:, 2]))
    return r, az, el


def _lid_sdf(q, side):
    r, az, el = eye_coords(q, side)
    shell = np.maximum(r - R_OUT, R_IN - r)
    eu, elw = lid_margins(az)
    inside = np.minimum(eu - el, el - elw) * r  # > 0 inside the aperture
    inside = np.where(np.abs(az) < LID_W, inside, -np.abs(np.abs(az) - LID_W) * r)
    front = -(q[:, 2] - eye_centre(side)[2] + 0.004)  # only the front of the eye
    return np.maximum(np.maximum(shell, inside), front)


def head_local_sdf(q):
    """Signed distance of the head (skin surface) at head-local points ``q``."""
    e = S.ellipsoid
    d = e(q, (0, 0.034, -0.012), (0.072, 0.088, 0.095))  # cranium
    d = S.smin(d, e(q, (0, 0.018, 0.030), (0.064, 0.070, 0.071)), 0.02)  # brow and upper face
    d = S.smin(d, e(q, (0, -0.022, 0.036), (0.058, 0.062, 0.066)), 0.02)  # midface
    d = S.smin(d, e(q, (0, -0.058, 0.026), (0.050, 0.042, 0.062)), 0.02)  # lower face / jaw
    d = S.smin(d, e(q, (0, -0.084, 0.070), (0.021, 0.015, 0.018)), 0.012)  # chin
    for s in (1.0, -1.0):
        d = S.smin(d, S.capsule(q, (s * 0.050, -0.018, -0.012), (s * 0.024, -0.086, 0.062), 0.011, 0.009), 0.012)  # jawline
        d = S.smin(d, e(q, (s * 0.040, -0.010, 0.066), (0.023, 0.016, 0.022)), 0.012)  # cheekbones
        d = S.smin(d, S.capsule(q, (s * 0.012, 0.034, 0.090), (s * 0.050, 0.037, 0.071), 0.0075, 0.006), 0.010)  # brow ridge
    d = S.smin(d, S.capsule(q, (0, -0.16, -0.024), (0, -0.03, -0.018), 0.052), 0.025)  # neck
    # nose
    d = S.smin(d, S.capsule(q, (0, 0.016, 0.091), (0, -0.021, 0.1125), 0.0062, 0.0085), 0.008)
    d = S.smin(d, S.sphere(q, (0, -0.0265, 0.1115), 0.0102), 0.006)
    for s in (1.0, -1.0):
        d = S.smin(d, e(q, (s * 0.0132, -0.0325, 0.0985), (0.0074, 0.0068, 0.0078)), 0.0045)
    # lips
    d = S.smin(d, e(q, (0, -0.0500, 0.0950), (0.0225, 0.0062, 0.0088)), 0.006)
    d = S.smin(d, e(q, (0, -0.0618, 0.0925), (0.0200, 0.0068, 0.0090)), 0.006)
    # ears
    for s in (1.0, -1.0):
        rot = S.rot_y(-s * 18.0)
        d = S.smin(d, e(q, (s * 0.073, 0.002, -0.014), (0.0085, 0.029, 0.018), rot=rot), 0.004)
        d = S.smax(d, -e(q, (s * 0.0815, -0.004, -0.010), (0.0045, 0.014, 0.0085), rot=rot), 0.002)
    # nostrils
    for s in (1.0, -1.0):
        d = S.smax(d, -e(q, (s * 0.0066, -0.0375, 0.1035), (0.0034, 0.0022, 0.0045)), 0.0015)
    # mouth: seam and cavity
    d = S.smax(d, -e(q, (0, MOUTH_Y, 0.100), (0.0235, SLIT, 0.026)), 0.0008)
    d = S.smax(d, -e(q, (0, -0.058, 0.062), (0.029, 0.015, 0.034)), 0.003)
    # orbits, lids, eye pockets
    for s in (1.0, -1.0):
        c = eye_centre(s)
        d = S.smax(d, -e(q, c + np.array([s * 0.002, 0.002, 0.0185]), (0.0225, 0.0135, 0.0160)), 0.010)
        d = S.smin(d, _lid_sdf(q, s), 0.0018)
        d = np.maximum(d, -S.sphere(q, c, R_IN))
    d = np.maximum(d, -(q[:, 1] + 0.178))  # cut under the sweater collar
    return d


# ------------------------------------------------------------------ morph fields
def _smooth(e0, e1, x):
    t = np.clip((x - e0) / (e1 - e0), 0.0, 1.0)
    return t * t * (3 - 2 * t)


def _lid_rotation(q, side, upper_frac, lower_frac):
    """Deltas that rotate upper/lower lid vertices about the eye's lateral axis.

    ``upper_frac`` / ``lower_frac``: fraction of the way each margin travels to the
    closing line ``el_l + 0.22 (el_u - el_l)``.
    """
    r, az, el = eye_coords(q, side)
    eu, elw = lid_margins(az)
    meet = elw + 0.22 * (eu - elw)
    fr = 1.0 - _smooth(R_OUT + 0.0015, R_OUT + 0.009, r)
    faz = 1.0 - _smooth(LID_W, LID_W + 0.35, np.abs(az))
    mid = 0.5 * (eu + elw)
    w_up = fr * faz * _smooth(mid - 0.02, mid + 0.06, el) * (1.0 - _smooth(eu + 0.25, eu + 1.45, el))
    w_lo = fr * faz * (1.0 - _smooth(mid - 0.06, mid + 0.02, el)) * _smooth(elw - 1.2, elw - 0.2, el)
    ang = -upper_frac * (eu - meet) * w_up + lower_frac * (meet - elw) * w_lo
    return _rotate_about_eye(q, side, ang)


def _rotate_about_eye(q, side, ang):
    rel = q - eye_centre(side)
    c, s = np.cos(ang), np.sin(ang)
    y = rel[:, 1] * c + rel[:, 2] * s  # positive angles raise the elevation
    z = -rel[:, 1] * s + rel[:, 2] * c
    out = rel.copy()
    out[:, 1] = y
    out[:, 2] = z
    return out - rel


def _brow_band(q):
    y = q[:, 1]
    return _smooth(0.026, 0.040, y) * (1.0 - _smooth(0.055, 0.095, y)) * _smooth(0.03, 0.07, q[:, 2])


def face_morphs(q):
    """Morph deltas for head-local skin points ``q`` (head, brows)."""
    out = {}
    out["blink_L"] = _lid_rotation(q, 1.0, 1.0, 1.0)
    out["blink_R"] = _lid_rotation(q, -1.0, 1.0, 1.0)
    ax = np.abs(q[:, 0])
    band = _brow_band(q)
    raise_w = band * np.exp(-(((ax - 0.032) / 0.030) ** 2))
    out["brow_raise"] = raise_w[:, None] * np.array([0.0, 0.0048, 0.0004])
    fur = band * np.exp(-(((ax - 0.016) / 0.016) ** 2))
    d = np.zeros_like(q)
    d[:, 0] = -0.0024 * np.tanh(q[:, 0] / 0.006) * fur
    d[:, 1] = -0.0026 * fur
    d[:, 2] = 0.0006 * fur
    out["brow_furrow"] = d
    sq = _lid_rotation(q, 1.0, *SQUINT) + _lid_rotation(q, -1.0, *SQUINT)
    cheek_d = np.hypot(ax - 0.036, q[:, 1] + 0.010)
    cheek = np.exp(-((cheek_d / 0.014) ** 2)) * (1.0 - _smooth(0.02, 0.028, cheek_d)) * _smooth(0.05, 0.075, q[:, 2])
    sq[:, 1] += 0.003 * cheek
    out["squint"] = sq
    return out


def lash_morphs(q, roots_q, side, upper):
    """Lash deltas: each lash turns rigidly with its lid (rotation taken at its root)."""
    out = {k: np.zeros_like(q) for k in MORPHS}
    r, az, el = eye_coords(roots_q, side)
    eu, elw = lid_margins(az)
    meet = elw + 0.22 * (eu - elw)
    tag = "blink_L" if side > 0 else "blink_R"
    for name, uf, lf in ((tag, 1.0, 1.0), ("squint", *SQUINT)):
        ang = -uf * (eu - meet) if upper else lf * (meet - elw)
        out[name] = _rotate_about_eye(q, side, ang)
    return out


# ------------------------------------------------------------------ builders
def build_head(target_tris: int, h: float = 0.00125) -> Part:
    lo = np.array([-0.092, -0.182, -0.118])
    hi = np.array([0.092, 0.132, 0.130])
    v, f, n = S.mesh_surface(head_local_sdf, lo, hi, h, target_tris)
    return Part("Head", "skin", v + HEAD_ORIGIN, f, head_uv(v), normals=n)


def head_uv(q):
    """Front planar projection into the left half of the skin atlas (face painted there)."""
    u = 0.25 + q[:, 0] / 0.20
    v = 0.5 - (q[:, 1] + 0.02) / 0.32
    return np.stack([u, v], axis=1)


def uv_to_head(u, v):
    """Inverse of :func:`head_uv` (texture painting works in head-local x, y)."""
    return (u - 0.25) * 0.20, (0.5 - v) * 0.32 - 0.02


def build_eyes() -> Part:
    pieces = []
    for s in (1.0, -1.0):
        v, f, uv = superellipsoid(24, 20, (EYE_RADIUS, EYE_RADIUS, EYE_RADIUS))
        v = v @ S.rot_x(90.0).T  # +y pole -> +z (front)
        # cornea bulge
        alpha = np.arccos(np.clip(v[:, 2] / EYE_RADIUS, -1, 1))
        v *= (1.0 + 0.05 * np.clip(1 - alpha / 0.6, 0, 1) ** 2)[:, None]
        pieces.append((v + eye_centre(s) + HEAD_ORIGIN, f, uv))
    v = np.concatenate([pieces[0][0], pieces[1][0]])
    f = np.concatenate([pieces[0][1], pieces[1][1] + len(pieces[0][0])])
    uv = np.concatenate([pieces[0][2], pieces[1][2]])
    return Part("Eyes", "eye", v, f, uv)


def build_lashes(rng, n_upper=52, n_lower=23, rings=15, sides=4) -> tuple[Part, np.ndarray]:
    """Individual tapered curved tubes rooted on the lid margins of both eyes.

    Returns the part and, per vertex, the lash's (side, upper) tag for the morphs.
    """
    all_v, all_f, all_uv, morph = [], [], [], {k: [] for k in MORPHS}
    off = 0
    for s in (1.0, -1.0):
        c = eye_centre(s)
        for upper, n in ((True, n_upper), (False, n_lower)):
            t = (np.arange(n) + 0.5) / n
            az = (-0.86 + 1.78 * t) * LID_W if upper else (-0.55 + 1.43 * t) * LID_W
            az = az + rng.uniform(-0.012, 0.012, n)
            eu, elw = lid_margins(az)
            el = (eu + 0.03) if upper else (elw - 0.03)
            rr = R_OUT - 0.0006
            dirv = np.stack([s * np.sin(az), np.cos(az) * np.sin(el), np.cos(az) * np.cos(el)], axis=1)
            root = c + rr * dirv
            up = np.array([0.0, 1.0, 0.0]) if upper else np.array([0.0, -1.0, 0.0])
            up_t = up - (dirv @ up)[:, None] * dirv
            up_t /= np.linalg.norm(up_t, axis=1, keepdims=True)
            edge = np.clip(np.abs(az) / LID_W, 0, 1)
            length = (0.0092 if upper else 0.0048) * (1.0 - 0.5 * edge**2) * rng.uniform(0.85, 1.12, n)
            curl = (np.radians(62) if upper else np.radians(34)) * rng.uniform(0.8, 1.15, n)
            lift = np.radians(18 if upper else 10)
            sv = np.linspace(0, 1, rings)
            phi = lift + curl[:, None] * sv[None, :] ** 1.4  # angle from the eye normal towards "up"
            # integrate the direction so the tube curls
            step = length[:, None] / (rings - 1)
            d = np.cos(phi)[..., None] * dirv[:, None, :] + np.sin(phi)[..., None] * up_t[:, None, :]
            # lashes also splay a little sideways with azimuth
            lateral = np.stack([s * np.cos(az), -np.sin(az) * np.sin(el), -np.sin(az) * np.cos(el)], axis=1)
            d = d + 0.25 * np.sin(az)[:, None, None] * sv[None, :, None] * lateral[:, None, :]
            seg = np.concatenate([np.zeros((n, 1, 3)), np.cumsum(d[:, :-1] * step[..., None], axis=1)], axis=1)
            paths = root[:, None, :] + seg
            radii = (0.00026 if upper else 0.0002) * (1.0 - 0.82 * sv[None, :] ** 0.9) * np.ones((n, 1))
            v, f, uv = tubes(paths, radii, sides)
            nv_per = len(v) // n
            owner_root = np.repeat(root, nv_per, axis=0)
            m = lash_morphs(v, owner_root, s, upper)
            for k in MORPHS:
                morph[k].append(m[k])
            all_v.append(v)
            all_f.append(f + off)
            all_uv.append(uv)
            off += len(v)
    v = np.concatenate(all_v) + HEAD_ORIGIN
    part = Part("Eyelashes", "lash", v, np.concatenate(all_f), np.concatenate(all_uv))
    part.morphs = {k: np.concatenate(morph[k]) for k in MORPHS}
    return part


def brow_curve(side, n):
    t = np.linspace(0, 1, n)
    x = side * (0.011 + 0.043 * t)
    y = 0.0385 + 0.0075 * np.sin(np.pi * t * 0.85) - 0.004 * t
    z = 0.10 - 0.03 * t**1.6
    return np.stack([x, y, z], axis=1), t


def build_brows(segments=24, across=3) -> Part:
    pieces = []
    for s in (1.0, -1.0):
        c, t = brow_curve(s, segments + 1)
        c = S.project(head_local_sdf, c, offset=0.0009)
        nrm = S.surface_normal(head_local_sdf, c)
        tan = np.gradient(c, axis=0)
        tan /= np.linalg.norm(tan, axis=1, keepdims=True)
        side_v = np.cross(nrm, tan) * s
        width = 0.0095 * (1 - t) + 0.0035 * t
        # follow the skin's curvature: project the whole strip, not only its centre line
        v, f, uv = ribbons(c[None], width[None], side_v[None], across=across)
        v = S.project(head_local_sdf, v, offset=0.0009)
        a, b, cc = v[f[:, 0]], v[f[:, 1]], v[f[:, 2]]
        fn = np.cross(b - a, cc - a)
        if np.sum(fn * S.surface_normal(head_local_sdf, (a + b + cc) / 3)) < 0:
            f = f[:, ::-1]  # face away from the skin
        pieces.append((v, f, uv))
    v = np.concatenate([pieces[0][0], pieces[1][0]])
    f = np.concatenate([pieces[0][1], pieces[1][1] + len(pieces[0][0])])
    uv = np.concatenate([pieces[0][2], pieces[1][2]])
    part = Part("Eyebrows", "brow", v + HEAD_ORIGIN, f, uv)
    part.morphs = face_morphs(v)
    return part


def jaw_weight(q):
    """How much each head-local skin point follows the jaw (lower lip, chin, jaw line)."""
    z, y = q[:, 2], q[:, 1]
    line = MOUTH_Y + np.clip(0.05 - z, 0, None) * 0.8  # lip seam in front, rising to the jaw joint
    width = 0.0012 + 0.010 * np.clip((0.085 - z) / 0.085, 0, 1)
    w = _smooth(-width, width, line - y)
    w *= _smooth(-0.035, 0.0, z)
    w *= _smooth(-0.14, -0.100, y)
    return w
