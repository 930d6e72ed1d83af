"""``fit_budget``: land the avatar on a triangle budget, spending triangles where they show.

Existing tools take a ratio per mesh; artists think in budgets ("70k for VRChat PC").
This op takes the budget for the *whole* avatar, subtracts what the unselected parts
use, and allocates the rest over the selected parts:

* each part's **salience** is ``importance * (visible_pixels / triangles) ** exponent``:
  ``importance`` comes from the recipe (face, eyes and hands high; hidden parts low)
  and the pixels from depth-tested coverage renders in the validation views
  (:mod:`pipeline.render.coverage`).  A part drawn with many triangles per visible
  pixel (lashes, teeth behind lips, a body under clothes) loses least by reduction;
* the kept fraction of a part is ``clip(lambda * salience, min_ratio, 1)``, with
  ``lambda`` found by bisection so the kept triangles sum to the budget;
* each part is then decimated to its target with :func:`pipeline.mesh.decimation.decimate_primitive`
  (or, for parts listed in ``guarded``, under the silhouette guard of ``guarded_decimate``,
  which may keep more); what a guarded part keeps beyond its target is taken back from
  the others in a second round, and a final round corrects simplifier overshoot.

The report shows the allocation table: importance, coverage, salience, target and
result per part.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

import numpy as np
from pydantic import Field, model_validator

from pipeline.budget.check import PRESETS
from pipeline.gltf.asset import Asset, SubMesh
from pipeline.gltf.roles import roles
from pipeline.gltf.select import names_match
from pipeline.gltf.stats import totals
from pipeline.mesh.decimation import DecimationError, decimate_primitive
from pipeline.ops import decimate
from pipeline.ops import guarded_decimate as gd
from pipeline.ops.base import OpContext, OpError, Salience, StepOptions
from pipeline.render.coverage import coverage  # pyrender itself is imported only when rendering

NAME = "fit_budget"
_DECIMATE = decimate.Options.model_fields


class Options(StepOptions, Salience):
    """Options of ``fit_budget``."""

    op: Literal["fit_budget"] = Field(description="Decimate the selected parts so the whole avatar fits a triangle budget.")
    triangles: int | None = Field(None, gt=0, description="Triangle budget for the whole avatar (all parts, selected or not).")
    preset: str | None = Field(None, description="Take the budget from this preset's triangle limit (e.g. vrchat-pc-good).")
    margin: float = Field(0.01, ge=0, lt=0.5, description="Aim this fraction under the budget, for simplifier overshoot. Default 0.01.")
    views: list[str] = Field(default_factory=lambda: ["face", "upper_body", "full"], description="Views whose visible pixels weight the allocation.")
    exponent: float = Field(0.5, ge=0, le=2, description="Exponent on pixels-per-triangle in the salience. 0 ignores coverage. Default 0.5.")
    min_ratio: float = Field(0.05, gt=0, le=1, description="No part is reduced below this fraction of its triangles. Default 0.05.")
    guarded: list[str] = Field(default_factory=list, description="Selectors of parts reduced under the silhouette guard (e.g. hair).")
    backend: decimate.Backend = Field(_DECIMATE["backend"].default, description="Decimation backend (see decimate). Default fast.")
    lock_borders: bool = Field(_DECIMATE["lock_borders"].default, description="Keep open borders fixed while decimating. Default false.")
    lock_seams: bool = Field(_DECIMATE["lock_seams"].default, description="Keep UV-seam vertices fixed. Default false.")

    @model_validator(mode="after")
    def _one_budget(self):
        if (self.triangles is None) == (self.preset is None):
            raise ValueError("give exactly one of `triangles` or `preset`")
        return self


def budget_from(options: Options) -> int:
    if options.triangles is not None:
        return int(options.triangles)
    p = PRESETS.get(options.preset or "")
    if p is None or "triangles" not in p:
        raise OpError(f"fit_budget: preset {options.preset!r} has no triangle limit (known: {', '.join(k for k, v in PRESETS.items() if 'triangles' in v)})")
    return int(p["triangles"])


def allocate(n: np.ndarray, salience: np.ndarray, available: float, min_ratio: float) -> np.ndarray:
    """Kept fraction per part: ``clip(lambda * salience, min_ratio, 1)`` summing to ``available``.

    Monotone in ``lambda``, so bisection finds it; if even ``min_ratio`` everywhere is
    over ``available`` the minimum is returned (the caller reports the overshoot).
    """
    n = np.asarray(n, dtype=np.float64)
    s = np.maximum(np.asarray(salience, dtype=np.float64), 1e-12)
    if n.sum() <= available:
        return np.ones_like(n)
    if (n * min_ratio).sum() >= available:
        return np.full_like(n, min_ratio)
    lo, hi = 0.0, 1.0 / s.min()
    for _ in range(100):
        lam = 0.5 * (lo + hi)
        kept = (n * np.clip(lam * s, min_ratio, 1.0)).sum()
        if kept > available:
            hi = lam
        else:
            lo = lam
    return np.clip(lo * s, min_ratio, 1.0)


def _is_guarded(sm: SubMesh, options: Options, role: str) -> bool:
    return any(names_match([sm.name, sm.node_path], p, role) for p in options.guarded)


def _reduce_guarded(asset: Asset, sm: SubMesh, target: int, options: Options, ctx: OpContext) -> tuple[int, dict]:
    """Reduce under the silhouette guard, never below ``target``; returns (triangles, metrics)."""
    prim = asset.primitive(sm)
    n = prim.triangle_count
    opts = gd.Options(op="guarded_decimate", select=[sm.name], min_ratio=max(target / n, 1e-3), backend=options.backend)
    metrics = gd.run(asset, [sm], opts, ctx)
    return asset.primitive(sm).triangle_count, metrics


def _unique_parts(asset: Asset, targets: list[SubMesh]) -> tuple[list[SubMesh], dict[tuple[int, int], int]]:
    """One sub-mesh per selected (mesh, primitive), and how many nodes instance each.

    A mesh drawn by several nodes is decimated once but costs its triangles once per
    instance, so the budget counts instances while the work is done per primitive;
    non-triangle and empty primitives have nothing to reduce.
    """
    uniq: dict[tuple[int, int], SubMesh] = {}
    instances: dict[tuple[int, int], int] = {}
    for sm in targets:
        key = (sm.mesh, sm.primitive)
        uniq.setdefault(key, sm)
    for sm in asset.submeshes():
        key = (sm.mesh, sm.primitive)
        if key in uniq:
            instances[key] = instances.get(key, 0) + 1
    parts = [sm for sm in uniq.values() if asset.primitive(sm).mode == 4 and asset.primitive(sm).triangle_count > 0]
    return parts, instances


def _coverage_pixels(asset: Asset, parts: list[SubMesh], options: Options) -> dict[str, int]:
    """Visible pixels per part summed over the validation views (0 everywhere without them).

    Depth-tested coverage, not projected area, so parts hidden behind others (teeth
    behind lips, a body under clothes) count as little as a viewer sees of them.
    """
    cov_px = {sm.name: 0 for sm in parts}
    if options.exponent > 0 and options.views:
        cov = coverage(asset, options.views, options.coverage_size, subs=parts)
        for per_view in cov.values():
            for name, px in per_view.items():
                cov_px[name] += px
    return cov_px


def _salience(asset: Asset, parts: list[SubMesh], instances: dict, cov_px: dict[str, int], options: Options) -> tuple[np.ndarray, ...]:
    """``(n, importance, pixels, salience)`` per part, salience normalised to a maximum of 1.

    Pixels per triangle says where triangles show: a part with many triangles per
    visible pixel loses least by reduction; ``+ 1`` keeps unseen parts above zero so
    the allocation still orders them by importance.
    """
    n = np.array([asset.primitive(sm).triangle_count * instances[(sm.mesh, sm.primitive)] for sm in parts], dtype=np.float64)
    role = roles(asset)
    imp = np.array([options.importance_of(sm, role[sm.key].role) for sm in parts])
    px = np.array([cov_px[sm.name] for sm in parts], dtype=np.float64)
    density = (px + 1.0) / n
    sal = imp * density ** options.exponent
    sal = sal / sal.max()
    return n, imp, px, sal


@dataclass
class _Progress:
    """Triangles per part as the rounds go, and what each reduction reported.

    ``current`` counts instances, like ``n``; ``errors`` keeps each part's worst
    Hausdorff error over the rounds, since a later round starts from the earlier result.
    """

    current: np.ndarray
    errors: dict[str, dict] = field(default_factory=dict)
    guard_metrics: dict[str, dict] = field(default_factory=dict)


def _reduce_guarded_parts(
    asset: Asset, parts: list[SubMesh], instances: dict, guarded: np.ndarray, ratios: np.ndarray, n: np.ndarray, options: Options, ctx: OpContext, prog: _Progress
) -> np.ndarray:
    """Reduce the guarded parts first; returns the mask of parts still to reduce.

    The silhouette guard may keep more than asked, so guarded parts go first and the
    others are re-planned with what the guard really kept.
    """
    done = np.zeros(len(parts), dtype=bool)
    for i in np.flatnonzero(guarded):
        sm = parts[i]
        if ratios[i] < 1.0:
            got, gm = _reduce_guarded(asset, sm, int(ratios[i] * n[i] / instances[(sm.mesh, sm.primitive)]), options, ctx)
            prog.current[i] = got * instances[(sm.mesh, sm.primitive)]
            prog.guard_metrics[sm.name] = gm
        done[i] = True
    return ~done


def _decimate_part(asset: Asset, sm: SubMesh, want: int, options: Options, ctx: OpContext) -> tuple[int, dict]:
    """Decimate one part in place to ``want`` triangles; returns (triangles, kernel info).

    A kernel refusal becomes an :class:`OpError` naming the part, so the recipe
    reports which part of the budget could not be met.
    """
    try:
        new, info = decimate_primitive(
            asset.primitive(sm), target_triangles=want, backend=options.backend, lock_borders=options.lock_borders, lock_seams=options.lock_seams, seed=ctx.seed
        )
    except DecimationError as e:
        raise OpError(f"fit_budget: {sm.name}: {e}") from None
    asset.meshes[sm.mesh].primitives[sm.primitive] = new
    return new.triangle_count, info


def _worst_error(prev: dict | None, info: dict) -> dict:
    """A part's Hausdorff errors, the worst of this round and the earlier ones."""
    return {
        "hausdorff_mean_rel": info["hausdorff_mean_rel"] if prev is None else max(prev["hausdorff_mean_rel"], info["hausdorff_mean_rel"]),
        "hausdorff_max_rel": info["hausdorff_max_rel"] if prev is None else max(prev["hausdorff_max_rel"], info["hausdorff_max_rel"]),
    }


def _decimate_rounds(
    asset: Asset, parts: list[SubMesh], instances: dict, rest: np.ndarray, ratios: np.ndarray, n: np.ndarray,
    budget: tuple[int, int], options: Options, ctx: OpContext, prog: _Progress,
) -> np.ndarray:
    """Up to 3 rounds of decimating the unguarded parts; returns the final kept ratios.

    Simplifiers overshoot their targets, so after each round the excess over the goal
    is taken back from the parts still above their floor, in proportion to their slack;
    a round stops early once the goal is met or nothing has slack left.
    """
    fixed, goal = budget
    for rnd in range(3):
        for k, i in enumerate(np.flatnonzero(rest)):
            sm = parts[i]
            inst = instances[(sm.mesh, sm.primitive)]
            want = max(4, int(np.floor(ratios[i] * n[i] / inst)))
            if want >= asset.primitive(sm).triangle_count:
                continue
            ctx.report_progress(0.1 + 0.8 * (rnd * rest.sum() + k) / (3 * max(rest.sum(), 1)), sm.name)
            got, info = _decimate_part(asset, sm, want, options, ctx)
            prog.current[i] = got * inst
            prog.errors[sm.name] = _worst_error(prog.errors.get(sm.name), info)
        over = fixed + prog.current.sum() - goal
        if over <= 0:
            break
        # simplifier overshoot: take it back from the parts still above their floor
        floor = n * options.min_ratio + 4
        slack = np.where(rest & (prog.current > floor), prog.current - floor, 0.0)
        if slack.sum() <= 0:
            break
        take = over * slack / slack.sum()
        ratios = np.where(slack > 0, (prog.current - take) / n, ratios)
    return ratios


def _allocation_rows(parts: list[SubMesh], imp, px, sal, n, ratios, guarded, prog: _Progress) -> list[dict]:
    """The report's allocation table: why each part got its target and what it kept."""
    current = prog.current
    rows = []
    for i, sm in enumerate(parts):
        row = {
            "name": sm.name,
            "importance": float(imp[i]),
            "coverage_px": int(px[i]),
            "salience": round(float(sal[i]), 4),
            "triangles_before": int(n[i]),
            "target": int(round(ratios[i] * n[i])) if not guarded[i] else None,
            "triangles_after": int(current[i]),
            "ratio": round(float(current[i] / n[i]), 4),
            "method": "guarded_decimate" if guarded[i] else ("decimate" if current[i] < n[i] else "kept"),
        }
        row.update(prog.errors.get(sm.name, {}))
        if sm.name in prog.guard_metrics:
            row["guard"] = prog.guard_metrics[sm.name]
        rows.append(row)
    return rows


def run(asset: Asset, targets: list[SubMesh], options: Options, ctx: OpContext) -> dict:
    """Fit the avatar to the budget: measure, allocate, reduce guarded parts, then the rest.

    The budget covers the whole avatar, so the unselected parts' triangles are fixed
    and only what is left is allocated over the selected parts.
    """
    budget = budget_from(options)
    goal = int(np.floor(budget * (1.0 - options.margin)))
    # one entry per (mesh, primitive); instances multiply its cost
    parts, instances = _unique_parts(asset, targets)
    whole = totals(asset)["triangles"]
    selected = sum(asset.primitive(sm).triangle_count * instances[(sm.mesh, sm.primitive)] for sm in parts)
    fixed = whole - selected
    result = {"budget": budget, "goal": goal, "triangles_before": whole, "fixed_triangles": fixed, "allocation": []}
    if whole <= goal:
        result.update(triangles_after=whole, changed=False, note="already within budget")
        return result
    if fixed >= goal:
        raise OpError(f"fit_budget: the parts outside the selection alone have {fixed:,} triangles, over the budget goal {goal:,}; select more parts")

    ctx.report_progress(0.05, "coverage")
    cov_px = _coverage_pixels(asset, parts, options)
    n, imp, px, sal = _salience(asset, parts, instances, cov_px, options)
    role = roles(asset)
    guarded = np.array([_is_guarded(sm, options, role[sm.key].role) for sm in parts])

    ratios = allocate(n, sal, goal - fixed, options.min_ratio)
    prog = _Progress(n.copy())
    # round 1: guarded parts first (they may keep more than asked), then re-plan the rest
    rest = _reduce_guarded_parts(asset, parts, instances, guarded, ratios, n, options, ctx, prog)
    if rest.any():
        avail = goal - fixed - prog.current[~rest].sum()
        ratios[rest] = allocate(n[rest], sal[rest], avail, options.min_ratio)
    ratios = _decimate_rounds(asset, parts, instances, rest, ratios, n, (fixed, goal), options, ctx, prog)
    rows = _allocation_rows(parts, imp, px, sal, n, ratios, guarded, prog)
    after = totals(asset)["triangles"]
    result.update(triangles_after=after, changed=True, within_budget=bool(after <= budget), allocation=rows, coverage_views=list(options.views))
    images = [img for gm in prog.guard_metrics.values() for img in gm.get("images", [])]
    if images:
        result["images"] = images
    return result
