"""Hair: a scalp cap plus combed ribbons (clumps) with a strand texture.

Each ribbon grows from a root on the scalp, steered by a comb field (away from a side
parting, back from the hairline, down under gravity) and kept a little above the
skin by projecting onto an offset of the head SDF; higher roots lie on outer layers.
Long, gently curved ribbons ending in tapered tips give the silhouette the paper's
Fig. 7 is about: careless decimation turns their smooth profile jagged.
"""

from __future__ import annotations

import numpy as np

from pipeline.reference import sdf as S
from pipeline.reference.face import head_local_sdf
from pipeline.reference.geometry import Part, ribbons
from pipeline.reference.skeleton import HEAD_ORIGIN

PART_X = 0.022  # side parting on the avatar's left


def hairline(theta):
    """Head-local height of the hairline at azimuth ``theta`` (0 = front, pi = back)."""
    return -0.062 + 0.118 * ((1 + np.cos(theta)) / 2) ** 0.55


def _cranium_point(theta, y):
    c, r = np.array([0.0, 0.034, -0.012]), np.array([0.072, 0.088, 0.095])
    s = np.sqrt(np.clip(1 - ((y - c[1]) / r[1]) ** 2, 0, 1))
    return np.stack([c[0] + r[0] * s * np.sin(theta), y, c[2] + r[2] * s * np.cos(theta)], axis=-1)


def build_cap(n_theta=48, n_t=12, offset=0.0028):
    theta = 2 * np.pi * np.arange(n_theta) / n_theta
    top = 0.034 + 0.088
    t = np.linspace(0, 1, n_t + 1)[1:]
    y = top - (top - hairline(theta)[None, :]) * (t[:, None] ** 1.1)
    pts = _cranium_point(np.broadcast_to(theta, y.shape), y).reshape(-1, 3)
    pts = S.project(head_local_sdf, pts, offset=offset, iters=5)
    crown = S.project(head_local_sdf, np.array([[0.0, top + 0.01, -0.012]]), offset=offset)
    v = np.concatenate([crown, pts])
    j = np.arange(n_theta)
    faces = [np.stack([np.zeros(n_theta, int), 1 + (j + 1) % n_theta, 1 + j], 1)]
    i = np.arange(n_t - 1)[:, None] * n_theta
    a = (1 + i + j[None, :]).ravel()
    b = (1 + i + (j[None, :] + 1) % n_theta).ravel()
    faces += [np.stack([a, b, b + n_theta], 1), np.stack([a, b + n_theta, a + n_theta], 1)]
    uv = np.concatenate([[[0.0, 0.02]], np.stack([np.broadcast_to(theta / (2 * np.pi) * 4, y.shape).ravel(), np.broadcast_to(0.02 + 0.1 * t[:, None], y.shape).ravel()], 1)])
    return v, np.concatenate(faces).astype(np.int64), uv


def comb(p, n, root):
    """Combing direction at points ``p`` with skin normals ``n`` for strands from ``root``."""
    g = np.zeros_like(p)
    g[:, 1] = -1.0
    away = np.sign(root[:, 0] - PART_X + 1e-6)
    top_w = np.clip((root[:, 1] - 0.04) / 0.06, 0, 1)
    g[:, 0] += 1.1 * away * top_w
    front_w = np.clip(root[:, 2] / 0.06, 0, 1)
    g[:, 2] -= 0.9 * front_w + 0.25
    g -= np.sum(g * n, axis=1, keepdims=True) * n
    return g / np.maximum(np.linalg.norm(g, axis=1, keepdims=True), 1e-9)


def build_hair(rng, n_ribbons=146, seg=13) -> Part:
    cap_v, cap_f, cap_uv = build_cap()
    # roots: stratified over azimuth and height inside the hairline
    k = n_ribbons
    theta = (np.arange(k) * 2.39996323) % (2 * np.pi)  # golden-angle spiral
    frac = np.sqrt((np.arange(k) + 0.5) / k)
    top = 0.034 + 0.088
    y = top - (top - hairline(theta) - 0.012) * frac
    roots = S.project(head_local_sdf, _cranium_point(theta, y), offset=0.003)
    rank = np.argsort(np.argsort(-roots[:, 1]))  # 0 = highest root
    layer = 0.0035 + 0.0075 * (1 - rank / (k - 1))  # higher roots on the outside
    length = (0.11 + 0.05 * np.clip(roots[:, 1] / 0.1, 0, 1)) * rng.uniform(0.85, 1.1, k)
    length *= 0.75 + 0.25 * np.clip((np.cos(theta) + 1) / 2 + 0.3, 0, 1)
    step = length / (seg - 1)
    paths = [roots]
    p = roots.copy()
    for s in range(1, seg):
        n = S.surface_normal(head_local_sdf, p)
        d = comb(p, n, roots)
        p = p + d * step[:, None]
        off = layer + 0.0025 * (s / (seg - 1)) ** 2
        p = S.project(head_local_sdf, p, offset=off, iters=2)
        paths.append(p)
    paths = np.stack(paths, axis=1)  # (k, seg, 3)
    nrm = S.surface_normal(head_local_sdf, paths.reshape(-1, 3)).reshape(paths.shape)
    tan = np.gradient(paths, axis=1)
    tan /= np.maximum(np.linalg.norm(tan, axis=2, keepdims=True), 1e-9)
    side = np.cross(tan, nrm)
    side /= np.maximum(np.linalg.norm(side, axis=2, keepdims=True), 1e-9)
    tv = np.linspace(0, 1, seg)[None, :]
    width = (0.021 * rng.uniform(0.8, 1.2, k))[:, None] * (1.0 - 0.7 * tv**1.5)
    # tips flick outwards a little
    paths = paths + nrm * (0.004 * tv**3)[..., None]
    cup = nrm * (0.0022 * (1 - tv))[..., None]
    v, f, uv = ribbons(paths, width, side, across=2, cup=cup)
    # each ribbon samples its own slice of the strand texture
    u0 = np.repeat(rng.uniform(0, 0.6, k), seg * 3)
    uv = np.stack([u0 + 0.4 * uv[:, 0], uv[:, 1]], axis=1)
    allv = np.concatenate([cap_v, v])
    allf = np.concatenate([cap_f, f + len(cap_v)])
    alluv = np.concatenate([cap_uv, uv])
    return Part("Hair", "hair", allv + HEAD_ORIGIN, allf, alluv)
