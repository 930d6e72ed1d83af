"""Teeth (individual crowns on two arches, gums folded into the same mesh) and tongue.

Upper teeth and gum ride the head bone; lower teeth, lower gum and the tongue ride
the jaw, so opening the jaw shows them.  UVs: enamel in the left half of the teeth
texture, gum in the right half.
"""

from __future__ import annotations

import numpy as np

from pipeline.reference.face import MOUTH_Y
from pipeline.reference.geometry import Part, merge, superellipsoid, tubes
from pipeline.reference.skeleton import HEAD_ORIGIN

# mesiodistal width, crown height, labiolingual depth, (e1, e2) per tooth from the midline
UPPER = [(0.0082, 0.0100, 0.0062, 0.55, 0.7), (0.0064, 0.0088, 0.0058, 0.6, 0.7), (0.0074, 0.0098, 0.0076, 0.8, 0.8),
         (0.0068, 0.0080, 0.0088, 0.6, 0.6), (0.0064, 0.0076, 0.0088, 0.6, 0.6), (0.0096, 0.0070, 0.0102, 0.5, 0.5), (0.0090, 0.0066, 0.0100, 0.5, 0.5)]
LOWER = [(0.0052, 0.0086, 0.0058, 0.55, 0.7), (0.0058, 0.0086, 0.0060, 0.6, 0.7), (0.0066, 0.0094, 0.0074, 0.8, 0.8),
         (0.0068, 0.0078, 0.0080, 0.6, 0.6), (0.0068, 0.0076, 0.0084, 0.6, 0.6), (0.0104, 0.0068, 0.0096, 0.5, 0.5), (0.0098, 0.0064, 0.0094, 0.5, 0.5)]


def arch(a, b, z0, n=400):
    """Half-ellipse dental arch ``x = a sin t, z = z0 - b (1 - cos t)`` with arc length table."""
    t = np.linspace(0, np.pi / 2 * 1.02, n)
    x, z = a * np.sin(t), z0 - b * (1 - np.cos(t))
    s = np.concatenate([[0], np.cumsum(np.hypot(np.diff(x), np.diff(z)))])
    return t, x, z, s


def _place(spec, a, b, z0, y_edge, upper, scale):
    t, x, z, s = arch(a, b, z0)
    pieces = []
    pos = 0.0
    for w, hgt, dep, e1, e2 in spec:
        w *= scale
        centre = pos + w / 2
        pos += w
        for side in (1.0, -1.0):
            k = np.searchsorted(s, centre)
            k = min(k, len(s) - 2)
            px, pz = side * x[k], z[k]
            tx, tz = side * (x[k + 1] - x[k]), z[k + 1] - z[k]
            tl = np.hypot(tx, tz)
            tan = np.array([tx / tl, 0, tz / tl])
            out = np.array([tan[2], 0, -tan[0]]) * side  # towards the lips
            if out[2] < 0 and abs(px) < 1e-6:
                out = -out
            v, f, uv = superellipsoid(12, 9, (w / 2 * 0.96, hgt / 2, dep / 2), e1, e2)
            # thinner at the biting edge for incisors/canines
            edge = (-v[:, 1] if upper else v[:, 1]) / (hgt / 2)
            v[:, 2] *= 1.0 - 0.35 * np.clip(edge, 0, 1) * (dep < 0.0078)
            if dep >= 0.0078 and e1 > 0.7:  # canine point
                v[:, 0] *= 1.0 - 0.3 * np.clip(edge, 0, 1) ** 2
            R = np.stack([tan, [0, 1.0, 0], out], axis=1)
            cy = y_edge + (hgt / 2 if upper else -hgt / 2)
            cy += (0.0006 * (pos / 0.03) ** 2) * (1 if upper else -1)
            p = v @ R.T + np.array([px, cy, pz])
            if np.linalg.det(R) < 0:
                f = f[:, ::-1]
            pieces.append((p, f, uv * np.array([0.5, 1.0])))
    return pieces


def _gum(a, b, z0, y, upper, m=33, sides=12):
    t = np.linspace(-np.pi / 2 * 1.02, np.pi / 2 * 1.02, m)
    x, z = a * np.sin(t), z0 - b * (1 - np.cos(t))
    path = np.stack([x, np.full(m, y), z], axis=1)[None]
    radii = np.full((1, m), 0.0042)
    v, f, uv = tubes(path, radii, sides, closed_tip=False)
    # flatten the cross-section vertically into a ridge
    v[:, 1] = y + (v[:, 1] - y) * 1.25
    return v, f, uv * np.array([0.5, 1.0]) + np.array([0.5, 0.0])


def build_teeth_and_tongue():
    """Return (teeth part, jaw mask per teeth vertex, tongue part)."""
    y_up = MOUTH_Y - 0.0002
    y_lo = MOUTH_Y - 0.0016
    upper = _place(UPPER, 0.0238, 0.0385, 0.0915, y_up, True, 0.86)
    lower = _place(LOWER, 0.0222, 0.0370, 0.0890, y_lo, False, 0.86)
    gum_u = _gum(0.0238, 0.0385, 0.0885, y_up + 0.0105, True)
    gum_l = _gum(0.0222, 0.0370, 0.0862, y_lo - 0.0100, False)
    pieces = upper + [gum_u] + lower + [gum_l]
    jaw = np.concatenate([np.full(len(p[0]), k >= len(upper) + 1, dtype=bool) for k, p in enumerate(pieces)])
    tv, tf, tuv = merge(pieces)
    teeth = Part("Teeth", "teeth", tv + HEAD_ORIGIN, tf, tuv)
    v, f, uv = superellipsoid(32, 32, (0.0205, 0.0065, 0.027), 0.7, 0.8)
    front = np.clip(v[:, 2] / 0.027, -1, 1)
    v[:, 0] *= 1.0 - 0.28 * np.clip(front, 0, 1) ** 2  # narrower towards the tip
    v[:, 1] += 0.0025 * (1 - front**2) * (v[:, 1] < 0) - 0.0012 * np.exp(-((v[:, 0] / 0.004) ** 2)) * (v[:, 1] > 0)  # median groove
    v = v + np.array([0.0, MOUTH_Y - 0.0125, 0.058])
    tongue = Part("Tongue", "tongue", v + HEAD_ORIGIN, f, uv)
    return teeth, jaw, tongue
