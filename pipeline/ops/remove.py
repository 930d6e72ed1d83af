"""``remove``: drop the selected sub-meshes (e.g. hidden body parts under clothes).

A mesh shared by several nodes is copied before its primitives are dropped, so
removing one instance never changes another.  Orphaned materials, textures and
images are pruned so the budget's texture memory reflects what is left.
"""

from __future__ import annotations

import copy
from typing import Literal

from pydantic import Field

from pipeline.gltf.asset import Asset, SubMesh
from pipeline.mesh.prune import prune
from pipeline.ops.base import OpContext, StepOptions

NAME = "remove"


class Options(StepOptions):
    """Options of ``remove``: only the selection (``select``/``exclude``)."""

    op: Literal["remove"] = Field(description="Remove the selected sub-meshes.")


def run(asset: Asset, targets: list[SubMesh], options: Options, ctx: OpContext) -> dict:
    by_node: dict[int, set[int]] = {}
    for sm in targets:
        by_node.setdefault(sm.node, set()).add(sm.primitive)
    users: dict[int, int] = {}
    for n in asset.nodes:
        if n.mesh is not None:
            users[n.mesh] = users.get(n.mesh, 0) + 1
    for ni, prims in by_node.items():
        node = asset.nodes[ni]
        mesh = asset.meshes[node.mesh]
        if users[node.mesh] > 1:
            mesh = copy.deepcopy(mesh)
            asset.meshes.append(mesh)
            users[node.mesh] -= 1
            node.mesh = len(asset.meshes) - 1
        mesh.primitives = [p for k, p in enumerate(mesh.primitives) if k not in prims]
        if not mesh.primitives:
            node.mesh = None
            node.skin = None
            node.weights = None
    pruned = prune(asset)
    return {"removed": [sm.name for sm in targets], "pruned": pruned}
