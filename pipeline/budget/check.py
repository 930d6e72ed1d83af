"""Budgets: platform presets, custom and per-part limits, results, JUnit/JSON output.

Limits are upper bounds on the figures of :mod:`pipeline.gltf.stats` (see there for how
each is counted).  VRChat counts skinned meshes as mesh nodes with a skin and
material slots as primitives, which is what ``skinned_meshes`` and
``material_slots`` are.  Texture memory limits are in MiB (``texture_mb``, uncompressed RGBA8) or, for the VRChat
presets, in the decimal MB VRChat counts (``vrchat_pc_texture_mb``,
``vrchat_mobile_texture_mb``: see :mod:`pipeline.gltf.stats`).
A part limit may also be a fraction of the whole avatar (``triangles_fraction``),
which is how the paper states its head-region goal (under 30% of all polygons).
"""

from __future__ import annotations

import difflib
from typing import Any, Literal
from xml.sax.saxutils import escape

from pydantic import BaseModel, ConfigDict, Field, model_validator

from pipeline.errors import InputError
from pipeline.gltf.asset import Asset
from pipeline.gltf.roles import head_region_mask, neck_joints
from pipeline.gltf.select import names_match, select
from pipeline.gltf.stats import totals

LIMIT_METRICS = (
    "triangles",
    "vertices",
    "draw_calls",
    "materials",
    "textures",
    "texture_mb",
    "vrchat_pc_texture_mb",
    "vrchat_mobile_texture_mb",
    "bones",
    "meshes",
    "skinned_meshes",
    "material_slots",
    "max_influences",
    "max_texture_size",
    "non_power_of_two_textures",
    "morph_targets",
)


def _vrchat(tri, tex, skinned, meshes, slots, bones, platform="pc") -> dict:
    """A VRChat rank: its texture limit is on the texture memory VRChat itself counts."""
    return {"triangles": tri, f"vrchat_{platform}_texture_mb": tex, "skinned_meshes": skinned, "meshes": meshes, "material_slots": slots, "bones": bones}


PRESETS: dict[str, dict[str, Any]] = {
    "vrchat-pc-excellent": _vrchat(32000, 40, 1, 4, 4, 75),
    "vrchat-pc-good": _vrchat(70000, 75, 2, 8, 8, 150),
    "vrchat-pc-medium": _vrchat(70000, 110, 8, 16, 16, 256),
    "vrchat-pc-poor": _vrchat(70000, 150, 16, 24, 32, 400),
    "vrchat-mobile-excellent": _vrchat(7500, 10, 1, 1, 1, 75, "mobile"),
    "vrchat-mobile-good": _vrchat(10000, 18, 1, 1, 1, 90, "mobile"),
    "vrchat-mobile-medium": _vrchat(15000, 25, 2, 2, 2, 150, "mobile"),
    "vrchat-mobile-poor": _vrchat(20000, 40, 2, 2, 4, 150, "mobile"),
    # Ready Player Me: textures <= 2048 px, power of two, <= 4 influences; outfit and hair parts.
    "rpm": {
        "max_texture_size": 2048,
        "non_power_of_two_textures": 0,
        "max_influences": 4,
        "parts": {
            "hair": {"select": ["re:(?i)hair"], "allow_empty": True, "triangles": 5000},
            "outfit": {"select": ["re:(?i)(cloth|outfit|sweater|shirt|top|jacket|pants|trouser|skirt|dress|shoe)"], "allow_empty": True, "triangles": 15000},
        },
    },
    "roblox-body": {"triangles": 10742, "max_influences": 4},
}


class Limits(BaseModel):
    """Upper bounds; any field left out is not checked."""

    model_config = ConfigDict(extra="forbid")

    triangles: int | None = Field(None, ge=0, description="Max triangles.")
    triangles_fraction: float | None = Field(None, gt=0, le=1, description="Max triangles as a fraction of the whole avatar (parts only).")
    vertices: int | None = Field(None, ge=0)
    draw_calls: int | None = Field(None, ge=0)
    materials: int | None = Field(None, ge=0)
    textures: int | None = Field(None, ge=0)
    texture_mb: float | None = Field(None, ge=0, description="Max texture memory in MiB (w*h*4*4/3 per image).")
    vrchat_pc_texture_mb: float | None = Field(None, ge=0, description="Max texture memory in MB as VRChat PC counts it (DXT1/DXT5/BC5, mips).")
    vrchat_mobile_texture_mb: float | None = Field(None, ge=0, description="Max texture memory in MB as VRChat Quest counts it (ASTC 6x6, mips).")
    bones: int | None = Field(None, ge=0)
    meshes: int | None = Field(None, ge=0)
    skinned_meshes: int | None = Field(None, ge=0)
    material_slots: int | None = Field(None, ge=0)
    max_influences: int | None = Field(None, ge=0)
    max_texture_size: int | None = Field(None, ge=1)
    non_power_of_two_textures: int | None = Field(None, ge=0)
    morph_targets: int | None = Field(None, ge=0)


class PartBudget(Limits):
    """Limits for the sub-meshes a selector picks, or for a region of the skeleton (``[budget.parts.<name>]``)."""

    select: list[str] = Field(default_factory=list, description="Sub-mesh selectors (see pipeline.gltf.select).")
    exclude: list[str] = Field(default_factory=list)
    region: Literal["head"] | None = Field(
        None,
        description="Instead of selectors: `head` counts the triangles above the lowest neck joint at rest or following the neck, head, "
        "jaw or eye joints most (pipeline.gltf.roles.head_region_mask), whatever part they are in. Triangle limits only.",
    )
    allow_empty: bool = Field(False, description="A part matching nothing counts as 0 instead of an error.")

    @model_validator(mode="after")
    def _one_definition(self):
        if bool(self.select) == (self.region is not None):
            raise ValueError("give either `select` or `region`")
        other = [m for m in LIMIT_METRICS if m != "triangles" and getattr(self, m, None) is not None]
        if self.region is not None and other:
            raise ValueError(f"a `region` part takes triangle limits only, not {', '.join(other)}")
        return self


class BudgetSpec(Limits):
    """``[budget]``: a preset and/or explicit limits (explicit ones override the preset)."""

    preset: str | None = Field(None, description=f"One of: {', '.join(PRESETS)}.")
    parts: dict[str, PartBudget] = Field(default_factory=dict)


def resolve(spec: BudgetSpec, source: str = "recipe") -> tuple[dict, dict[str, PartBudget]]:
    """Whole-avatar limits and parts after applying the preset."""
    limits: dict[str, Any] = {}
    parts: dict[str, PartBudget] = {}
    if spec.preset:
        if spec.preset not in PRESETS:
            close = difflib.get_close_matches(spec.preset, PRESETS, n=3)
            raise InputError(source, "budget.preset", f"unknown preset {spec.preset!r}; known: {', '.join(PRESETS)}" + (f" (did you mean {close[0]}?)" if close else ""))
        p = dict(PRESETS[spec.preset])
        for name, part in p.pop("parts", {}).items():
            parts[name] = PartBudget(**part)
        limits.update(p)
    for k, v in spec.model_dump(exclude={"preset", "parts"}).items():
        if v is not None:
            limits[k] = v
    parts.update(spec.parts)
    return limits, parts


def check(asset: Asset, spec: BudgetSpec, source: str = "recipe") -> list[dict]:
    """One row per checked metric: ``{"metric", "part", "limit", "actual", "ok"}``."""
    limits, parts = resolve(spec, source)
    whole = totals(asset)
    rows = []
    for metric in LIMIT_METRICS:
        if metric in limits and limits[metric] is not None:
            rows.append(_row(metric, None, limits[metric], whole[metric]))
    for name, part in parts.items():
        t = _region_totals(asset, name, part, source) if part.region is not None else _selected_totals(asset, name, part, source)
        for metric in LIMIT_METRICS:
            lim = getattr(part, metric)
            if lim is not None:
                rows.append(_row(metric, name, lim, t[metric]))
        if part.triangles_fraction is not None:
            frac = t["triangles"] / whole["triangles"] if whole["triangles"] else 0.0
            rows.append(_row("triangles_fraction", name, part.triangles_fraction, round(frac, 4)))
    return rows


def _selected_totals(asset: Asset, name: str, part: PartBudget, source: str) -> dict:
    """Totals of the parts the selectors pick, sources inside merged primitives included."""
    subs = select(asset, part.select, part.exclude, allow_empty=True, source=source, place=f"budget.parts.{name}.select")
    merged = merged_part_triangles(asset, part.select, part.exclude, skip=subs)
    if not subs and not merged and not part.allow_empty:
        select(asset, part.select, part.exclude, source=source, place=f"budget.parts.{name}.select")  # raises, naming the closest
    t = totals(asset, subs)
    t["triangles"] += merged
    return t


def _region_totals(asset: Asset, name: str, part: PartBudget, source: str) -> dict:
    """``{"triangles"}`` of a skeleton-defined part (a region takes triangle limits only); no neck joint is bad input unless ``allow_empty``."""
    if not neck_joints(asset):
        if not part.allow_empty:
            raise InputError(source, f"budget.parts.{name}.region", "no neck joint on this avatar to find the head by")
        return {"triangles": 0}
    world = asset.world_matrices()
    return {"triangles": int(sum(int(head_region_mask(asset, sm, world).sum()) for sm in asset.submeshes()))}


def merged_part_triangles(asset: Asset, selectors: list[str], exclude: list[str], skip) -> int:
    """Triangles of selected *source* parts living inside merged primitives.

    ``merge`` records what it merged in ``primitive.extras["merged_from"]``
    (``[{"name", "node_path", "role", "first_triangle", "triangles"}]``), so part budgets
    such as the head region still measure after draw calls were merged.
    """
    skip_keys = {sm.key for sm in skip}
    total = 0
    for sm in asset.submeshes():
        if sm.key in skip_keys:
            continue
        for src in asset.primitive(sm).extras.get("merged_from", []) or []:
            names, role = [str(src.get("name", "")), str(src.get("node_path", ""))], src.get("role")
            if any(names_match(names, s, role) for s in selectors) and not any(names_match(names, s, role) for s in exclude):
                total += int(src.get("triangles", 0))
    return total


def _row(metric, part, limit, actual) -> dict:
    return {"metric": metric, "part": part, "limit": limit, "actual": actual, "ok": bool(actual <= limit)}


def format_table(rows: list[dict]) -> str:
    lines = [f"{'metric':<28} {'part':<14} {'limit':>12} {'actual':>12}  ok"]
    for r in rows:
        lines.append(f"{r['metric']:<28} {r['part'] or '-':<14} {_fmt(r['limit']):>12} {_fmt(r['actual']):>12}  {'ok' if r['ok'] else 'FAIL'}")
    return "\n".join(lines)


def _fmt(v) -> str:
    return f"{v:,}" if isinstance(v, int) else f"{v:g}"


def junit_xml(rows: list[dict], suite: str = "avatar-pipeline budget", file: str = "") -> str:
    """JUnit XML: one testcase per metric, a failure with actual vs limit where exceeded."""
    failures = sum(not r["ok"] for r in rows)
    out = [
        '<?xml version="1.0" encoding="UTF-8"?>',
        f'<testsuites tests="{len(rows)}" failures="{failures}">',
        f'  <testsuite name="{escape(suite)}" tests="{len(rows)}" failures="{failures}" errors="0" skipped="0">',
    ]
    for r in rows:
        cls = f"budget.{r['part'] or 'total'}"
        name = r["metric"]
        out.append(f'    <testcase classname="{escape(cls)}" name="{escape(name)}" file="{escape(file)}">')
        if not r["ok"]:
            msg = f"{r['metric']}{' of ' + r['part'] if r['part'] else ''}: actual {_fmt(r['actual'])} exceeds limit {_fmt(r['limit'])}"
            out.append(f'      <failure message="{escape(msg, {chr(34): "&quot;"})}">{escape(msg)}</failure>')
        out.append("    </testcase>")
    out.append("  </testsuite>")
    out.append("</testsuites>")
    return "\n".join(out) + "\n"
