"""Procedural textures (deterministic numpy -> PNG via :func:`pipeline.texture.images.encode_png`).

The textures are what later ops (atlas merge, card baking) must carry over: a skin
atlas with the face painted in (lips, blush, brows shadow) and plain mottled skin
for hands, a tiling knit, hair strands with alpha, an iris, lash and brow colours.
Every pattern is a pure function of a seeded generator, so bytes never change.
"""

from __future__ import annotations

import numpy as np

from pipeline.reference.face import MOUTH_Y, uv_to_head
from pipeline.texture.images import encode_png

SKIN = np.array([0.80, 0.60, 0.50])
LIP = np.array([0.66, 0.33, 0.33])
HAIR = np.array([0.23, 0.14, 0.08])


def value_noise(rng, shape, cells, octaves=3, periodic=True):
    """Smooth fractal noise in [0, 1] (bicubic upsampled random grids)."""
    from scipy.ndimage import zoom  # lazy: scipy.ndimage takes > 0.5 s to import

    h, w = shape
    out = np.zeros(shape)
    amp, total = 1.0, 0.0
    for o in range(octaves):
        ch, cw = max(2, cells[0] * 2**o), max(2, cells[1] * 2**o)
        g = rng.random((ch, cw))
        if periodic:
            g = np.pad(g, 3, mode="wrap")
            z = zoom(g, (h / ch, w / cw), order=3, grid_mode=True, mode="grid-wrap")
            oy, ox = int(round(3 * h / ch)), int(round(3 * w / cw))
            z = z[oy : oy + h, ox : ox + w]
        else:
            z = zoom(g, (h / ch, w / cw), order=3, grid_mode=True, mode="nearest")[:h, :w]
        out += amp * z
        total += amp
        amp *= 0.5
    out /= total
    return np.clip((out - out.min()) / max(out.max() - out.min(), 1e-9), 0, 1)


def _ellipse(x, y, cx, cy, rx, ry):
    return ((x - cx) / rx) ** 2 + ((y - cy) / ry) ** 2


def _soft(d, edge, width):
    return np.clip((edge - d) / width + 0.5, 0, 1)


def skin_atlas(rng, size=512) -> bytes:
    """``(size, 2 size)``: left half the face (front projection), right half plain skin."""
    h, w = size, 2 * size
    n = value_noise(rng, (h, w), (6, 12), octaves=4)
    fine = value_noise(rng, (h, w), (48, 96), octaves=2)
    col = SKIN[None, None, :] * (0.93 + 0.10 * n[..., None] + 0.035 * fine[..., None])
    # face painting on the left half, in head-local metres
    vv, uu = np.mgrid[0:h, 0:size]
    x, y = uv_to_head((uu + 0.5) / (2 * size), (vv + 0.5) / h)
    ax = np.abs(x)
    # lips: upper and lower, with a soft vermilion border; dark seam between them
    up = _ellipse(x, y, 0.0, MOUTH_Y + 0.0052, 0.0225, 0.0050 + 0.0020 * np.cos(np.clip(x / 0.0225, -1, 1) * np.pi / 2))
    up = np.minimum(up, _ellipse(ax, y, 0.0055, MOUTH_Y + 0.0062, 0.0070, 0.0045))  # cupid's bow
    lo = _ellipse(x, y, 0.0, MOUTH_Y - 0.0060, 0.0200, 0.0068)
    lip = np.maximum(_soft(up, 1.0, 0.35), _soft(lo, 1.0, 0.35))
    seam = np.exp(-(((y - MOUTH_Y) / 0.0016) ** 2)) * _soft(ax / 0.026, 1.0, 0.2)
    blush = np.exp(-(((ax - 0.040) / 0.018) ** 2) - ((y + 0.022) / 0.016) ** 2)
    lids = np.exp(-(((ax - 0.032) / 0.016) ** 2) - ((y - 0.028) / 0.007) ** 2)  # warm crease shadow
    nostril = np.exp(-(((ax - 0.0066) / 0.003) ** 2) - ((y + 0.0375) / 0.0022) ** 2)
    brow_shadow = np.exp(-(((ax - 0.030) / 0.012) ** 2) - ((y - 0.042) / 0.004) ** 2)
    base = col[:, :size]
    face = base * (1 - lip[..., None]) + LIP * (0.95 + 0.1 * n[:, :size, None]) * lip[..., None]
    face = face * (1 - 0.55 * seam[..., None])
    face = face * (1 - 0.12 * blush[..., None]) + np.array([0.86, 0.50, 0.46]) * 0.12 * blush[..., None]
    face = face * (1 - 0.16 * lids[..., None]) + np.array([0.62, 0.42, 0.40]) * 0.16 * lids[..., None]
    face = face * (1 - 0.6 * nostril[..., None]) * (1 - 0.10 * brow_shadow[..., None])
    col[:, :size] = face
    return encode_png(np.clip(col, 0, 1))


def body_texture(rng, size=256) -> bytes:
    """Rows by height (v = 1 - y / 1.8): skin neck, denim trousers, shoes."""
    h, w = size, size
    vv, uu = np.mgrid[0:h, 0:w]
    y = (1.0 - (vv + 0.5) / h) * 1.8
    n = value_noise(rng, (h, w), (4, 4), octaves=3)
    twill = 0.5 + 0.5 * np.sin((uu + vv) * 2 * np.pi / 4.0)
    denim = np.array([0.16, 0.22, 0.36]) * (0.85 + 0.15 * twill[..., None] + 0.1 * n[..., None])
    skin = SKIN * (0.94 + 0.08 * n[..., None])
    shoe = np.array([0.12, 0.08, 0.06]) * (0.9 + 0.2 * n[..., None])
    col = np.where((y > 1.0)[..., None], skin, np.where((y > 0.085)[..., None], denim, shoe))
    return encode_png(np.clip(col, 0, 1))


def knit_texture(rng, size=128, stitches=4) -> bytes:
    """A seamless stockinette tile: ``stitches`` x ``stitches`` V-shaped knit stitches."""
    vv, uu = np.mgrid[0:size, 0:size] / size * stitches
    fu, fv = uu % 1.0, vv % 1.0
    # each stitch is two slanted lobes meeting in a V
    lx = np.abs(fu - 0.5) * 2
    lobe = np.exp(-(((lx - 0.5) ** 2) / 0.05 + ((fv - 0.5 - 0.35 * (lx - 0.5) * np.sign(fu - 0.5) * 0) ** 2) / 0.12))
    slant = np.cos((fv - 0.55 * lx) * 2 * np.pi) * 0.5 + 0.5
    ridge = lobe * 0.6 + slant * 0.4
    gap = np.exp(-((fu - 0.5) ** 2) / 0.002)  # the groove between columns
    yarn = value_noise(rng, (size, size), (8, 8), octaves=2)
    shade = 0.55 + 0.45 * ridge - 0.25 * gap + 0.08 * yarn
    col = np.array([0.18, 0.38, 0.40]) * shade[..., None]
    return encode_png(np.clip(col, 0, 1))


def hair_texture(rng, w=256, h=512) -> bytes:
    """RGBA strands running along v (root v=0, tip v=1); alpha thins and ends strands."""
    cols = np.arange(w)
    strands = rng.integers(0, 10**6, 1)[0]
    local = np.random.default_rng(int(strands))
    width = local.uniform(1.5, 4.0, 96)
    pos = np.sort(local.uniform(0, w, 96))
    length = local.uniform(0.72, 1.0, 96)
    shade = local.uniform(0.75, 1.25, 96)
    d = np.abs(cols[None, :] - pos[:, None])
    d = np.minimum(d, w - d)
    cover = np.exp(-((d / width[:, None]) ** 2))  # (96, w)
    v = (np.arange(h) + 0.5) / h
    end = np.clip((length[:, None] - v[None, :]) / 0.08, 0, 1)  # (96, h)
    a = 1.0 - np.prod(1.0 - cover[:, None, :] * end[:, :, None], axis=0)  # (h, w)
    tone = (cover[:, None, :] * end[:, :, None] * shade[:, None, None]).sum(0) / np.maximum((cover[:, None, :] * end[:, :, None]).sum(0), 1e-6)
    base = np.clip(0.55 + 0.45 * a, 0, 1)
    a = np.clip(a * 1.35 + np.where(v[:, None] < 0.5, 0.55, 0.0), 0, 1)
    a[v < 0.15] = 1.0
    rgb = HAIR[None, None, :] * (tone[..., None] * base[..., None]) * (0.85 + 0.3 * (1 - v))[:, None, None]
    return encode_png(np.clip(np.concatenate([rgb, a[..., None]], axis=2), 0, 1))


def eye_texture(rng, w=256, h=256) -> bytes:
    """Longitude/latitude eye: v=1 is the front pole (pupil), iris out to 0.5 rad."""
    vv, uu = np.mgrid[0:h, 0:w]
    v = (vv + 0.5) / h
    u = (uu + 0.5) / w
    alpha = (1.0 - v) * np.pi  # angle from the front pole
    fib = value_noise(rng, (h, w), (4, 48), octaves=2)
    iris = np.array([0.30, 0.40, 0.50]) * (0.6 + 0.6 * fib[..., None]) * (0.8 + 0.35 * (alpha / 0.56))[..., None]
    iris = iris * (1 + 0.25 * np.exp(-(((alpha - 0.25) / 0.05) ** 2)))[..., None] * np.array([1.25, 1.1, 0.8])
    sclera = np.array([0.93, 0.91, 0.88]) - 0.08 * np.clip(1 - (alpha - 0.55) / 1.2, 0, 1)[..., None] * np.array([0.0, 0.5, 0.5]) * fib[..., None]
    limbus = np.exp(-(((alpha - 0.56) / 0.035) ** 2))
    col = np.where((alpha < 0.56)[..., None], iris, sclera)
    col = col * (1 - 0.7 * limbus[..., None])
    col = np.where((alpha < 0.22)[..., None], np.array([0.02, 0.02, 0.025]), col)
    _ = u
    return encode_png(np.clip(col, 0, 1))


def lash_texture(rng, size=32) -> bytes:
    v = (np.arange(size) + 0.5) / size
    col = np.array([0.05, 0.035, 0.03])[None, :] * (1 + 0.8 * v[:, None])
    return encode_png(np.repeat(np.clip(col, 0, 1)[:, None, :], size, axis=1))


def brow_texture(rng, w=256, h=64) -> bytes:
    """Short slanted hair strokes with alpha (u along the brow, v across it)."""
    vv, uu = np.mgrid[0:h, 0:w]
    a = np.zeros((h, w))
    k = 420
    cx = rng.uniform(0, w, k)
    cy = rng.uniform(0.1 * h, 0.9 * h, k)
    ln = rng.uniform(6, 14, k)
    ang = np.radians(rng.uniform(-25, -5, k))
    for i in range(k):  # a few hundred strokes; pixels stay vectorised
        dx, dy = uu - cx[i], vv - cy[i]
        t = dx * np.cos(ang[i]) + dy * np.sin(ang[i])
        s = -dx * np.sin(ang[i]) + dy * np.cos(ang[i])
        a = np.maximum(a, np.exp(-((s / 1.8) ** 2)) * (np.abs(t) < ln[i]))
    edge = np.clip(1.0 - np.abs((vv + 0.5) / h - 0.5) * 2, 0, 1) ** 0.5
    a = np.clip(a * 2.2 + 0.25, 0, 1) * np.clip(edge * 1.6, 0, 1)
    taper = np.clip(1.0 - ((uu + 0.5) / w) ** 3 * 0.6, 0, 1)
    rgb = np.broadcast_to(np.array([0.16, 0.10, 0.06]), (h, w, 3))
    return encode_png(np.concatenate([rgb, (a * taper)[..., None]], axis=2))


def teeth_texture(rng, size=128) -> bytes:
    """Left half enamel (u < 0.5, darker towards the gum), right half gum pink."""
    vv, uu = np.mgrid[0:size, 0:size]
    n = value_noise(rng, (size, size), (4, 4), octaves=2)
    v = (vv + 0.5) / size
    enamel = np.array([0.93, 0.90, 0.82]) * (0.9 + 0.1 * n[..., None]) * (0.9 + 0.1 * np.abs(v - 0.5)[..., None] * 2)
    gum = np.array([0.80, 0.42, 0.45]) * (0.9 + 0.15 * n[..., None])
    col = np.where((uu < size // 2)[..., None], enamel, gum)
    return encode_png(np.clip(col, 0, 1))


def tongue_texture(rng, size=128) -> bytes:
    n = value_noise(rng, (size, size), (32, 32), octaves=1)
    col = np.array([0.78, 0.38, 0.40]) * (0.85 + 0.25 * n[..., None])
    return encode_png(np.clip(col, 0, 1))
