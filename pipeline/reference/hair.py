"""Hair: a scalp cap plus combed ribbons (clumps) with a strand texture.

Each ribbon grows from a root on the scalp, steered by a comb field (away from a side
parting, back from the hairline, down under gravity) and kept a little above the
skin by projecting onto an offset of the head SDF; higher roots lie on outer layers.
Long, gently curved ribbons ending in tapered tips give the silhouette the paper's
Fig. 7 is about: careless decimation turns their smooth profile jagged.

Why it is tessellated the way offline hair is (more than its shape needs): the paper's
lesson is that a *careful* decimation removes most of the hair's polygons without
changing its outline while a careless one spoils the profile.  So the strand paths are
integrated coarsely and resampled as smooth cubic splines, the 50 clumps are wide
(4 quads across, bent around the skull) and the scalp cap is a dense smooth dome: with
open borders (the strand outlines) locked, interior and along-strand vertices collapse
almost for free, and ``guarded_decimate`` with its default guard keeps about 36%
(8,128 -> ~2,950 triangles), while the unlocked 25% cut moves the profile outline by
~60 px at 512 px.  Faces are wound outwards so front faces are the outside of the hairdo.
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
    """Scalp cap from the crown to the hairline: a crown fan and ``n_t - 1`` rings of quads."""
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


def _resample(paths, m):
    """Resample ``(k, c, 3)`` coarse strand paths to ``m`` points by a cubic spline in arc length."""
    from scipy.interpolate import CubicSpline  # lazy: scipy.interpolate takes ~1 s to import

    seglen = np.linalg.norm(np.diff(paths, axis=1), axis=2)
    s = np.concatenate([np.zeros((len(paths), 1)), np.cumsum(seglen, axis=1)], axis=1)
    s /= s[:, -1:]
    t = np.linspace(0.0, 1.0, m)
    out = np.empty((len(paths), m, 3))
    for i in range(len(paths)):  # one spline per strand (k ~ 60), not per vertex
        out[i] = CubicSpline(s[i], paths[i], axis=0, bc_type="natural")(t)
    return out


def build_hair(rng, n_ribbons=50, seg=17, across=4, coarse=13, width=0.055, cap=(64, 14), cup_depth=0.0022, conform=True) -> Part:
    """The Hair part: cap plus ``n_ribbons`` clumps of ``seg`` rows by ``across`` quads.

    ``coarse`` comb-integration steps give each strand path, resampled smoothly to
    ``seg`` rows; ``width`` is the mean clump width at the root (m); ``cap`` is the scalp
    cap's (azimuth, ring) resolution; ``cup_depth`` lifts the middle of each clump (m);
    ``conform`` bends clumps around the skull across their width.  Triangles:
    ``cap[0] * (2 * cap[1] - 1) + n_ribbons * 2 * across * (seg - 1)``.
    """
    cap_v, cap_f, cap_uv = build_cap(*cap)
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
    step = length / (coarse - 1)
    paths = [roots]
    p = roots.copy()
    for s in range(1, coarse):
        n = S.surface_normal(head_local_sdf, p)
        d = comb(p, n, roots)
        p = p + d * step[:, None]
        off = layer + 0.0025 * (s / (coarse - 1)) ** 2
        p = S.project(head_local_sdf, p, offset=off, iters=2)
        paths.append(p)
    paths = _resample(np.stack(paths, axis=1), seg)  # (k, seg, 3), smooth along the strand
    nrm = S.surface_normal(head_local_sdf, paths.reshape(-1, 3)).reshape(paths.shape)
    tan = np.gradient(paths, axis=1)
    tan /= np.maximum(np.linalg.norm(tan, axis=2, keepdims=True), 1e-9)
    side = np.cross(tan, nrm)
    side /= np.maximum(np.linalg.norm(side, axis=2, keepdims=True), 1e-9)
    tv = np.linspace(0, 1, seg)[None, :]
    wid = (width * rng.uniform(0.8, 1.2, k))[:, None] * (1.0 - 0.7 * tv**1.5)
    # tips flick outwards a little
    paths = paths + nrm * (0.004 * tv**3)[..., None]
    cup = nrm * (cup_depth * (1 - tv))[..., None]
    v, f, uv = ribbons(paths, wid, side, across=across, cup=cup)
    if conform:
        # bend each ribbon across its width around the skull: every vertex keeps its
        # ribbon's height above the skin (plus the cup), so wide clumps hug the head
        # instead of standing off it as flat cards
        w = across + 1
        acr = np.linspace(-1.0, 1.0, w)
        base = (layer[:, None] + 0.0025 * tv**2 + 0.004 * tv**3)[:, :, None] + cup_depth * (1 - tv)[:, :, None] * (1 - acr**2)[None, None, :]
        v = S.project(head_local_sdf, v, offset=np.broadcast_to(base, (k, seg, w)).reshape(-1), iters=3)
    # each ribbon samples its own slice of the strand texture
    u0 = np.repeat(rng.uniform(0, 0.6, k), seg * (across + 1))
    uv = np.stack([u0 + 0.4 * uv[:, 0], uv[:, 1]], axis=1)
    allv = np.concatenate([cap_v, v])
    # wind every face outwards (away from the skull), so front faces are what a viewer sees
    allf = np.concatenate([cap_f, f + len(cap_v)])[:, ::-1]
    alluv = np.concatenate([cap_uv, uv])
    return Part("Hair", "hair", allv + HEAD_ORIGIN, allf, alluv)
