"""The main job end to end: recipes/realtime.toml on the reference avatar (issue 9).

One run (about a minute here) checks the numbers the README promises and that the
output is valid glTF for the Khronos validator.
"""

import json
from pathlib import Path

import pytest

from pipeline.gltf import io as gltf_io
from pipeline.gltf.stats import totals
from pipeline.recipe.runner import run_recipe

REPO = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def main_job(reference_path, tmp_path_factory):
    out = tmp_path_factory.mktemp("main_job")
    code, report, out_dir = run_recipe(REPO / "recipes" / "realtime.toml", out, quiet=True, progress=False)
    return code, report, out_dir


def test_exit_0_with_every_budget_and_validation_passing(main_job):
    code, report, out_dir = main_job
    failed = [r for r in report["budget"] if not r["ok"]] + [r for r in report["validation"] if not r["passed"]]
    assert code == 0 and report["passed"], failed
    assert (out_dir / "report.json").is_file() and (out_dir / "report.html").is_file()
    assert json.loads((out_dir / "report.json").read_text())["passed"] is True
    views = {(r["view"], r["pose"]) for r in report["validation"]}
    assert {v for v, _ in views} == {"face", "upper_body", "profile_left"}
    assert len({p for _, p in views}) >= 4  # rest plus sign poses


def test_paper_numbers(main_job):
    _, report, out_dir = main_job
    rows = {(r["metric"], r["part"]): r["actual"] for r in report["budget"]}
    assert rows[("triangles_fraction", "head_region")] <= 0.30
    assert rows[("triangles", "eyelashes")] <= 700
    assert rows[("triangles", "teeth")] <= 500
    out = gltf_io.load(out_dir / "reference_realtime.glb")
    t = totals(out)
    assert t["draw_calls"] <= 3
    assert t["triangles"] == report["output"]["triangles"] < report["input"]["triangles"] / 2
    assert t["bones"] == report["input"]["bones"]
    assert t["morph_targets"] == 5  # blink_L, blink_R, brow_raise, brow_furrow, squint survive


def test_output_passes_khronos_validator(main_job):
    from pipeline.gltf.validator import ValidatorUnavailable, validate

    _, _, out_dir = main_job
    try:
        rep = validate(out_dir / "reference_realtime.glb")
    except ValidatorUnavailable as e:
        pytest.skip(f"Khronos glTF validator unavailable: {e}")
    errors = [m for m in rep["messages"] if m["severity"] == 0]
    assert rep["numErrors"] == 0, errors[:5]


@pytest.fixture(scope="module")
def makehuman_job(makehuman_path, tmp_path_factory):
    """The default recipe, selectors untouched, on the MakeHuman export (validation left out
    for time: the full run, validation included, is measured in the issue notes)."""
    out = tmp_path_factory.mktemp("makehuman_default")
    text = (REPO / "recipes" / "realtime.toml").read_text()
    text = text[: text.index("[validation]")]
    lines = [f"input = {json.dumps(str(makehuman_path))}" if ln.startswith("input =") else ln for ln in text.splitlines()]
    recipe = out / "realtime_on_makehuman.toml"
    recipe.write_text("\n".join(lines) + "\n")
    return run_recipe(recipe, out / "out", quiet=True, progress=False)


def test_default_recipe_runs_on_makehuman_by_roles(makehuman_job):
    code, report, _ = makehuman_job
    matched = {s["name"]: s["matched"] for s in report["steps"]}
    assert matched["eyelash cards"] == ["Eyelashes.eyelashes01"]
    assert matched["teeth cards"] == ["Teeth.teeth_base"]
    assert matched["tongue"] == ["Tongue.tongue01"]
    assert matched["hair (guarded)"] == ["Hair.ponytail01"]
    assert matched["head: hidden surface"] == []  # MakeHuman's head is part of its Body
    assert any("steps[4] (decimate_hidden)" in w for w in report["warnings"])
    lashes = next(s for s in report["steps"] if s["name"] == "eyelash cards")["metrics"]["submeshes"][0]
    assert lashes["kept"].startswith("kept:")  # already cards: re-carding would only lose their look
    failed = [r for r in report["budget"] if not r["ok"]]
    assert code == 1 and [(r["metric"], r["actual"]) for r in failed] == [("bones", 163)]  # VRChat PC Good allows 150
    rows = {(r["metric"], r["part"]): r["actual"] for r in report["budget"]}
    assert rows[("triangles", "teeth")] <= 500 and rows[("draw_calls", None)] <= 3
