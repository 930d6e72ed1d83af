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
