"""``weld``: merge vertices equal in position and every attribute within a tolerance.

Exported avatars often split vertices that are identical (per-face export), which
costs vertex throughput and breaks decimators' topology.  Two vertices merge only
when *all* their attributes (UVs, normals, colours, joints, weights and every morph
delta) agree within the tolerances, so seams, hard edges and morph behaviour are
kept.  Vectorised: attributes are quantised to integer grids and de-duplicated with
``np.unique`` over rows.
"""

from __future__ import annotations

from typing import Literal

import numpy as np
from pydantic import Field

from pipeline.gltf.asset import Asset, SubMesh
from pipeline.ops.base import OpContext, StepOptions

NAME = "weld"


class Options(StepOptions):
    """Options of ``weld``."""

    op: Literal["weld"] = Field(description="Merge duplicate vertices.")
    tolerance: float = Field(1e-6, ge=0, description="Position tolerance in metres (model units). Default 1e-6.")
    attribute_tolerance: float = Field(1e-4, ge=0, description="Tolerance for UVs, normals, colours, weights and morph deltas. Default 1e-4.")
    drop_degenerate: bool = Field(True, description="Drop triangles that collapse to a line or point after welding. Default true.")


def _quantise(a: np.ndarray, tol: float) -> np.ndarray:
    a = np.asarray(a, dtype=np.float64).reshape(len(a), -1)
    if tol <= 0:
        return np.ascontiguousarray(a).view(np.int64)
    return np.rint(a / tol).astype(np.int64)


def weld_primitive(prim, tol: float, attr_tol: float, drop_degenerate: bool = True) -> tuple[int, int]:
    """Weld one primitive in place; returns (vertices before, after)."""
    n = prim.vertex_count
    cols = [_quantise(prim.attributes["POSITION"], tol)]
    for name in sorted(prim.attributes):
        if name == "POSITION":
            continue
        arr = prim.attributes[name]
        cols.append(arr.astype(np.int64).reshape(n, -1) if arr.dtype.kind in "iu" else _quantise(arr, attr_tol))
    for t in prim.targets:
        for name in sorted(t):
            cols.append(_quantise(t[name], tol if name == "POSITION" else attr_tol))
    key = np.ascontiguousarray(np.concatenate(cols, axis=1))
    _, first, inverse = np.unique(key, axis=0, return_index=True, return_inverse=True)
    inverse = inverse.reshape(-1)
    # keep first-occurrence order so output is stable and close to the input order
    order = np.argsort(first, kind="stable")
    rank = np.empty_like(order)
    rank[order] = np.arange(len(order))
    keep = first[order]
    remap = rank[inverse]
    prim.attributes = {k: v[keep] for k, v in prim.attributes.items()}
    prim.targets = [{k: v[keep] for k, v in t.items()} for t in prim.targets]
    tris = remap[prim.triangles().astype(np.int64)]
    if drop_degenerate and len(tris):
        ok = (tris[:, 0] != tris[:, 1]) & (tris[:, 1] != tris[:, 2]) & (tris[:, 0] != tris[:, 2])
        tris = tris[ok]
    prim.indices = tris.reshape(-1).astype(np.uint32)
    return n, len(keep)


def run(asset: Asset, targets: list[SubMesh], options: Options, ctx: OpContext) -> dict:
    done = set()
    per = []
    for sm in targets:
        key = (sm.mesh, sm.primitive)
        if key in done:
            continue
        done.add(key)
        prim = asset.primitive(sm)
        if prim.mode != 4:
            continue
        before, after = weld_primitive(prim, options.tolerance, options.attribute_tolerance, options.drop_degenerate)
        per.append({"name": sm.name, "vertices_before": before, "vertices_after": after})
    return {
        "meshes": per,
        "vertices_before": sum(p["vertices_before"] for p in per),
        "vertices_after": sum(p["vertices_after"] for p in per),
    }
