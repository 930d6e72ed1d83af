"""``guarded_decimate``: the strongest reduction whose silhouettes stay within a guard.

Section 4 of the paper: plain decimation of the hair removed 6,000 polygons but left a
jagged profile and was rejected.  This op automates that judgement.  For each selected
sub-mesh it bisects on the kept-triangle ratio (between ``min_ratio`` and 1) and accepts
the smallest ratio whose result passes :func:`guard_check`:

* silhouettes of the posed sub-mesh from ``views`` (profiles, front, back, top), rendered
  orthographically at ``resolution`` pixels (the *reference resolution*), compared to the
  original by IoU (``min_iou``) and by the largest outline deviation in pixels
  (``max_contour_px``);
* the Hausdorff distance relative to the bounding-box diagonal (``max_hausdorff``).

When no tried ratio passes, the sub-mesh is left unchanged and the metrics say so, with
the numbers measured at the mildest reduction tried.  The worst view's before/after
silhouettes are written as a PNG into the run's output folder for ``report.html``.

Why these defaults (measured on MakeHuman's ``Hair.ponytail01``, 5,352 triangles, with
the careful collapse the op uses by default, ``lock_borders = true``, at 512 px):

* ratio 0.9: IoU >= 0.999, outline deviation 1-2 px: rasterisation noise;
* ratio 0.75 (the ~25% reduction): IoU >= 0.995 per view, deviation <= 3.2 px;
* ratio 0.6: deviation 4-5 px (strand tips start to shorten); ratio 0.25 (the paper's
  rejected 6,000-polygon cut, in proportion): IoU ~0.95, deviation > 10 px.

So ``max_contour_px = 4`` (0.8% of the frame; ~3 mm on a 40 cm hairdo) sits above the
1-2 px noise floor and below where strands visibly shorten; ``min_iou = 0.99`` catches
broad thinning that moves no single outline point far; ``max_hausdorff = 0.03`` is a
ceiling that catches interior damage the outline cannot see (the hair's own
max Hausdorff is already ~0.013 at ratio 0.9, from its thinnest strand cards).
"""

from __future__ import annotations

import copy
from typing import Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from pipeline.anim.skinning import posed_positions
from pipeline.files import atomic_write, safe_stem
from pipeline.gltf.asset import Asset, SubMesh
from pipeline.mesh.decimation import DecimationError, decimate_primitive
from pipeline.mesh.geom_error import hausdorff
from pipeline.ops import decimate
from pipeline.ops.base import OpContext, OpError, StepOptions
from pipeline.render.silhouette import VIEWS as SILHOUETTE_VIEWS
from pipeline.render.silhouette import compare_masks, pair_image, render_silhouettes
from pipeline.texture.images import encode_png

NAME = "guarded_decimate"

ViewName = Literal[tuple(SILHOUETTE_VIEWS)]
ALL_VIEWS = ["profile_left", "profile_right", "front", "back", "top"]
"""The default views, profiles first (the paper's lesson: decimation shows in the profile)."""
_DECIMATE = decimate.Options.model_fields


class GuardOptions(BaseModel):
    """Thresholds of the silhouette guard (usable on their own by other ops)."""

    model_config = ConfigDict(extra="forbid")

    views: list[ViewName] = Field(default_factory=lambda: list(ALL_VIEWS), description="Orthographic views judged. Default: both profiles, front, back, top.")
    resolution: int = Field(512, ge=64, le=4096, description="Reference resolution: square silhouette size in pixels. Default 512.")
    min_iou: float = Field(0.99, ge=0, le=1, description="Smallest IoU of before/after silhouettes allowed in any view. Default 0.99.")
    max_contour_px: float = Field(4.0, ge=0, description="Largest outline deviation allowed in any view, in pixels at the reference resolution. Default 4.")
    max_hausdorff: float = Field(0.03, gt=0, description="Largest symmetric Hausdorff distance allowed, relative to the bounding-box diagonal. Default 0.03.")


class Options(StepOptions, GuardOptions):
    """Options of ``guarded_decimate``."""

    op: Literal["guarded_decimate"] = Field(description="Decimate as far as the silhouette guard allows.")
    min_ratio: float = Field(0.2, gt=0, le=1, description="Strongest reduction tried: smallest fraction of triangles kept. Default 0.2.")
    iterations: int = Field(6, ge=1, le=20, description="Bisection steps on the ratio after trying min_ratio. Default 6.")
    backend: decimate.Backend = Field(_DECIMATE["backend"].default, description=f'Decimation backend (see decimate). Default "{_DECIMATE["backend"].default}".')
    lock_borders: bool = Field(True, description="Keep open borders (hair-card outlines) fixed: the careful collapse for cards. Default true.")
    lock_seams: bool = Field(_DECIMATE["lock_seams"].default, description="Keep UV-seam vertices fixed. Default false.")
    aggressiveness: float = Field(
        _DECIMATE["aggressiveness"].default, ge=0, le=10, description=f"fast-simplification's agg (see decimate). Default {_DECIMATE['aggressiveness'].default:g}."
    )


def _guard_fields(opts) -> GuardOptions:
    if isinstance(opts, GuardOptions) and type(opts) is GuardOptions:
        return opts
    if isinstance(opts, BaseModel):
        return GuardOptions(**{k: getattr(opts, k) for k in GuardOptions.model_fields})
    return GuardOptions(**(opts or {}))


def _posed(asset: Asset, targets: list[SubMesh]) -> tuple[np.ndarray, np.ndarray]:
    """World-space rest-pose triangles of the targets, concatenated."""
    world = asset.world_matrices()
    pts, tris, off = [], [], 0
    for sm in targets:
        p = posed_positions(asset, sm, world)
        t = asset.primitive(sm).triangles().astype(np.int64)
        pts.append(p)
        tris.append(t + off)
        off += len(p)
    if not pts:
        return np.zeros((0, 3)), np.zeros((0, 3), np.int64)
    return np.concatenate(pts), np.concatenate(tris)


def guard_check(asset_before: Asset, asset_after: Asset, targets: list[SubMesh], guard_options=None, keep_masks: bool = False) -> dict:
    """Judge whether ``asset_after``'s targets still look like ``asset_before``'s.

    Returns ``{"passed", "views": [{"view", "iou", "contour_px", "passed"}],
    "hausdorff_mean_rel", "hausdorff_max_rel", "worst_view", "reasons": [str]}``; with
    ``keep_masks`` also ``"worst_masks": (before, after)`` boolean arrays (not JSON).
    ``guard_options`` is a :class:`GuardOptions`, a model with the same fields, or a dict.
    """
    g = _guard_fields(guard_options)
    pa, ta = _posed(asset_before, targets)
    pb, tb = _posed(asset_after, targets)
    masks = render_silhouettes([(pa, ta), (pb, tb)], views=g.views, resolution=g.resolution)
    rows = []
    reasons = []
    worst, worst_score = None, -np.inf
    for v in g.views:
        c = compare_masks(masks[v][0], masks[v][1])
        ok = c["iou"] >= g.min_iou and c["contour_px"] <= g.max_contour_px
        rows.append({"view": v, "iou": round(c["iou"], 5), "contour_px": round(c["contour_px"], 2), "passed": bool(ok)})
        if c["iou"] < g.min_iou:
            reasons.append(f"{v}: IoU {c['iou']:.4f} < {g.min_iou}")
        if c["contour_px"] > g.max_contour_px:
            reasons.append(f"{v}: outline moved {c['contour_px']:.1f} px > {g.max_contour_px} px at {g.resolution} px")
        # badness: how far past (or short of) each threshold, whichever is worse
        score = max((g.min_iou - c["iou"]) / max(1 - g.min_iou, 1e-6), (c["contour_px"] - g.max_contour_px) / max(g.max_contour_px, 1e-6))
        if score > worst_score:
            worst, worst_score = v, score
    h = hausdorff(pa, ta, pb, tb, samples=8000)
    if h["max_rel"] > g.max_hausdorff:
        reasons.append(f"Hausdorff {h['max_rel']:.4f} of the diagonal > {g.max_hausdorff}")
    out = {
        "passed": not reasons,
        "views": rows,
        "hausdorff_mean_rel": round(h["mean_rel"], 6),
        "hausdorff_max_rel": round(h["max_rel"], 6),
        "worst_view": worst,
        "reasons": reasons,
    }
    if keep_masks and worst is not None:
        out["worst_masks"] = (masks[worst][0], masks[worst][1])
    return out


def _with_primitive(asset: Asset, sm: SubMesh, prim) -> Asset:
    """Shallow copy of ``asset`` whose (mesh, primitive) is replaced; nothing else is copied."""
    out = copy.copy(asset)
    out.meshes = list(asset.meshes)
    mesh = copy.copy(asset.meshes[sm.mesh])
    mesh.primitives = list(mesh.primitives)
    mesh.primitives[sm.primitive] = prim
    out.meshes[sm.mesh] = mesh
    return out


def _attempt(asset: Asset, sm: SubMesh, ratio: float, options: Options, ctx: OpContext, tried: list):
    """Decimate ``sm`` to ``ratio`` and judge it; appends a summary to ``tried``."""
    try:
        new, info = decimate_primitive(
            asset.primitive(sm), ratio=ratio, backend=options.backend, lock_borders=options.lock_borders,
            lock_seams=options.lock_seams, aggressiveness=options.aggressiveness, seed=ctx.seed,
        )
    except DecimationError as e:
        raise OpError(f"guarded_decimate: {sm.name}: {e}") from None
    res = guard_check(asset, _with_primitive(asset, sm, new), [sm], options, keep_masks=True)
    tried.append({"ratio": round(ratio, 4), "triangles": new.triangle_count, "passed": res["passed"]})
    return new, info, res


def run(asset: Asset, targets: list[SubMesh], options: Options, ctx: OpContext) -> dict:
    per = []
    images = []
    groups = decimate.unique_primitives(targets)
    for gi, (sm, inst) in enumerate(groups):
        prim = asset.primitive(sm)
        n = prim.triangle_count
        row: dict = {"name": sm.name, "node_path": sm.node_path, "triangles_before": n}
        if prim.mode != 4 or n < 8:
            row.update({"triangles_after": n, "reduced": False, "reasons": ["not a triangle primitive with at least 8 triangles"]})
            per.append(row)
            continue
        tried = []

        best = None  # (ratio, new, info, res) of the strongest passing reduction
        mildest_fail = None
        lo, hi = options.min_ratio, 1.0  # hi: known to pass (unchanged)
        steps = [options.min_ratio] + [None] * options.iterations
        for k, r in enumerate(steps):
            ctx.report_progress((gi + k / len(steps)) / len(groups), f"{sm.name}")
            ratio = r if r is not None else 0.5 * (lo + hi)
            if r is None and (hi - lo) * n < 1:
                break
            new, info, res = _attempt(asset, sm, ratio, options, ctx, tried)
            if res["passed"]:
                best = (ratio, new, info, res)
                hi = ratio
                if r is not None:
                    break  # the strongest reduction allowed already passes
            else:
                if mildest_fail is None or ratio > mildest_fail[0]:
                    mildest_fail = (ratio, new, info, res)
                lo = ratio
        chosen = best if best is not None else mildest_fail
        _ratio, new, info, res = chosen
        masks = res.pop("worst_masks", None)
        if best is not None:
            asset.meshes[sm.mesh].primitives[sm.primitive] = new
            row.update({"triangles_after": new.triangle_count, "reduced": True, "ratio": round(best[0], 4)})
        else:
            row.update({
                "triangles_after": n,
                "reduced": False,
                "ratio": 1.0,
                "refused_ratio": round(mildest_fail[0], 4),
                "message": f"guarded_decimate: {sm.name} left unchanged: even keeping {mildest_fail[0]:.0%} "
                           f"({new.triangle_count} triangles) fails the guard: " + "; ".join(res["reasons"]),
            })
        row.update({
            "views": res["views"],
            "hausdorff_mean_rel": res["hausdorff_mean_rel"],
            "hausdorff_max_rel": res["hausdorff_max_rel"],
            "worst_view": res["worst_view"],
            "reasons": res["reasons"],
            "tried": tried,
            "guard": {k: getattr(options, k) for k in GuardOptions.model_fields},
        })
        if len(inst) > 1:
            row["instances"] = [s.node_path for s in inst]
        if masks is not None and ctx.out_dir is not None:
            rel = f"{safe_stem(options.name or NAME, 'mesh')}_{safe_stem(sm.name, 'mesh')}_silhouette_{res['worst_view']}.png"
            path = ctx.out_dir / rel
            path.parent.mkdir(parents=True, exist_ok=True)
            atomic_write(path, encode_png(pair_image(*masks)))
            label = f"{sm.name}: {res['worst_view']} silhouette, before | after | overlay (red lost, cyan gained)" + ("" if best is not None else " at the refused ratio")
            images.append({"label": label, "path": rel})
            row["image"] = rel
        per.append(row)
    ctx.report_progress(1.0, "")
    return {
        "meshes": per,
        "triangles_before": sum(p["triangles_before"] for p in per),
        "triangles_after": sum(p["triangles_after"] for p in per),
        "reduced": [p["name"] for p in per if p.get("reduced")],
        "unchanged": [p["name"] for p in per if not p.get("reduced")],
        "images": images,
    }
