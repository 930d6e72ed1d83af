"""fit_budget: allocation maths and landing a real avatar on a budget."""

import numpy as np
import pytest

from pipeline.gltf import io as gltf_io
from pipeline.gltf.select import select
from pipeline.gltf.stats import totals
from pipeline.ops import fit_budget
from pipeline.ops.base import OpContext, OpError


def test_allocate_hits_available_and_respects_bounds():
    n = np.array([1000, 2000, 4000.0])
    s = np.array([1.0, 0.5, 0.1])
    r = fit_budget.allocate(n, s, 3000, 0.05)
    assert (n * r).sum() == pytest.approx(3000, rel=1e-6)
    assert np.all(r <= 1) and np.all(r >= 0.05)
    # more salient parts keep a larger fraction
    assert r[0] >= r[1] >= r[2]


def test_allocate_floor_and_noop():
    n = np.array([100, 100.0])
    assert np.all(fit_budget.allocate(n, np.ones(2), 500, 0.1) == 1)
    assert np.all(fit_budget.allocate(n, np.ones(2), 5, 0.1) == 0.1)


def test_options_need_exactly_one_budget():
    with pytest.raises(ValueError):
        fit_budget.Options(op="fit_budget")
    with pytest.raises(ValueError):
        fit_budget.Options(op="fit_budget", triangles=10, preset="rpm")


def test_makehuman_lands_on_budget(makehuman_path):
    a = gltf_io.load(makehuman_path)
    targets = select(a, ["*"], ["Eyes*"])
    opts = fit_budget.Options(op="fit_budget", triangles=20000, importance={"Body": 2.0, "Hair*": 1.0, "Teeth*": 0.3, "Shoes*": 0.3}, views=["face", "full"], coverage_size=128)
    m = fit_budget.run(a, targets, opts, OpContext())
    after = totals(a)["triangles"]
    assert after <= 20000
    assert after >= 0.9 * 20000, "should use the budget, not undershoot wildly"
    assert m["triangles_after"] == after and m["within_budget"]
    rows = {r["name"]: r for r in m["allocation"]}
    assert "Eyes.high-poly" not in rows  # excluded parts are fixed
    # teeth are nearly invisible and unimportant: reduced harder than the body
    assert rows["Teeth.teeth_base"]["ratio"] < rows["Body"]["ratio"]
    assert rows["Body"]["coverage_px"] > rows["Teeth.teeth_base"]["coverage_px"]
    for r in rows.values():
        assert r["triangles_after"] <= r["triangles_before"]
    # skinning survives: every decimated primitive still has joints and weights summing to 1
    for sm in a.submeshes():
        w = a.primitive(sm).attributes["WEIGHTS_0"]
        np.testing.assert_allclose(w.sum(axis=1), 1.0, atol=1e-4)


def test_fixed_parts_over_budget_is_an_error(makehuman_path):
    a = gltf_io.load(makehuman_path)
    opts = fit_budget.Options(op="fit_budget", triangles=5000, views=[])
    with pytest.raises(OpError, match="outside the selection"):
        fit_budget.run(a, select(a, ["Eyes.cornea"]), opts, OpContext())
