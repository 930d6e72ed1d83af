"""The public Python API in ``pipeline/__init__.py``: load, save, inspect, check_budget, run_recipe."""

from __future__ import annotations

import doctest
import json
import subprocess
import sys
import tempfile
from pathlib import Path

import pytest

import pipeline
from pipeline.cli import main
from pipeline.errors import InputError
from tests.builders import box_asset, skinned_strip


def test_all_names_resolve_and_are_listed():
    assert set(pipeline.__all__) == {"Asset", "InputError", "load", "save", "inspect", "check_budget", "run_recipe"}
    for name in pipeline.__all__:
        assert callable(getattr(pipeline, name)), name
        assert name in dir(pipeline)
    from pipeline.gltf import io as gltf_io
    from pipeline.gltf.asset import Asset

    assert pipeline.load is gltf_io.load and pipeline.save is gltf_io.save and pipeline.Asset is Asset
    with pytest.raises(AttributeError, match="no attribute 'nope'"):
        pipeline.nope  # noqa: B018


def test_save_load_round_trip(tmp_path):
    path = tmp_path / "strip.glb"
    pipeline.save(skinned_strip(), path)
    b = pipeline.load(path)
    assert isinstance(b, pipeline.Asset)
    assert [m.name for m in b.meshes] == ["Strip"] and b.meshes[0].target_names == ["bulge"]
    assert b.meshes[0].primitives[0].triangle_count == 64
    assert [b.nodes[j].name for j in b.skins[0].joints] == ["root", "child"]


def test_inspect_box_asset_and_path(tmp_path, capsys):
    doc = pipeline.inspect(box_asset(n_boxes=2))
    t = doc["totals"]
    assert (t["triangles"], t["vertices"], t["draw_calls"], t["materials"], t["bones"], t["morph_targets"]) == (24, 16, 2, 2, 0, 0)
    assert [m["name"] for m in doc["meshes"]] == ["Box0", "Box1"]
    assert all(m["triangles"] == 12 and not m["skinned"] for m in doc["meshes"])
    assert doc["file"] == ""
    # a path gives the very document `inspect --json` prints
    path = tmp_path / "boxes.glb"
    pipeline.save(box_asset(n_boxes=2), path)
    assert main(["inspect", str(path), "--json"]) == 0
    assert pipeline.inspect(path) == json.loads(capsys.readouterr().out)
    assert pipeline.inspect(str(path))["file"] == str(path)
    s = pipeline.inspect(skinned_strip())["totals"]
    assert (s["bones"], s["morph_targets"]) == (2, 1)


def test_check_budget_preset_rows(tmp_path):
    rows = pipeline.check_budget(box_asset(n_boxes=3), preset="roblox-body")
    assert rows == [
        {"metric": "triangles", "part": None, "limit": 10742, "actual": 36, "ok": True},
        {"metric": "max_influences", "part": None, "limit": 4, "actual": 0, "ok": True},
    ]
    path = tmp_path / "boxes.glb"
    pipeline.save(box_asset(n_boxes=3), path)
    assert pipeline.check_budget(path, preset="roblox-body") == rows
    with pytest.raises(InputError, match="unknown preset 'vrchat-pc-goood'.*did you mean vrchat-pc-good"):
        pipeline.check_budget(path, preset="vrchat-pc-goood")
    with pytest.raises(TypeError, match="exactly one"):
        pipeline.check_budget(path)
    with pytest.raises(TypeError, match="exactly one"):
        pipeline.check_budget(path, preset="rpm", recipe=tmp_path / "r.toml")


def test_check_budget_recipe_too_low_triangle_limit(tmp_path):
    recipe = tmp_path / "r.toml"
    recipe.write_text('input = "in.glb"\n[budget]\ntriangles = 30\n[budget.parts.first]\nselect = ["Box0"]\ntriangles = 12\n')
    rows = pipeline.check_budget(box_asset(n_boxes=3), recipe=recipe)
    by = {(r["metric"], r["part"]): r for r in rows}
    assert by[("triangles", None)] == {"metric": "triangles", "part": None, "limit": 30, "actual": 36, "ok": False}
    assert by[("triangles", "first")]["actual"] == 12 and by[("triangles", "first")]["ok"] is True
    bare = tmp_path / "bare.toml"
    bare.write_text('input = "in.glb"\n')
    with pytest.raises(InputError, match="recipe has no \\[budget\\] section"):
        pipeline.check_budget(box_asset(), recipe=bare)


def test_run_recipe_remove_and_weld(tmp_path, capsys):
    pipeline.save(box_asset(n_boxes=3), tmp_path / "in.glb")
    recipe = tmp_path / "r.toml"
    recipe.write_text(
        'input = "in.glb"\noutput = "out.glb"\nout_dir = "result"\n'
        '[[steps]]\nop = "remove"\nselect = ["Box1"]\n'
        '[[steps]]\nop = "weld"\n'
        '[budget]\ntriangles = 20\n'
    )
    report = pipeline.run_recipe(recipe, quiet=True)
    assert capsys.readouterr().err == ""  # quiet
    out = tmp_path / "result"
    assert report == json.loads((out / "report.json").read_text())
    assert (report["input"]["triangles"], report["output"]["triangles"]) == (36, 24)
    assert [s["op"] for s in report["steps"]] == ["remove", "weld"] and report["steps"][0]["matched"] == ["Box1"]
    assert report["budget"] == [{"metric": "triangles", "part": None, "limit": 20, "actual": 24, "ok": False}]
    assert report["passed"] is False  # a failed gate is in the report, not an exception
    assert [s.name for s in pipeline.load(out / "out.glb").submeshes()] == ["Box0", "Box2"]
    # out_dir overrides the recipe's
    other = pipeline.run_recipe(recipe, tmp_path / "other", quiet=True)
    assert (tmp_path / "other" / "out.glb").read_bytes() == (out / "out.glb").read_bytes()
    assert other["output"] == report["output"]
    with pytest.raises(InputError, match="r2.toml"):
        bad = tmp_path / "r2.toml"
        bad.write_text('input = "missing.glb"\n')
        pipeline.run_recipe(bad, quiet=True)


def test_docstring_example(tmp_path, monkeypatch):
    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path))  # the example's mkdtemp() lands here
    result = doctest.testmod(pipeline, optionflags=doctest.ELLIPSIS)
    assert result.attempted >= 10 and result.failed == 0


def test_readme_example_is_the_docstring_example():
    readme = (Path(__file__).resolve().parents[1] / "README.md").read_text()
    block = readme.split("### Python API", 1)[1].split("```pycon\n", 1)[1].split("```", 1)[0]
    doc_examples = [(e.source, e.want) for e in doctest.DocTestParser().get_examples(pipeline.__doc__)]
    assert [(e.source, e.want) for e in doctest.DocTestParser().get_examples(block)] == doc_examples


def test_import_pipeline_is_cheap():
    code = "import pipeline, sys; print('pyrender' in sys.modules, 'pymeshlab' in sys.modules, 'numpy' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.split()
    assert out == ["False", "False", "False"]
