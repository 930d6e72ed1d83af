"""A run that fails on bad input prints exactly one line on stderr: the ``error:`` line.

The summary lines of a run (``input:``, the steps, ``output:``, ``report:``) are printed only
once the run has finished; an error found after the input was loaded must not leave a
summary line before the error line.
"""

from __future__ import annotations

import pytest

from pipeline.cli import main
from pipeline.gltf import io as gltf_io
from tests.builders import box_asset

RECIPES = {
    # an op refusing its options (OpError) after the input was loaded and measured
    "step-fails": 'input = "in.glb"\n[[steps]]\nop = "fit_budget"\nselect = ["Box0"]\ntriangles = 5\nviews = []\n',
    # a selector matching nothing, found after the input was loaded
    "selector": 'input = "in.glb"\n[[steps]]\nop = "weld"\n[[steps]]\nop = "remove"\nselect = ["Bx0"]\n',
}


@pytest.mark.parametrize("case", sorted(RECIPES))
def test_error_after_loading_prints_only_the_error_line(case, tmp_path, capsys):
    gltf_io.save(box_asset(n_boxes=2), tmp_path / "in.glb")
    r = tmp_path / "r.toml"
    r.write_text(RECIPES[case])
    assert main(["run", str(r), "--out", str(tmp_path / "out"), "--no-progress"]) == 2
    cap = capsys.readouterr()
    err = cap.err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(f"error: {r}: steps["), err
    assert cap.out == ""
    assert not (tmp_path / "out").exists()


def test_successful_run_still_prints_its_summary(tmp_path, capsys):
    gltf_io.save(box_asset(n_boxes=2), tmp_path / "in.glb")
    r = tmp_path / "r.toml"
    r.write_text('input = "in.glb"\n[[steps]]\nop = "weld"\n')
    assert main(["run", str(r), "--out", str(tmp_path / "out"), "--no-progress", "--json"]) == 0
    cap = capsys.readouterr()
    lines = cap.err.strip().splitlines()
    assert lines[0].startswith("input:") and lines[-2].startswith("output:") and lines[-1].startswith("report:"), lines
    assert any(line.strip().startswith("weld") for line in lines), lines
    assert cap.out.lstrip().startswith("{")  # stdout is the report alone


@pytest.mark.parametrize(
    "tail, place",
    [
        ('[validation]\nviews = ["face"]\nposes = ["rest", "blink_L=1"]\n', "validation.poses[1]"),
        ('[validation]\nviews = ["face"]\nposes = ["NOSUCHSIGN@0.5"]\n', "validation.poses[0]"),
        ('[[steps]]\nop = "decimate"\nselect = ["role:teeth"]\nratio = 0.5\n', "steps[1] (decimate).select"),
        ('[budget.parts.teeth]\nselect = ["Teeth*"]\ntriangles = 500\n', "budget.parts.teeth.select"),
    ],
    ids=["missing-morph", "unknown-sign", "later-step-selector", "budget-part"],
)
def test_input_only_checks_fail_before_the_first_step(tail, place, tmp_path, capsys, monkeypatch):
    """A pose naming a morph the avatar lacks was reported after every step had run (a minute on real avatars)."""
    from pipeline.ops import weld

    def ran(*a, **k):
        raise AssertionError("a step ran before the input-only checks")

    monkeypatch.setattr(weld, "run", ran)
    gltf_io.save(box_asset(n_boxes=2), tmp_path / "in.glb")
    r = tmp_path / "r.toml"
    r.write_text(f'input = "in.glb"\n[[steps]]\nop = "weld"\n{tail}')
    assert main(["run", str(r), "--out", str(tmp_path / "out"), "--no-progress"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(f"error: {r}: {place}"), err
