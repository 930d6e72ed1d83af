"""inspect / budget / run / schema through the CLI, and the basic ops."""

import json
import xml.etree.ElementTree as ET

import numpy as np
import pytest

from pipeline.budget.check import BudgetSpec, check
from pipeline.cli import main
from pipeline.errors import InputError
from pipeline.gltf import io as gltf_io
from pipeline.gltf.asset import Asset
from pipeline.gltf.select import select
from pipeline.ops import weld
from tests.builders import box_asset, skinned_strip


def test_inspect_json_shape_makehuman(makehuman_path, capsys):
    assert main(["inspect", str(makehuman_path), "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert set(doc) >= {"file", "meshes", "totals"}
    assert len(doc["meshes"]) == 10
    row = doc["meshes"][0]
    assert set(row) == {"name", "node_path", "triangles", "vertices", "material", "alpha_mode", "skinned", "morph_targets"}
    t = doc["totals"]
    assert t["triangles"] == 39668 and t["bones"] == 163 and t["draw_calls"] == 10
    assert {"triangles", "vertices", "draw_calls", "materials", "textures", "texture_bytes", "bones", "morph_targets"} <= set(t)
    # one 1024x1024 texture with mips: 1024*1024*4*4/3
    assert t["textures"] == 1 and t["texture_bytes"] == round(1024 * 1024 * 4 * 4 / 3)
    assert any(m["alpha_mode"] == "BLEND" for m in doc["meshes"])


def test_inspect_table(makehuman_path, capsys):
    assert main(["inspect", str(makehuman_path)]) == 0
    out = capsys.readouterr().out
    assert "Hair.ponytail01" in out and "39,668" in out


def test_budget_presets_makehuman(makehuman_path, tmp_path, capsys):
    assert main(["budget", str(makehuman_path), "--preset", "vrchat-pc-poor"]) == 0
    assert "triangles" in capsys.readouterr().out
    junit = tmp_path / "r.xml"
    assert main(["budget", str(makehuman_path), "--preset", "vrchat-pc-good", "--json", "--junit", str(junit)]) == 1
    res = json.loads(capsys.readouterr().out)
    failed = {r["metric"] for r in res["results"] if not r["ok"]}
    assert {"skinned_meshes", "material_slots"} <= failed
    root = ET.parse(junit).getroot()
    cases = root.findall(".//testcase")
    assert len(cases) == len(res["results"])
    fails = {c.get("name"): c.find("failure") for c in cases if c.find("failure") is not None}
    assert "skinned_meshes" in fails and "actual 10 exceeds limit 2" in fails["skinned_meshes"].get("message")
    assert root.get("failures") == str(len(fails))


def test_budget_unknown_preset(makehuman_path, capsys):
    assert main(["budget", str(makehuman_path), "--preset", "vrchat-pc-godo"]) == 2
    assert "did you mean vrchat-pc-good" in capsys.readouterr().err


def test_budget_parts_and_fraction():
    a = box_asset(n_boxes=3)  # 12 triangles each
    spec = BudgetSpec(triangles=30, parts={"first": {"select": ["Box0"], "triangles": 12, "triangles_fraction": 0.3}})
    rows = {(r["metric"], r["part"]): r for r in check(a, spec)}
    assert rows[("triangles", None)] == {"metric": "triangles", "part": None, "limit": 30, "actual": 36, "ok": False}
    assert rows[("triangles", "first")]["ok"] is True
    assert rows[("triangles_fraction", "first")]["actual"] == pytest.approx(1 / 3, abs=1e-3)
    assert rows[("triangles_fraction", "first")]["ok"] is False


def test_selection_forms():
    a = box_asset(n_boxes=3, material_name="skin")
    assert [s.name for s in select(a, ["Box1"])] == ["Box1"]
    assert [s.name for s in select(a, ["Box*"], ["Box2"])] == ["Box0", "Box1"]
    assert [s.name for s in select(a, ["re:^Box[02]$"])] == ["Box0", "Box2"]
    assert [s.name for s in select(a, ["material:skin1"])] == ["Box1"]
    assert select(a, ["Nope"], allow_empty=True) == []
    with pytest.raises(InputError, match="closest names"):
        select(a, ["Bx1"])
    with pytest.raises(InputError, match="invalid regular expression"):
        select(a, ["re:("])


def test_weld_merges_only_identical_vertices():
    a = skinned_strip()
    prim = a.meshes[0].primitives[0]
    n0, t0 = prim.vertex_count, prim.triangle_count
    tri = prim.triangles()
    # split every triangle into its own vertices (as per-face exporters do)
    flat = tri.reshape(-1)
    prim.attributes = {k: v[flat] for k, v in prim.attributes.items()}
    prim.targets = [{k: v[flat] for k, v in t.items()} for t in prim.targets]
    prim.indices = np.arange(len(flat), dtype=np.uint32)
    # make one copy of one vertex differ in UV: it must stay separate
    prim.attributes["TEXCOORD_0"][0] += 0.25
    before, after = weld.weld_primitive(prim, 1e-6, 1e-4)
    assert before == 3 * t0
    assert after == n0 + 1
    assert prim.triangle_count == t0


def test_run_recipe_remove_and_weld(tmp_path, capsys):
    src = tmp_path / "in.glb"
    a = box_asset(n_boxes=3)
    gltf_io.save(a, src)
    recipe = tmp_path / "r.toml"
    recipe.write_text(
        'input = "in.glb"\noutput = "out.glb"\nout_dir = "result"\n'
        '[[steps]]\nop = "remove"\nselect = ["Box1"]\n'
        '[[steps]]\nop = "weld"\n'
        '[budget]\ntriangles = 24\n[budget.parts.first]\nselect = ["Box0"]\ntriangles = 12\n'
    )
    assert main(["run", str(recipe), "--no-progress"]) == 0
    err = capsys.readouterr().err
    assert "input:" in err and "output:" in err and "report:" in err
    out = tmp_path / "result"
    rep = json.loads((out / "report.json").read_text())
    assert rep["input"]["triangles"] == 36 and rep["output"]["triangles"] == 24
    assert [s["op"] for s in rep["steps"]] == ["remove", "weld"]
    assert rep["steps"][0]["matched"] == ["Box1"]
    assert rep["steps"][0]["before"]["draw_calls"] == 3 and rep["steps"][0]["after"]["draw_calls"] == 2
    assert rep["passed"] is True and all(r["ok"] for r in rep["budget"])
    b = gltf_io.load(out / "out.glb")
    assert [s.name for s in b.submeshes()] == ["Box0", "Box2"]
    assert len(b.materials) == 2  # the removed box's material was pruned
    assert not (out / ".staging").exists()
    # same recipe twice gives the same bytes
    first = (out / "out.glb").read_bytes()
    assert main(["run", str(recipe), "--no-progress"]) == 0
    assert (out / "out.glb").read_bytes() == first


def test_run_budget_failure_exits_1(tmp_path):
    src = tmp_path / "in.glb"
    gltf_io.save(box_asset(n_boxes=2), src)
    recipe = tmp_path / "r.toml"
    recipe.write_text('input = "in.glb"\n[budget]\ntriangles = 10\n')
    assert main(["run", str(recipe), "--no-progress", "--out", str(tmp_path / "o")]) == 1
    rep = json.loads((tmp_path / "o" / "report.json").read_text())
    assert rep["passed"] is False and rep["budget"][0]["actual"] == 24


def test_schema_lists_ops(capsys):
    assert main(["schema"]) == 0
    schema = json.loads(capsys.readouterr().out)
    text = json.dumps(schema)
    assert '"weld"' in text and '"remove"' in text and "steps" in schema["properties"]


def test_remove_shared_mesh_instance_only():
    a = box_asset(n_boxes=1)
    from pipeline.gltf.asset import Node

    a.nodes.append(Node(name="Copy", mesh=0, translation=(5, 0, 0)))
    a.scenes[0]["nodes"].append(1)
    from pipeline.ops import remove

    targets = select(a, ["Copy"])
    assert len(targets) == 1
    remove.run(a, targets, remove.Options(op="remove"), None)
    assert [s.node_path for s in a.submeshes()] == ["Box"]
    assert isinstance(a, Asset)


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
