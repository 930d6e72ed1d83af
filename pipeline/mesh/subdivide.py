"""1:4 midpoint subdivision of a triangle primitive, carrying every vertex attribute.

Why: the scaling benchmark (and anyone stress-testing an op) needs the *same* avatar at
4x and 16x the triangles, still skinned and still morphable, so that the recipe does the
same work on a bigger input.  Midpoint subdivision keeps the surface exactly where it was
(every new vertex lies on an input edge), so errors measured against the original stay
meaningful, and it keeps UV seams and hard edges: the subdivision runs on the
primitive's own vertices, so the two split vertices of a seam edge get two midpoints at
the same position, each with its own side's UV and normal.

Attributes at a midpoint
------------------------
* floats (positions, UVs, colours, ...): the mean of the two endpoints;
* ``NORMAL``: the mean, renormalised (a mean of unit vectors is shorter than 1);
  ``TANGENT``: xyz likewise, ``w`` (handedness) from the first endpoint;
* ``JOINTS_n``/``WEIGHTS_n``: the union of both endpoints' influences, each weighted
  1/2, weights of a joint present at both ends summed, the 4 largest kept and
  renormalised to sum 1 (in ``JOINTS_0``/``WEIGHTS_0``; further sets are zero there),
  the same rule :mod:`pipeline.mesh.decimation` uses;
* other integer attributes (ids): the first endpoint's value;
* morph target deltas: the mean (a morph is linear in its deltas, so the subdivided
  mesh morphs exactly like the original).
"""

from __future__ import annotations

import re

import numpy as np

from pipeline.gltf.asset import Primitive
from pipeline.mesh.decimation import top4_weights

_SKIN = re.compile(r"^(JOINTS|WEIGHTS)_(\d+)$")


class SubdivisionError(ValueError):
    """A primitive that cannot be subdivided (not triangles, bad level)."""


def _unique_edges(tris: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray]:
    """``(edges (e, 2) as (lo, hi), edge id per triangle corner-edge (t, 3))``.

    Corner-edge ``k`` of a triangle runs from corner ``k`` to corner ``k + 1``.
    """
    a = tris
    b = np.roll(tris, -1, axis=1)
    lo, hi = np.minimum(a, b), np.maximum(a, b)
    key = lo.astype(np.int64) * np.int64(n) + hi
    uniq, inv = np.unique(key.ravel(), return_inverse=True)
    edges = np.stack([uniq // n, uniq % n], axis=1)
    return edges, inv.reshape(tris.shape)


def _merge_influences(prim: Primitive, lo: np.ndarray, hi: np.ndarray) -> dict[str, np.ndarray]:
    """Midpoint skin sets: union of both endpoints' influences, top 4, renormalised."""
    sets = sorted({int(m.group(2)) for k in prim.attributes if (m := _SKIN.match(k))})
    sets = [s for s in sets if f"JOINTS_{s}" in prim.attributes and f"WEIGHTS_{s}" in prim.attributes]
    if not sets:
        return {}
    j = np.concatenate([prim.attributes[f"JOINTS_{s}"][e].astype(np.int64) for e in (lo, hi) for s in sets], axis=1)
    w = np.concatenate([0.5 * prim.attributes[f"WEIGHTS_{s}"][e].astype(np.float64) for e in (lo, hi) for s in sets], axis=1)
    c = j.shape[1]
    eq = j[:, :, None] == j[:, None, :]  # (e, c, c): column k and column m name the same joint
    summed = (eq * w[:, None, :]).sum(axis=2)
    seen_before = (eq & np.tril(np.ones((c, c), dtype=bool), -1)[None]).any(axis=2)
    merged = np.where(seen_before, 0.0, summed)
    jj, ww = top4_weights([j], [merged])
    out = {}
    for s in sets:
        jsrc, wsrc = prim.attributes[f"JOINTS_{s}"], prim.attributes[f"WEIGHTS_{s}"]
        out[f"JOINTS_{s}"] = np.zeros((len(lo), jsrc.shape[1]), dtype=jsrc.dtype)
        out[f"WEIGHTS_{s}"] = np.zeros((len(lo), wsrc.shape[1]), dtype=wsrc.dtype)
    first = sets[0]
    k = min(4, out[f"JOINTS_{first}"].shape[1])
    out[f"JOINTS_{first}"][:, :k] = jj[:, :k]
    out[f"WEIGHTS_{first}"][:, :k] = ww[:, :k]
    return out


def _midpoint(name: str, arr: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    if not np.issubdtype(arr.dtype, np.floating):
        return arr[lo].copy()
    mid = 0.5 * (arr[lo].astype(np.float64) + arr[hi].astype(np.float64))
    if name == "NORMAL" or name == "TANGENT":
        xyz = mid[:, :3]
        norm = np.linalg.norm(xyz, axis=1, keepdims=True)
        mid[:, :3] = np.where(norm > 1e-12, xyz / np.where(norm > 1e-12, norm, 1.0), arr[lo][:, :3])
        if name == "TANGENT" and arr.shape[1] == 4:
            mid[:, 3] = arr[lo][:, 3]
    return mid.astype(arr.dtype)


def _subdivide_once(prim: Primitive) -> Primitive:
    tris = prim.triangles().astype(np.int64)
    n = prim.vertex_count
    edges, corner_edge = _unique_edges(tris, n)
    lo, hi = edges[:, 0], edges[:, 1]
    skin = _merge_influences(prim, lo, hi)
    attrs = {}
    for name, arr in prim.attributes.items():
        mid = skin[name] if name in skin else _midpoint(name, arr, lo, hi)
        attrs[name] = np.concatenate([arr, mid.astype(arr.dtype)])
    targets = [{k: np.concatenate([d, _midpoint("", d, lo, hi)]) for k, d in t.items()} for t in prim.targets]
    m = corner_edge + n  # midpoint vertex of corner-edge k (corner k -> k+1)
    a, b, c = tris[:, 0], tris[:, 1], tris[:, 2]
    ab, bc, ca = m[:, 0], m[:, 1], m[:, 2]
    new = np.stack(
        [
            np.stack([a, ab, ca], axis=1),
            np.stack([ab, b, bc], axis=1),
            np.stack([ca, bc, c], axis=1),
            np.stack([ab, bc, ca], axis=1),
        ],
        axis=1,
    )  # (t, 4, 3): a triangle's four children stay together, in input order
    return Primitive(
        attributes=attrs,
        indices=new.reshape(-1).astype(np.uint32),
        mode=4,
        material=prim.material,
        targets=targets,
        extras=dict(prim.extras),
        extensions=dict(prim.extensions),
    )


def subdivide_primitive(prim: Primitive, levels: int = 1) -> Primitive:
    """Split every triangle into 4 at its edge midpoints, ``levels`` times (x4 each).

    Parameters
    ----------
    prim : Primitive
        Triangle primitive (mode 4, indexed or not); not modified.
    levels : int
        Number of 1:4 passes (0 returns a copy; 2 gives 16x the triangles).

    Returns
    -------
    Primitive
        Indexed primitive with ``4**levels`` times the triangles; the input vertices
        come first, unchanged, followed by the midpoints of each pass.  Triangle
        orientation (winding) is kept.

    Raises
    ------
    SubdivisionError
        For a non-triangle primitive or a negative/non-integer level.
    """
    if isinstance(levels, bool) or not isinstance(levels, (int, np.integer)) or levels < 0:
        raise SubdivisionError(f"subdivide: levels must be an integer >= 0, got {levels!r}")
    if prim.mode != 4:
        raise SubdivisionError(f"subdivide: only triangle primitives (mode 4) can be subdivided, got mode {prim.mode}")
    out = prim.copy()
    if out.indices is None:
        out.indices = np.arange(out.vertex_count - out.vertex_count % 3, dtype=np.uint32)
    for _ in range(int(levels)):
        out = _subdivide_once(out)
    return out
