"""Budget checks on built assets: totals, parts, fractions, parts inside merged primitives."""

import pytest

from pipeline.budget.check import BudgetSpec, check
from pipeline.errors import InputError
from tests.builders import box_asset


def test_budget_parts_and_fraction():
    a = box_asset(n_boxes=3)  # 12 triangles each
    spec = BudgetSpec(triangles=30, parts={"first": {"select": ["Box0"], "triangles": 12, "triangles_fraction": 0.3}})
    rows = {(r["metric"], r["part"]): r for r in check(a, spec)}
    assert rows[("triangles", None)] == {"metric": "triangles", "part": None, "limit": 30, "actual": 36, "ok": False}
    assert rows[("triangles", "first")]["ok"] is True
    assert rows[("triangles_fraction", "first")]["actual"] == pytest.approx(1 / 3, abs=1e-3)
    assert rows[("triangles_fraction", "first")]["ok"] is False

def test_part_budget_counts_sources_inside_merged_primitives():
    a = box_asset(n_boxes=2)
    prim = a.meshes[0].primitives[0]
    prim.extras["merged_from"] = [{"name": "Head", "node_path": "Armature/Head", "first_triangle": 0, "triangles": 8}, {"name": "Hand.L", "node_path": "Hand.L", "first_triangle": 8, "triangles": 4}]
    spec = BudgetSpec(parts={"head": {"select": ["Head"], "triangles": 10, "triangles_fraction": 0.25}})
    rows = {r["metric"]: r for r in check(a, spec)}
    assert rows["triangles"]["actual"] == 8 and rows["triangles"]["ok"]
    assert rows["triangles_fraction"]["actual"] == pytest.approx(8 / 24, abs=1e-3) and not rows["triangles_fraction"]["ok"]
    with pytest.raises(InputError, match="matches no sub-mesh"):
        check(a, BudgetSpec(parts={"x": {"select": ["Nothing"], "triangles": 1}}))


def test_vrchat_presets_count_texture_memory_as_vrchat_does():
    """DXT1 for RGB (4 bits per texel), DXT5 for RGBA and BC5 for normal maps (8), ASTC 6x6 on
    Quest (128 bits per 36 texels), each with its mip chain, in decimal MB."""
    import io

    import numpy as np
    from PIL import Image as PILImage

    from pipeline.gltf.asset import Image, Texture, TextureRef
    from pipeline.gltf.stats import totals
    from tests.builders import add_texture

    a = box_asset(n_boxes=3)
    rgba = np.full((256, 256, 4), 0.5, np.float32)
    a.materials[0].base_color_texture = TextureRef(add_texture(a, rgba))  # RGBA PNG
    buf = io.BytesIO()
    PILImage.new("RGB", (256, 256), (128, 128, 255)).save(buf, format="PNG")
    for _ in range(2):  # one colour, one normal map
        a.images.append(Image(buf.getvalue()))
        a.textures.append(Texture(source=len(a.images) - 1))
    a.materials[1].base_color_texture = TextureRef(len(a.textures) - 2)  # RGB colour
    a.materials[2].normal_texture = TextureRef(len(a.textures) - 1)  # RGB normal map
    texels = 256 * 256 * 4 / 3
    t = totals(a)
    assert t["vrchat_pc_texture_mb"] == round(texels * (8 + 4 + 8) / 8 / 1e6, 3)
    assert t["vrchat_mobile_texture_mb"] == round(texels * 3 * (128 / 36) / 8 / 1e6, 3)
    assert t["texture_mb"] == round(3 * texels * 4 / 2**20, 3)  # uncompressed, as before
    rows = {r["metric"]: r for r in check(a, BudgetSpec(preset="vrchat-mobile-good"))}
    assert "vrchat_mobile_texture_mb" in rows and "texture_mb" not in rows
    assert rows["vrchat_mobile_texture_mb"]["limit"] == 18


def test_head_region_by_skeleton_counts_what_sits_above_the_neck(reference_path):
    """Eyes and hair count whatever their names; hands and legs do not."""
    from pipeline.gltf import io as gltf_io
    from pipeline.gltf.roles import head_region_mask

    a = gltf_io.load(reference_path)
    by_name = {sm.name: head_region_mask(a, sm) for sm in a.submeshes()}
    assert by_name["Eyes"].all() and by_name["Hair"].all() and by_name["Teeth"].all()
    assert not by_name["Hand.L"].any() and not by_name["Hand.R"].any()
    assert 0 < by_name["Body"].mean() < 0.5  # the neck of the body mesh, not its legs
    (row,) = check(a, BudgetSpec(parts={"head": {"region": "head", "triangles_fraction": 0.9}}))
    total = sum(a.primitive(sm).triangle_count for sm in a.submeshes())
    assert row["actual"] == round(sum(int(m.sum()) for m in by_name.values()) / total, 4) and row["ok"]


def test_head_region_needs_a_neck_and_takes_triangle_limits_only():
    with pytest.raises(InputError, match="no neck joint"):
        check(box_asset(), BudgetSpec(parts={"head": {"region": "head", "triangles": 10}}))
    assert check(box_asset(), BudgetSpec(parts={"head": {"region": "head", "triangles": 10, "allow_empty": True}}))[0]["actual"] == 0
    with pytest.raises(ValueError, match="either"):
        BudgetSpec(parts={"head": {"region": "head", "select": ["*"], "triangles": 10}})
    with pytest.raises(ValueError, match="triangle limits only"):
        BudgetSpec(parts={"head": {"region": "head", "bones": 10}})
