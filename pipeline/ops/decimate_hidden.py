"""``decimate_hidden``: reduce or remove only what no viewer can see; leave every visible triangle.

The scalp under the hair, the neck under a collar and the inside of a mouth cost as
much to draw as the face, yet never show.  This op finds the triangles of each
selected sub-mesh that are hidden from every direction (:mod:`pipeline.mesh.visibility`,
ray-cast against the whole avatar at rest), locks every vertex of a visible triangle,
and decimates the hidden region to ``hidden_ratio`` of its triangles.  The hidden
surface is simplified, not deleted, so a pose that uncovers a little of it (a head
turn under a collar) shows a coarser surface rather than a hole.

With ``mode = "remove"`` hidden triangles farther than ``margin_rings`` from the
visible region are deleted instead (the usual "delete the body under the clothes" of
real-time avatars).  Visibility is then the union over ``poses`` (rest and, e.g., sign
poses), so a surface that some pose uncovers is kept; deleting creates no new
triangles, so nothing can poke through.

In ``decimate`` mode, collapsing a hidden region can push a new, larger triangle through a visible surface
(the skin behind an eyeball poking through the eye).  So the locked region is grown by
``margin_rings`` rings of triangles first, and the result is checked: visibility is
cast again and any triangle visible now that was not an untouched visible triangle
before means a poke-through; the op then retries with a wider margin, and leaves the
sub-mesh unchanged (saying so) when even the widest margin pokes through.
"""

from __future__ import annotations

from typing import Literal

import numpy as np
from pydantic import Field

from pipeline.anim.posespec import PoseUnavailable, resolve_pose_spec
from pipeline.errors import InputError
from pipeline.gltf.asset import Asset, SubMesh
from pipeline.gltf.select import select
from pipeline.mesh.decimation import DecimationError, decimate_primitive
from pipeline.mesh.visibility import visible_triangles
from pipeline.ops import decimate
from pipeline.ops.base import OpContext, OpError, StepOptions

NAME = "decimate_hidden"


class Options(StepOptions):
    """Options of ``decimate_hidden``."""

    op: Literal["decimate_hidden"] = Field(description="Decimate only the triangles hidden from every direction.")
    hidden_ratio: float = Field(0.15, gt=0, le=1, description="Fraction of the hidden triangles to keep. Default 0.15.")
    directions: int = Field(96, ge=6, le=4096, description="View directions tested (Fibonacci sphere). Default 96.")
    occluders: list[str] = Field(default_factory=lambda: ["*"], description="Sub-meshes that may hide others (selectors). Default: all.")
    backend: decimate.Backend = Field(
        decimate.Options.model_fields["backend"].default, description=f"Decimation backend (see decimate). Default {decimate.Options.model_fields['backend'].default}."
    )
    mode: Literal["decimate", "remove"] = Field("decimate", description="Simplify the hidden region (`decimate`) or delete it (`remove`). Default decimate.")
    poses: list[str] = Field(
        default_factory=lambda: ["rest"],
        description="Poses whose visibility is united: 'rest', morph specs 'blink_L=1', sign poses 'THINK@0.5' (as in [validation]), "
        "and joint rotations 'rotate:jaw:x:20' or 'rotate:neck:y:40;rotate:head:x:15'. Default rest.",
    )
    min_hidden_fraction: float = Field(0.05, ge=0, le=1, description="Skip a sub-mesh when less than this fraction of it is hidden. Default 0.05.")
    margin_rings: int = Field(1, ge=0, le=8, description="Rings of hidden triangles around the visible region also kept. Default 1.")
    max_margin_rings: int = Field(4, ge=0, le=16, description="Widest margin tried when the result pokes through a visible surface. Default 4.")


def _grow(tris_w: np.ndarray, mark: np.ndarray, rings: int) -> np.ndarray:
    """Triangles within ``rings`` vertex-rings of the marked ones (welded vertex ids)."""
    mark = mark.copy()
    nv = int(tris_w.max()) + 1 if len(tris_w) else 0
    for _ in range(rings):
        vm = np.zeros(nv, dtype=bool)
        vm[tris_w[mark].reshape(-1)] = True
        mark = vm[tris_w].any(axis=1)
    return mark


def _pose_worlds(asset: Asset, poses: list[str]) -> list:
    out = []
    for spec in poses:
        try:
            world, _ = resolve_pose_spec(asset, spec, source="decimate_hidden", place="poses")
        except PoseUnavailable:
            continue  # a morph pose moves no joint: the rest pose covers it
        except InputError as e:
            raise OpError(f"decimate_hidden: {e.message}") from None
        out.append(world)
    return out or [None]


def _remove_triangles(prim, keep: np.ndarray) -> None:
    """Drop triangles (and vertices nothing uses any more) from a primitive in place."""
    tris = prim.triangles()[keep]
    used = np.unique(tris.reshape(-1))
    remap = np.full(prim.vertex_count, -1, dtype=np.int64)
    remap[used] = np.arange(len(used))
    prim.attributes = {k: v[used] for k, v in prim.attributes.items()}
    prim.targets = [{k: v[used] for k, v in t.items()} for t in prim.targets]
    prim.indices = remap[tris].reshape(-1).astype(np.uint32)


def _tri_keys(pos: np.ndarray, tris: np.ndarray) -> np.ndarray:
    """Order-free byte keys of triangles by their corner positions (to compare meshes)."""
    corners = pos[tris].astype(np.float32)  # (t, 3, 3)
    c = np.sort(corners.view(np.dtype((np.void, 12))).reshape(len(tris), 3), axis=1)
    return np.ascontiguousarray(c).view(np.dtype((np.void, 36))).reshape(-1)


def run(asset: Asset, targets: list[SubMesh], options: Options, ctx: OpContext) -> dict:
    occ = select(asset, options.occluders, allow_empty=True)
    worlds = _pose_worlds(asset, options.poses)
    done = set()
    rows = []
    for k, sm in enumerate(targets):
        key = (sm.mesh, sm.primitive)
        if key in done:
            continue
        done.add(key)
        prim = asset.primitive(sm)
        n = prim.triangle_count
        if prim.mode != 4 or n == 0:
            continue
        ctx.report_progress(k / max(len(targets), 1), sm.name)
        vis = np.zeros(n, dtype=bool)
        for world in worlds:
            vis |= visible_triangles(asset, sm, options.directions, occ, world=world)
        hidden = int((~vis).sum())
        row = {"name": sm.name, "triangles_before": n, "hidden_triangles": hidden, "hidden_fraction": round(hidden / n, 4)}
        if hidden < options.min_hidden_fraction * n:
            row.update(triangles_after=n, changed=False, note="almost all visible")
            rows.append(row)
            continue
        tris = prim.triangles()
        _, welded = np.unique(prim.positions, axis=0, return_inverse=True)
        tris_w = welded.reshape(-1)[tris]
        if options.mode == "remove":
            keep = _grow(tris_w, vis, options.margin_rings)
            _remove_triangles(prim, keep)
            row.update(triangles_after=prim.triangle_count, changed=bool((~keep).any()), removed=int((~keep).sum()), margin_rings=options.margin_rings)
            rows.append(row)
            continue
        visible_keys = set(_tri_keys(prim.positions, tris[vis]).tolist())
        accepted = None
        tries = []
        for rings in range(options.margin_rings, options.max_margin_rings + 1):
            keep = _grow(tris_w, vis, rings)
            locked = prim.positions[np.unique(tris[keep].reshape(-1))]
            target = int(keep.sum() + np.ceil(options.hidden_ratio * (~keep).sum()))
            if target >= n:
                break
            try:
                new, info = decimate_primitive(prim, target_triangles=target, backend=options.backend, lock_materials=True, locked_positions=locked, seed=ctx.seed)
            except DecimationError as e:
                raise OpError(f"decimate_hidden: {sm.name}: {e}") from None
            old = asset.meshes[sm.mesh].primitives[sm.primitive]
            asset.meshes[sm.mesh].primitives[sm.primitive] = new
            now = np.zeros(new.triangle_count, dtype=bool)
            for world in worlds:
                now |= visible_triangles(asset, sm, options.directions, occ, world=world)
            asset.meshes[sm.mesh].primitives[sm.primitive] = old
            new_keys = _tri_keys(new.positions, new.triangles()[now])
            poke = int(sum(k not in visible_keys for k in new_keys.tolist()))
            tries.append({"margin_rings": rings, "triangles": new.triangle_count, "poke_through_triangles": poke})
            if poke == 0:
                accepted = (new, info, target)
                break
        row["tries"] = tries
        if accepted is None:
            row.update(triangles_after=n, changed=False, note="every margin tried let a simplified hidden triangle show; left unchanged")
            rows.append(row)
            continue
        new, info, target = accepted
        asset.meshes[sm.mesh].primitives[sm.primitive] = new
        row.update(
            triangles_after=new.triangle_count,
            changed=True,
            target=target,
            hausdorff_mean_rel=info["hausdorff_mean_rel"],
            hausdorff_max_rel=info["hausdorff_max_rel"],
        )
        rows.append(row)
    return {
        "meshes": rows,
        "triangles_before": sum(r["triangles_before"] for r in rows),
        "triangles_after": sum(r["triangles_after"] for r in rows),
        "directions": options.directions,
    }
