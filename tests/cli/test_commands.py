"""inspect / budget / run / schema through the CLI."""

import json
import xml.etree.ElementTree as ET

from pipeline.cli import main
from pipeline.gltf import io as gltf_io
from tests.builders import box_asset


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


