"""Signed distance primitives and a narrow-band marching-cubes mesher.

Why SDFs: smooth unions of a few dozen ellipsoids and capsules give organic shapes
(a head with sockets, lips and ears; a hand with jointed fingers) without sculpting
tools, and the same functions later tell each vertex which part it belongs to (for
skin weights) and project points onto the skin (for lash roots, brows, hair).

All functions take ``(n, 3)`` float arrays and return ``(n,)`` distances (negative
inside).  Ellipsoid distances are the usual first-order approximation, good enough
near the surface, which is all marching cubes needs.
"""

from __future__ import annotations

import fast_simplification
import numpy as np
from skimage.measure import marching_cubes


def sphere(p, c, r):
    return np.linalg.norm(p - np.asarray(c, dtype=p.dtype), axis=1) - r


def ellipsoid(p, c, r, rot=None):
    """Approximate distance to an ellipsoid with radii ``r`` (optionally rotated by ``rot``)."""
    q = p - np.asarray(c, dtype=p.dtype)
    if rot is not None:
        q = q @ np.asarray(rot, dtype=p.dtype)  # world -> local (rot columns are local axes)
    r = np.asarray(r, dtype=p.dtype)
    k0 = np.linalg.norm(q / r, axis=1)
    k1 = np.linalg.norm(q / (r * r), axis=1)
    return k0 * (k0 - 1.0) / np.maximum(k1, 1e-9)


def capsule(p, a, b, ra, rb=None):
    """Round cone from ``a`` (radius ``ra``) to ``b`` (radius ``rb``); a linear-radius capsule."""
    rb = ra if rb is None else rb
    a = np.asarray(a, dtype=p.dtype)
    b = np.asarray(b, dtype=p.dtype)
    ba = b - a
    t = np.clip(((p - a) @ ba) / float(ba @ ba), 0.0, 1.0)
    d = np.linalg.norm(p - (a + t[:, None] * ba), axis=1)
    return d - (ra + (rb - ra) * t)


def box(p, c, half, rounding=0.0, rot=None):
    q = p - np.asarray(c, dtype=p.dtype)
    if rot is not None:
        q = q @ np.asarray(rot, dtype=p.dtype)
    q = np.abs(q) - (np.asarray(half, dtype=p.dtype) - rounding)
    outside = np.linalg.norm(np.maximum(q, 0.0), axis=1)
    inside = np.minimum(q.max(axis=1), 0.0)
    return outside + inside - rounding


def smin(a, b, k):
    """Polynomial smooth minimum (union) with blend radius ``k``."""
    if k <= 0:
        return np.minimum(a, b)
    h = np.clip(0.5 + 0.5 * (b - a) / k, 0.0, 1.0)
    return b + (a - b) * h - k * h * (1.0 - h)


def smax(a, b, k):
    """Smooth maximum (intersection); ``smax(a, -b, k)`` subtracts ``b``."""
    return -smin(-a, -b, k)


def rot_x(deg):
    t = np.radians(deg)
    c, s = np.cos(t), np.sin(t)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


def rot_y(deg):
    t = np.radians(deg)
    c, s = np.cos(t), np.sin(t)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


def gradient(f, p, h=2e-4):
    """Central-difference gradient of a field ``f`` at points ``p``."""
    g = np.zeros_like(p)
    for i in range(3):
        e = np.zeros(3, dtype=p.dtype)
        e[i] = h
        g[:, i] = (f(p + e) - f(p - e)) / (2 * h)
    return g


def project(f, p, offset=0.0, iters=4):
    """Move points onto the level set ``f = offset`` by Newton steps along the gradient."""
    p = np.array(p, dtype=np.float64)
    for _ in range(iters):
        g = gradient(f, p)
        n = g / np.maximum(np.linalg.norm(g, axis=1, keepdims=True), 1e-9)
        p = p - (f(p) - offset)[:, None] * n
    return p


def surface_normal(f, p):
    g = gradient(f, p)
    return g / np.maximum(np.linalg.norm(g, axis=1, keepdims=True), 1e-9)


def mesh_sdf(f, lo, hi, h, band_cells=2.0, coarse=4):
    """Triangulate the zero level of ``f`` inside the box ``lo..hi`` at voxel size ``h``.

    The field is evaluated exactly only in a narrow band around the surface: it is
    sampled on a grid ``coarse`` times coarser, trilinearly upsampled, and re-evaluated
    where the upsampled value is near zero.  This keeps a 1.25 mm head to a few seconds.

    Returns
    -------
    verts : (n, 3) float64, faces : (m, 3) int64, outward-facing (counter-clockwise).
    """
    from scipy.ndimage import zoom  # lazy: scipy.ndimage takes > 0.5 s to import

    lo = np.asarray(lo, dtype=np.float64)
    hi = np.asarray(hi, dtype=np.float64)
    nc = np.ceil((hi - lo) / (h * coarse)).astype(int) + 1
    n = (nc - 1) * coarse + 1
    hc = h * coarse
    axes_c = [lo[i] + hc * np.arange(nc[i]) for i in range(3)]
    gc = np.stack(np.meshgrid(*axes_c, indexing="ij"), axis=-1).reshape(-1, 3)
    vc = f(gc).reshape(tuple(nc)).astype(np.float32)
    vol = zoom(vc, [(n[i] - 1) / (nc[i] - 1) for i in range(3)], order=1, grid_mode=False, output=np.float32)
    vol = vol[: n[0], : n[1], : n[2]]
    band = (band_cells + coarse * np.sqrt(3.0)) * h
    idx = np.nonzero(np.abs(vol) < band)
    pts = lo[None, :] + np.stack(idx, axis=1) * h
    vol[idx] = f(pts).astype(np.float32)
    verts, faces, _, _ = marching_cubes(vol, level=0.0, spacing=(h, h, h), allow_degenerate=False)
    verts = verts.astype(np.float64) + lo
    faces = faces.astype(np.int64)
    if signed_volume(verts, faces) < 0:
        faces = faces[:, ::-1]
    return verts, faces


def signed_volume(v, f):
    a, b, c = v[f[:, 0]], v[f[:, 1]], v[f[:, 2]]
    return float(np.einsum("ij,ij->i", a, np.cross(b, c)).sum() / 6.0)


def largest_component(v, f):
    """Keep the biggest connected piece (marching cubes can leave specks in thin areas)."""
    from scipy.sparse import coo_matrix  # lazy: scipy.sparse.csgraph takes ~0.5 s to import
    from scipy.sparse.csgraph import connected_components

    e = np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]])
    g = coo_matrix((np.ones(len(e)), (e[:, 0], e[:, 1])), shape=(len(v), len(v)))
    _, lab = connected_components(g, directed=False)
    counts = np.bincount(lab[f[:, 0]])
    keep = f[lab[f[:, 0]] == np.argmax(counts)]
    used = np.unique(keep)
    remap = np.full(len(v), -1, dtype=np.int64)
    remap[used] = np.arange(len(used))
    return v[used], remap[keep]


def taubin(v, f, iters=6, lam=0.5, mu=-0.53):
    """Taubin smoothing: removes marching-cubes terracing without shrinking the shape."""
    from scipy.sparse import coo_matrix, diags  # lazy, as above

    e = np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]])
    e = np.concatenate([e, e[:, ::-1]])
    A = coo_matrix((np.ones(len(e)), (e[:, 0], e[:, 1])), shape=(len(v), len(v))).tocsr()
    A.data[:] = 1.0
    deg = np.asarray(A.sum(axis=1)).ravel()
    L = diags(1.0 / np.maximum(deg, 1)) @ A
    v = v.copy()
    for _ in range(iters):
        v = v + lam * (L @ v - v)
        v = v + mu * (L @ v - v)
    return v


def mesh_surface(f, lo, hi, h, target):
    """Mesh, smooth and decimate the zero level of ``f``; snap back onto it; SDF normals.

    Decimated vertices are projected back onto the true surface and shaded with the
    field's gradient, so a 6k-triangle head still shades like the smooth surface.
    """
    v, faces = mesh_sdf(f, lo, hi, h)
    v, faces = simplify_to(v, faces, target)
    v = project(f, v, iters=2)
    return v, faces, surface_normal(f, v)


def simplify_to(v, f, target):
    """Decimate to ``target`` triangles with fast_simplification (deterministic)."""
    if len(f) <= target:
        return v, f
    v = taubin(v, f)
    v2, f2 = fast_simplification.simplify(np.ascontiguousarray(v, dtype=np.float64), np.ascontiguousarray(f, dtype=np.int32), target_count=int(target), agg=3.0)
    return largest_component(np.asarray(v2, dtype=np.float64), np.asarray(f2, dtype=np.int64))
