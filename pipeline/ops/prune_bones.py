"""``prune_bones``: take joints that move no vertex out of the skins.

In the spirit of the VRChat avatar optimizers: a joint with no weight costs a bone in
every platform's count and does nothing.  Joints that something else needs stay: the
humanoid bones (the animation runtime and VRM clients drive them), VRM spring-bone
joints and constraint nodes, animated nodes, each skin's skeleton root, and the recipe's
``keep`` list.  The nodes themselves are never removed, so poses and children are
unchanged (:mod:`pipeline.mesh.bones`).
"""

from __future__ import annotations

from fnmatch import fnmatchcase
from typing import Literal

import numpy as np
from pydantic import Field

from pipeline.anim.skeleton import BoneMapError, resolve_bone_map
from pipeline.gltf.asset import Asset, SubMesh
from pipeline.gltf.references import driven_nodes
from pipeline.mesh.bones import drop_joints, joint_weights, skinned_meshes
from pipeline.ops.base import OpContext, StepOptions

NAME = "prune_bones"
#: VRM humanoid bones the runtime never drives, kept as humanoid by their VRM names
VRM_ONLY_BONES = ("leftToes", "rightToes")


class Options(StepOptions):
    """Options of ``prune_bones`` (the selection is not used: skins are pruned whole)."""

    op: Literal["prune_bones"] = Field(description="Remove skin joints that carry no vertex weight.")
    min_weight: float = Field(0.0, ge=0, description="A joint whose summed weight over all vertices is at most this is unused. Default 0.")
    keep: list[str] = Field(default_factory=list, description="Globs on joint node names that are always kept.")


def needed_joints(asset: Asset, keep: list[str]) -> set[int]:
    """Nodes that must stay joints: humanoid bones the runtime drives (fingers, eyes and jaw
    included), animated nodes, skeleton roots, VRM spring/constraint nodes, ``keep`` globs."""
    try:
        needed = set(resolve_bone_map(asset)[1].values())
    except BoneMapError:
        needed = set()
    needed |= {c.node for a in asset.animations for c in a.channels}
    needed |= {s.skeleton for s in asset.skins if s.skeleton is not None}
    needed |= {i for i, n in enumerate(asset.nodes) if n.name and (n.name in VRM_ONLY_BONES or any(fnmatchcase(n.name, g) for g in keep))}
    return needed | driven_nodes(asset)


def run(asset: Asset, targets: list[SubMesh], options: Options, ctx: OpContext) -> dict:
    needed = needed_joints(asset, options.keep)
    removed: list[str] = []
    skipped: list[dict] = []
    before = sum(len(s.joints) for s in asset.skins)
    for si, skin in enumerate(asset.skins):
        if skinned_meshes(asset, si)[1]:
            skipped.append({"skin": si, "reason": "a mesh of this skin is also drawn with another skin"})
            continue
        drop = joint_weights(asset, si) <= options.min_weight
        drop &= ~np.isin(np.asarray(skin.joints), list(needed))
        if drop.any() and not drop.all():
            removed += [asset.nodes[j].name or f"node{j}" for j, d in zip(skin.joints, drop) if d]
            drop_joints(asset, si, drop)
    return {"joints_before": before, "joints_after": sum(len(s.joints) for s in asset.skins), "removed": removed, "skipped": skipped}
