"""Per-vertex tangents (glTF ``TANGENT``) for normal-mapped primitives that ship none.

glTF says a client SHOULD generate MikkTSpace tangents when a normal map comes
without ``TANGENT``.  This module is **not MikkTSpace**: PyPI has no maintained
implementation for CPython 3.11 on Linux (checked: ``mikktspace``, ``mikkt``,
``mikktspace-py``, ``py-mikktspace`` and ``mikktspace-python`` do not exist;
``pymikktspace`` is a 2021 source-only release that does not build), and Blender as
a module is far too heavy a dependency for one kernel.  It is Lengyel's method
("Computing Tangent Space Basis Vectors for an Arbitrary Mesh", 2001): each
triangle's UV derivatives dP/du and dP/dv are summed at its corners, the sum of
dP/du is Gram-Schmidt orthogonalised against the vertex normal, and the handedness
``w`` is the sign that makes ``cross(normal, tangent) * w`` follow the bitangent.
On a mesh whose UV charts are split at mirror seams (as exporters write them) it
agrees with MikkTSpace in direction and handedness; it differs in weighting (no
angle weights, no per-corner splitting), so a baked map shows slightly different
shading where triangles of very different UV scale share a vertex.

Convention: glTF's ``v`` runs *down* the image while a normal map's +Y points *up*
it, so the bitangent is measured against -dP/dv; an unmirrored quad (u right,
image upright) gets ``w = +1``, as glTF viewers expect.
"""

from __future__ import annotations

import numpy as np

_DEGENERATE_UV = 1e-20
"""|du1 dv2 - du2 dv1| below which a triangle has no UV frame and adds nothing."""


def vertex_tangents(positions: np.ndarray, normals: np.ndarray, uv: np.ndarray, triangles: np.ndarray) -> np.ndarray:
    """``(n, 4)`` float32 tangents: unit xyz orthogonal to the normal, ``w`` = +1 or -1.

    Parameters
    ----------
    positions, normals : (n, 3) array
        Vertex positions and unit normals (any common space; the tangents come out in it).
    uv : (n, 2) array
        The normal map's texture coordinates in glTF's convention (v = 0 at the image top).
    triangles : (m, 3) int array

    Returns
    -------
    (n, 4) float32 array
        Vertices that no triangle with a UV frame touches get an arbitrary unit vector
        orthogonal to their normal and ``w = +1``, so the attribute is always valid glTF.
    """
    n = np.asarray(normals, np.float64)
    sdir, tdir = _triangle_directions(np.asarray(positions, np.float64), np.asarray(uv, np.float64), triangles)
    corners = np.asarray(triangles, np.int64).ravel()
    tan = _accumulate(corners, np.repeat(sdir, 3, axis=0), len(n))
    bit = _accumulate(corners, np.repeat(tdir, 3, axis=0), len(n))
    tan = tan - n * (n * tan).sum(1, keepdims=True)
    ln = np.linalg.norm(tan, axis=1, keepdims=True)
    tan = np.where(ln > 1e-12, tan / np.where(ln > 1e-12, ln, 1.0), _perpendicular(n))
    w = np.where((np.cross(n, tan) * bit).sum(1) < 0, -1.0, 1.0)
    return np.concatenate([tan, w[:, None]], axis=1).astype(np.float32)


def _triangle_directions(p: np.ndarray, uv: np.ndarray, tris: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per-triangle dP/du and dP/dv' (v' = -v, up the image); zero where the UVs are degenerate."""
    t = uv * np.array([1.0, -1.0])
    e1, e2 = p[tris[:, 1]] - p[tris[:, 0]], p[tris[:, 2]] - p[tris[:, 0]]
    d1, d2 = t[tris[:, 1]] - t[tris[:, 0]], t[tris[:, 2]] - t[tris[:, 0]]
    det = d1[:, 0] * d2[:, 1] - d2[:, 0] * d1[:, 1]
    ok = np.abs(det) > _DEGENERATE_UV
    r = np.where(ok, 1.0 / np.where(ok, det, 1.0), 0.0)[:, None]
    sdir = (e1 * d2[:, 1:2] - e2 * d1[:, 1:2]) * r
    tdir = (e2 * d1[:, 0:1] - e1 * d2[:, 0:1]) * r
    return sdir, tdir


def _accumulate(index: np.ndarray, values: np.ndarray, n: int) -> np.ndarray:
    """Sum ``values`` rows into ``n`` rows by ``index`` (one bincount per component)."""
    return np.stack([np.bincount(index, weights=values[:, k], minlength=n) for k in range(3)], axis=1)


def _perpendicular(n: np.ndarray) -> np.ndarray:
    """A unit vector orthogonal to each normal (crossed with the axis it is least aligned with)."""
    axis = np.eye(3)[np.argmin(np.abs(n), axis=1)]
    c = np.cross(n, axis)
    ln = np.linalg.norm(c, axis=1, keepdims=True)
    return np.where(ln > 1e-12, c / np.where(ln > 1e-12, ln, 1.0), [1.0, 0.0, 0.0])
