"""``merge_bones``: fold leaf bones that move little into their ancestor bone.

In the spirit of the VRChat avatar optimizers' bone merging: a helper bone at the end of
a chain (MakeHuman's breast, tongue-side and lip-corner bones) costs a bone in every
platform's count, yet nothing drives it.  Its vertex weights go to its nearest ancestor
joint and it leaves the skin; chains and small subtrees fold upward as long as what they
move together stays small (:func:`pipeline.mesh.bones.plan_leaf_merges`).  What
``prune_bones`` keeps is never merged: humanoid bones the runtime drives (the fingers of
the sign poses, eyes, jaw), animated nodes, VRM spring and constraint nodes, skeleton
roots and the ``keep`` list; nor is a bone below such a node.

Why its own op and not an option of ``prune_bones``: pruning moves no vertex in any pose
and removes nothing anyone could animate; merging takes away bones an outside animator
could have used (a lip corner), and moves vertices wherever a file's rest pose differs from
its bind pose.  A recipe opts into that separately, and the report shows it as its own
step, with every merged bone, its share and the bone that took its weight.
"""

from __future__ import annotations

from typing import Literal

import numpy as np
from pydantic import Field

from pipeline.gltf.asset import Asset, SubMesh
from pipeline.mesh.bones import drop_joints, move_weights, plan_leaf_merges, skinned_meshes
from pipeline.ops.base import OpContext, StepOptions
from pipeline.ops.prune_bones import needed_joints

NAME = "merge_bones"


class Options(StepOptions):
    """Options of ``merge_bones`` (the selection is not used: skins are merged whole)."""

    op: Literal["merge_bones"] = Field(description="Give the weights of small leaf bones to their ancestor bone and take them out of the skin.")
    max_share: float = Field(
        0.002, ge=0, le=1,
        description="A leaf bone (with what was merged into it) whose vertex weights sum to at most this fraction of its skin's "
        "vertex count is merged. Default 0.002 (0.2 %): MakeHuman's breast, tongue-side and lip-corner bones, not its eyelids (0.47 %).",
    )
    max_shift: float = Field(
        1e-4, ge=0,
        description="A merge that moves any vertex at rest by more than this (model units, metres in glTF) is refused and reported. "
        "Default 0.0001 (0.1 mm): zero where the rest pose is the bind pose.",
    )
    keep: list[str] = Field(default_factory=list, description="Globs on joint node names that are never merged.")


def run(asset: Asset, targets: list[SubMesh], options: Options, ctx: OpContext) -> dict:
    protected = needed_joints(asset, options.keep)
    merged: list[dict] = []
    refused: list[dict] = []
    skipped: list[dict] = []
    before = sum(len(s.joints) for s in asset.skins)
    for si in range(len(asset.skins)):
        if skinned_meshes(asset, si)[1]:
            skipped.append({"skin": si, "reason": "a mesh of this skin is also drawn with another skin"})
            continue
        into, done, no = plan_leaf_merges(asset, si, protected, options.max_share, options.max_shift)
        merged += done
        refused += no
        if done:
            move_weights(asset, si, into)
            drop_joints(asset, si, into != np.arange(len(into)))
    return {"joints_before": before, "joints_after": sum(len(s.joints) for s in asset.skins), "merged": merged, "refused": refused, "skipped": skipped}
