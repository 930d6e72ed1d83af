"""KHR_mesh_quantization: integer (normalized or not) vertex attributes.

Read: the accessor reader decodes every component type and ``normalized`` flag to float
arrays, so kernels never see quantized data (and the name is dropped from
``extensionsUsed``/``extensionsRequired`` on load).

Written: when the writer is asked for ``mesh = "quantize"`` or ``"meshopt"``
(:class:`pipeline.gltf.writer.MeshEncoding`), with gltfpack's default precisions so that
the output is as small as what users compare it with:

========================  ===========================================  =====================
attribute                 stored as                                    error bound
========================  ===========================================  =====================
POSITION                  uint16 on a uniform grid of ``2**bits - 1``  half a grid step per
                          steps over the group's bounding box (below)  axis (morphed: one)
morph POSITION deltas     int16 in grid steps (float if out of range)  half a grid step
NORMAL, TANGENT           int8 normalized                              0.5/127 per component
morph NORMAL/TANGENT      int16 normalized (float if beyond +-1)       0.5/32767
TEXCOORD_n in [0, 1]      uint16 normalized (else float)               0.5/65535
COLOR_n                   uint16 normalized                            0.5/65535
WEIGHTS_n                 uint8 normalized, each vertex summing to 255  2.5/255 (the residual
                                                                       goes to its largest)
========================  ===========================================  =====================

The grid's dequantization ``D`` (translate to the box's corner, scale by one step) must
be applied by the client.  glTF ignores a skinned mesh node's transform, so for skinned
meshes ``D`` is folded into the skin's inverse bind matrices instead (``IBM @ D``; what
gltfpack does), which needs every mesh drawn with that skin to share one grid.  An
unskinned mesh drawn by one node with no children and no animated transform gets ``D``
folded into that node's matrix.  Any other mesh (instanced by several nodes, under a
node with children, an animated node, a skin shared with such a mesh) keeps float
positions: correct everywhere, only larger.  The scale is uniform, so normals stay
normals under ``D``.
"""

from __future__ import annotations

from collections import defaultdict
from dataclasses import dataclass, field

import numpy as np

from pipeline.gltf.extensions import Extension

NAME = "KHR_mesh_quantization"
EXTENSION = Extension(
    names=(NAME,),
    read="decoded",
    write="written on request (mesh = quantize/meshopt): integer attributes, dequantization in node matrices or inverse bind matrices",
)
POSITION_BITS = 14
"""Default position precision (gltfpack's ``-vp 14``): 1/16383 of the largest box side."""


@dataclass
class Plan:
    """Where each mesh's position grid is undone.

    Attributes
    ----------
    grids
        Mesh index -> its dequantization matrix ``D`` (row-major, ``p = D @ q``); meshes
        not in it keep float positions.
    skins
        Skin index -> the ``D`` its inverse bind matrices are multiplied by.
    nodes
        Node index -> the ``D`` its local matrix is multiplied by.
    """

    grids: dict[int, np.ndarray] = field(default_factory=dict)
    skins: dict[int, np.ndarray] = field(default_factory=dict)
    nodes: dict[int, np.ndarray] = field(default_factory=dict)


def plan(asset, bits: int = POSITION_BITS) -> Plan:
    """One position grid per skin (all its meshes) and per lone unskinned mesh node."""
    out = Plan()
    for key, meshes in _groups(asset).items():
        d = _grid(np.concatenate([p.positions for mi in meshes for p in asset.meshes[mi].primitives]), bits)
        out.grids.update(dict.fromkeys(meshes, d))
        (out.skins if key[0] == "skin" else out.nodes)[key[1]] = d
    return out


def _groups(asset) -> dict[tuple[str, int], list[int]]:
    """``("skin", s) | ("node", n) -> meshes`` that can share a grid undone there."""
    users: dict[int, list[int]] = defaultdict(list)
    for ni, n in enumerate(asset.nodes):
        if n.mesh is not None:
            users[n.mesh].append(ni)
    animated = {c.node for a in asset.animations for c in a.channels if c.path != "weights"}
    by_skin: dict[int, set[int]] = defaultdict(set)
    groups: dict[tuple[str, int], list[int]] = defaultdict(list)
    for mi, nodes in sorted(users.items()):
        skins = {asset.nodes[n].skin for n in nodes}
        for s in skins - {None}:
            by_skin[s].add(mi)
        if len(skins) == 1 and None not in skins:
            groups[("skin", skins.pop())].append(mi)
        elif len(nodes) == 1 and skins == {None} and not asset.nodes[nodes[0]].children and nodes[0] not in animated:
            groups[("node", nodes[0])].append(mi)
    return {k: v for k, v in groups.items() if k[0] == "node" or set(v) == by_skin[k[1]]}


def _grid(points: np.ndarray, bits: int) -> np.ndarray:
    lo = points.min(axis=0).astype(np.float64)
    step = float((points.max(axis=0) - lo).max()) / (2**bits - 1) or 1.0
    d = np.diag([step, step, step, 1.0])
    d[:3, 3] = lo
    return d


def _unorm(a: np.ndarray, dtype) -> np.ndarray:
    top = np.iinfo(dtype).max
    return np.rint(np.clip(a, 0.0, 1.0) * top).astype(dtype)


def _snorm(a: np.ndarray, dtype) -> np.ndarray:
    top = np.iinfo(dtype).max
    return np.rint(np.clip(a, -1.0, 1.0) * top).astype(dtype)


def weights(sets: list[np.ndarray]) -> list[np.ndarray]:
    """WEIGHTS_0.. as uint8 normalized whose every vertex sums to exactly 255 (the
    validator's unit-sum rule): rounded, the rounding residual added to the largest."""
    w = np.concatenate(sets, axis=1).astype(np.float64)
    total = w.sum(axis=1, keepdims=True)
    q = np.rint(np.divide(w, total, out=np.zeros_like(w), where=total > 0) * 255).astype(np.int64)
    rows = np.flatnonzero(total[:, 0] > 0)
    q[rows, q[rows].argmax(axis=1)] += 255 - q[rows].sum(axis=1)
    return np.split(q.astype(np.uint8), len(sets), axis=1)


def attribute(name: str, arr: np.ndarray, grid: np.ndarray | None) -> tuple[np.ndarray, bool]:
    """``(stored array, normalized)`` of one base attribute (not WEIGHTS_n: :func:`weights`)."""
    base = name.split("_")[0]
    if base == "POSITION" and grid is not None:
        return np.rint((arr - grid[:3, 3]) / grid[0, 0]).astype(np.uint16), False
    if base in ("NORMAL", "TANGENT"):
        return _snorm(arr, np.int8), True
    if base == "TEXCOORD" and arr.size and arr.min() >= 0 and arr.max() <= 1:
        return _unorm(arr, np.uint16), True
    if base == "COLOR":
        return _unorm(arr, np.uint16), True
    return arr.astype(np.float32), False


def target(name: str, arr: np.ndarray, grid: np.ndarray | None) -> tuple[np.ndarray, bool]:
    """``(stored array, normalized)`` of one morph target delta."""
    if name == "POSITION" and grid is not None:
        steps = arr / grid[0, 0]
        if np.abs(steps).max(initial=0) <= 32767:
            return np.rint(steps).astype(np.int16), False
        return steps.astype(np.float32), False
    if name in ("NORMAL", "TANGENT") and np.abs(arr).max(initial=0) <= 1:
        return _snorm(arr, np.int16), True
    return arr.astype(np.float32), False
