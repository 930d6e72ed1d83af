"""``prune_morphs``: remove morph targets that nothing can ever weight.

Every target costs its deltas in the file and a blend in every frame of a client that
evaluates all of them.  A target stays when something can set its weight:

* a VRM expression or VRM 0.x blend shape binds it (the extension modules'
  ``referenced_morphs``);
* a glTF animation animates it (a nonzero key in a ``weights`` channel of a node that
  draws the mesh) or a default weight (mesh or node ``weights``) shows it at rest;
* the bundled runtime can pick it: the morphs each expression of
  :data:`pipeline.anim.expressions.EXPRESSIONS` finds on this avatar, every morph the
  sign library's clips key, and the morphs of the ``poses`` given (validation poses);
* the recipe's ``keep`` list names it (globs on the target name, or ``<mesh>:target<k>``
  for an unnamed one).

The rest leave every primitive of the mesh, with its default weights, ``targetNames`` and
animation columns (:mod:`pipeline.mesh.morphs`); VRM binds follow their targets' new
indices.  Each removal is listed in the step's metrics and warnings.
"""

from __future__ import annotations

from fnmatch import fnmatchcase
from typing import Literal

import numpy as np
from pydantic import Field

from pipeline.anim.clip import library, load_clip
from pipeline.anim.expressions import EXPRESSIONS, expression_morphs
from pipeline.anim.posespec import morph_names, resolve_pose_spec
from pipeline.gltf.asset import Asset, SubMesh
from pipeline.gltf.references import referenced_morphs
from pipeline.mesh.morphs import drop_targets, target_count, weights_samplers
from pipeline.ops.base import OpContext, StepOptions

NAME = "prune_morphs"


class Options(StepOptions):
    """Options of ``prune_morphs`` (the selection is not used: every mesh is pruned)."""

    op: Literal["prune_morphs"] = Field(description="Remove morph targets no expression, animation, runtime lookup, pose or keep-list references.")
    keep: list[str] = Field(default_factory=list, description="Globs on morph target names (or `<mesh>:target<k>` for unnamed ones) that are always kept. Default none.")
    poses: list[str] | None = Field(
        None, description="Pose specs (the validation.poses grammar) whose morphs are kept. Default: the recipe's validation poses (none outside a recipe)."
    )


def _runtime_names(asset: Asset, poses: list[str]) -> dict[str, str]:
    """Morph name -> why the bundled runtime can weight it."""
    known = morph_names(asset)
    out = {m: f"sign clip {name}" for name in library() for k in load_clip(name).keys for m in (k.morphs or {})}
    for expr in EXPRESSIONS:
        out.update({m: f"expression {expr!r} (runtime lookup)" for m in expression_morphs(expr, known) or ()})
    for spec in poses:
        out.update({m: f"pose {spec!r}" for m in (resolve_pose_spec(asset, spec, place="prune_morphs.poses", strict=False)[1] or {})})
    return out


def _animated(asset: Asset) -> dict[tuple[int, int], str]:
    """``(mesh, target)`` with a nonzero animation key or default weight; a mesh whose
    weights sampler also animates another mesh keeps every target (its columns are shared)."""
    out: dict[tuple[int, int], str] = {}
    for sampler, meshes in weights_samplers(asset).values():
        for mi in meshes:
            n = target_count(asset, mi)
            cols = range(n) if len(meshes) > 1 else np.flatnonzero(np.any(np.asarray(sampler.output).reshape(-1, max(n, 1)) != 0, axis=0))
            out.update({(mi, int(k)): "animated" if len(meshes) == 1 else "its animation sampler also drives another mesh" for k in cols})
    for mi, m in enumerate(asset.meshes):
        defaults = [m.weights or []] + [n.weights or [] for n in asset.nodes if n.mesh == mi]
        out.update({(mi, k): "nonzero default weight" for w in defaults for k, v in enumerate(w) if v})
    return out


def _reasons(asset: Asset, options: Options, ctx: OpContext) -> dict[tuple[int, int], str]:
    """Why each kept ``(mesh, target)`` is kept."""
    runtime = _runtime_names(asset, options.poses if options.poses is not None else list(ctx.poses or []))
    out = {**referenced_morphs(asset), **_animated(asset)}
    for mi, m in enumerate(asset.meshes):
        for k, label in enumerate(m.target_labels(mi)):
            if (mi, k) in out:
                continue
            if label in runtime:
                out[(mi, k)] = runtime[label]
            elif any(fnmatchcase(label, g) for g in options.keep):
                out[(mi, k)] = "keep list"
    return out


def run(asset: Asset, targets: list[SubMesh], options: Options, ctx: OpContext) -> dict:
    reasons = _reasons(asset, options, ctx)
    kept = {f"{asset.meshes[mi].name or f'mesh{mi}'}:{asset.meshes[mi].target_labels(mi)[k]}": why
            for (mi, k), why in sorted(reasons.items()) if 0 <= mi < len(asset.meshes) and 0 <= k < target_count(asset, mi)}
    per_mesh, removed, warnings = {}, {}, []
    for mi, m in enumerate(asset.meshes):
        n = target_count(asset, mi)
        if n == 0:
            continue
        labels, label = m.target_labels(mi), m.name or f"mesh{mi}"
        keep = np.array([(mi, k) in reasons for k in range(n)])
        per_mesh[label] = {"before": n, "after": int(keep.sum())}
        if keep.all():
            continue
        removed[label] = [labels[k] for k in np.flatnonzero(~keep)]
        warnings.append(f"prune_morphs: {label}: removed {len(removed[label])} of {n} morph targets nothing references ({', '.join(removed[label])})")
        drop_targets(asset, mi, keep)
    return {"morphs_before": sum(v["before"] for v in per_mesh.values()), "morphs_after": sum(v["after"] for v in per_mesh.values()),
            "meshes": per_mesh, "removed": removed, "kept": kept, "warnings": warnings}
