"""Texel budgets: detail curves, budget-constrained layouts, seen parts first, own tiles for repeats."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from pipeline.gltf import io as gltf_io
from pipeline.gltf.asset import Asset, Material, TextureRef
from pipeline.gltf.stats import totals
from pipeline.ops import merge
from pipeline.ops.base import OpContext
from pipeline.texture import atlas as atl
from pipeline.texture import texel_budget as tb
from tests.builders import add_texture, grid, pattern, quantised


def _part(name, mat, mi, seen=(), uv_scale=1.0):
    pos, uv, tris = grid(4, 4)
    return atl.AtlasPart(name, mat, mi, tris.astype(np.int64), pos, {0: uv.astype(np.float64) * uv_scale}, seen)


def _planned(a: Asset, parts):
    return atl.plan_atlas(a, parts, atl.AtlasOptions())


def _scale(planned, layout, name):
    for ci, ch in enumerate(planned.plan.charts):
        if name in [planned.parts[pi].name for pi in ch.parts]:
            return layout.scales[ci]
    raise KeyError(name)


def test_detail_curve_is_zero_for_flat_and_grows_with_detail():
    flat = np.full((64, 64, 4), 0.5, np.float32)
    noise = np.random.default_rng(3).random((64, 64, 4)).astype(np.float32)
    assert np.allclose(tb.detail_curve(flat), 0.0)
    c = tb.detail_curve(noise)
    assert c[0] == 0.0 and c[1] > 0.2 and (np.diff(c) >= 0).all()
    smooth = np.dstack([np.tile(np.linspace(0, 1, 64, dtype=np.float32), (64, 1))] * 3 + [np.ones((64, 64), np.float32)])
    assert tb.detail_curve(smooth)[2] < 0.2 * c[2]  # a gradient loses far less than noise


def _two_parts(seen_a, seen_b, tex_b=None):
    a = Asset()
    ta = add_texture(a, quantised(pattern(256, 256, 1)))
    tb_ = add_texture(a, quantised(pattern(256, 256, 1)) if tex_b is None else tex_b)
    a.materials = [Material("a", base_color_texture=TextureRef(ta)), Material("b", base_color_texture=TextureRef(tb_))]
    return a, [_part("A", a.materials[0], 0, seen_a), _part("B", a.materials[1], 1, seen_b)]


def test_budget_is_kept_and_the_part_seen_more_keeps_more_density():
    a, parts = _two_parts(((200_000.0, 1.0),), ((200.0, 1.0),))
    p = _planned(a, parts)
    full = tb.fit(p, [c.cap if c.scalable else 1.0 for c in p.plan.charts])
    budget = 0.3 * tb.atlas_bytes(p, full.width, full.height)
    (lay,), used, within = tb.allocate([p], budget)
    assert within and used <= budget and tb.atlas_bytes(p, lay.width, lay.height) == used
    assert _scale(p, lay, "A") > _scale(p, lay, "B")


def test_flat_texture_gives_way_to_a_detailed_one_seen_as_much():
    flat = np.full((256, 256, 4), 0.4, np.float32)
    a, parts = _two_parts(((50_000.0, 1.0),), ((50_000.0, 1.0),), tex_b=flat)
    p = _planned(a, parts)
    full = tb.fit(p, [c.cap if c.scalable else 1.0 for c in p.plan.charts])
    (lay,), _, within = tb.allocate([p], 0.3 * tb.atlas_bytes(p, full.width, full.height))
    assert within and _scale(p, lay, "A") > _scale(p, lay, "B")


def test_unreachable_budget_is_reported_not_exceeded_silently():
    a, parts = _two_parts(((1000.0, 1.0),), ((1000.0, 1.0),))
    (lay,), used, within = tb.allocate([_planned(a, parts)], 1.0)
    assert not within and used > 1.0 and lay.width >= 16


def _repeating_quad(tiles: float) -> tuple[Asset, object]:
    from tests.builders import quad

    a = quad(Material("knit"), uv=np.array([[0, 0], [tiles, 0], [tiles, tiles], [0, tiles]], np.float32))
    a.materials[0].base_color_texture = TextureRef(add_texture(a, quantised(pattern(16, 16, 2))))
    a.meshes[0].primitives[0].material = 0
    return a, a.submeshes()[0]


def test_a_repeating_pattern_keeps_its_tile_when_baking_it_would_cost_more():
    a, sm = _repeating_quad(10.0)
    seen_close = ((50_000.0, 1.0),)
    d = tb.tile_or_bake(a, sm, seen_close, max_tiles=4.0)
    assert d["tiles"] == pytest.approx(100.0) and d["tile_texels"] == 256 and d["keep_tile"]
    far = tb.tile_or_bake(a, sm, ((100.0, 1.0),), max_tiles=4.0)
    assert not far["keep_tile"] and far["bake_texels"] == 100
    assert tb.tile_or_bake(a, sm, seen_close, max_tiles=1000.0) is None  # not a repeat by this measure
    a1, sm1 = _repeating_quad(1.0)
    assert tb.tile_or_bake(a1, sm1, seen_close, max_tiles=4.0) is None


def test_reference_avatar_merges_within_its_own_texture_memory(reference_path):
    """The default merge never grows texture memory; the knit stays a tile; a smaller budget is kept too."""
    src = gltf_io.load(reference_path)
    a = gltf_io.load(reference_path)
    ctx = OpContext(views=["face", "upper_body"])
    m = merge.run(a, a.submeshes(), merge.Options(op="merge"), ctx)
    assert totals(a)["texture_bytes"] <= totals(src)["texture_bytes"]
    assert m["texture_budget"]["within"] and m["warnings"] == []
    assert [s["part"] for s in m["skipped"]] == ["Sweater"] and "own tile" in m["skipped"][0]["reason"]
    b = gltf_io.load(reference_path)
    m2 = merge.run(b, b.submeshes(), merge.Options(op="merge", texture_budget=1.5), replace(ctx))
    assert totals(b)["texture_bytes"] <= 1.5 * 2**20 and m2["texture_budget"]["within"]
    assert m2["texture_budget"]["atlases_mb"] <= m2["texture_budget"]["budget_mb"] < 1.5  # the kept knit tile counts against it
