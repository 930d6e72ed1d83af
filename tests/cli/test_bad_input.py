"""Every kind of bad input gets one located line and exit 2, and no output."""

import json
import struct

import pytest

from pipeline.cli import main
from pipeline.gltf import io as gltf_io
from pipeline.gltf.writer import to_document
from tests.builders import glb_bytes, glb_parts, skinned_strip


@pytest.fixture()
def good_glb(tmp_path):
    p = tmp_path / "good.glb"
    gltf_io.save(skinned_strip(), p)
    return p


def _inspect_fails(path, capsys, *needles):
    code = main(["inspect", str(path), "--json"])
    err = capsys.readouterr().err.strip()
    assert code == 2, err
    assert len(err.splitlines()) == 1, err
    assert "Traceback" not in err
    assert str(path) in err
    for n in needles:
        assert n in err, err
    return err


def _mutate(good_glb, tmp_path, fn, name="bad.glb"):
    doc, blob = glb_parts(good_glb.read_bytes())
    blob = fn(doc, blob) or blob
    p = tmp_path / name
    p.write_bytes(glb_bytes(doc, blob))
    return p


def test_truncated_glb(good_glb, tmp_path, capsys):
    p = tmp_path / "trunc.glb"
    p.write_bytes(good_glb.read_bytes()[:200])
    _inspect_fails(p, capsys, "truncated")


def test_wrong_magic(good_glb, tmp_path, capsys):
    p = tmp_path / "magic.glb"
    p.write_bytes(b"glTX" + good_glb.read_bytes()[4:])
    _inspect_fails(p, capsys, "magic")


def test_broken_json_chunk(good_glb, tmp_path, capsys):
    data = bytearray(good_glb.read_bytes())
    data[20:22] = b"{{"
    p = tmp_path / "json.glb"
    p.write_bytes(bytes(data))
    _inspect_fails(p, capsys, "JSON")


def test_accessor_past_buffer(good_glb, tmp_path, capsys):
    def f(doc, blob):
        doc["accessors"][0]["count"] = 10**6

    _inspect_fails(_mutate(good_glb, tmp_path, f), capsys, "accessors[0]")


def test_bufferview_past_buffer(good_glb, tmp_path, capsys):
    def f(doc, blob):
        doc["bufferViews"][0]["byteLength"] = 10**7

    _inspect_fails(_mutate(good_glb, tmp_path, f), capsys, "bufferViews[0]")


def test_indices_out_of_range(good_glb, tmp_path, capsys):
    def f(doc, blob):
        acc = doc["accessors"][doc["meshes"][0]["primitives"][0]["indices"]]
        view = doc["bufferViews"][acc["bufferView"]]
        b = bytearray(blob)
        struct.pack_into("<H", b, view["byteOffset"], 60000)
        return bytes(b)

    _inspect_fails(_mutate(good_glb, tmp_path, f), capsys, "indices", "out of range")


def test_nan_positions(good_glb, tmp_path, capsys):
    def f(doc, blob):
        acc = doc["accessors"][doc["meshes"][0]["primitives"][0]["attributes"]["POSITION"]]
        view = doc["bufferViews"][acc["bufferView"]]
        b = bytearray(blob)
        struct.pack_into("<f", b, view["byteOffset"] + 12, float("nan"))
        return bytes(b)

    _inspect_fails(_mutate(good_glb, tmp_path, f), capsys, "POSITION", "NaN")


def test_missing_external_file(good_glb, tmp_path, capsys):
    doc, blob = to_document(skinned_strip())
    doc["buffers"] = [{"byteLength": len(blob), "uri": "nothere.bin"}]
    p = tmp_path / "ext.gltf"
    p.write_text(json.dumps(doc))
    _inspect_fails(p, capsys, "nothere.bin", "not found")


def test_uri_escaping_folder(good_glb, tmp_path, capsys):
    sub = tmp_path / "sub"
    sub.mkdir()
    doc, blob = to_document(skinned_strip())
    (tmp_path / "secret.bin").write_bytes(blob)
    doc["buffers"] = [{"byteLength": len(blob), "uri": "../secret.bin"}]
    p = sub / "esc.gltf"
    p.write_text(json.dumps(doc))
    _inspect_fails(p, capsys, "outside", "refused")


def test_missing_file(tmp_path, capsys):
    _inspect_fails(tmp_path / "nope.glb", capsys, "not found")


def _run_fails(recipe_text, tmp_path, capsys, *needles, name="r.toml"):
    r = tmp_path / name
    r.write_text(recipe_text)
    code = main(["run", str(r), "--out", str(tmp_path / "out"), "--no-progress"])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2, err
    last = err[-1]
    assert last.startswith("error: ") and str(r) in last, err
    for n in needles:
        assert n in last, last
    assert not (tmp_path / "out" / "avatar.glb").exists()
    return last


def test_recipe_unknown_key_located(good_glb, tmp_path, capsys):
    last = _run_fails(f'input = "{good_glb}"\n[[steps]]\nop = "weld"\ntolerence = 0.1\n', tmp_path, capsys, "steps[0] (weld).tolerence", "did you mean 'tolerance'")
    assert "unknown key" in last


def test_recipe_bad_value_located(good_glb, tmp_path, capsys):
    _run_fails(f'input = "{good_glb}"\n[[steps]]\nop = "weld"\n[[steps]]\nop = "weld"\ntolerance = -1\n', tmp_path, capsys, "steps[1] (weld).tolerance")


def test_recipe_unknown_op(good_glb, tmp_path, capsys):
    _run_fails(f'input = "{good_glb}"\n[[steps]]\nop = "weldd"\n', tmp_path, capsys, "steps[0]", "unknown op 'weldd'", "did you mean 'weld'")


def test_recipe_missing_input(tmp_path, capsys):
    _run_fails('input = "missing.glb"\n', tmp_path, capsys, "input", "not found")


def test_recipe_toml_syntax(tmp_path, capsys):
    _run_fails('input = "x.glb\n', tmp_path, capsys, "TOML")


def test_recipe_output_escape(good_glb, tmp_path, capsys):
    _run_fails(f'input = "{good_glb}"\noutput = "../evil.glb"\n', tmp_path, capsys, "output", "inside the output folder")


def test_selector_matching_nothing(good_glb, tmp_path, capsys):
    _run_fails(f'input = "{good_glb}"\n[[steps]]\nop = "remove"\nselect = ["Strp"]\n', tmp_path, capsys, "steps[0] (remove).select", "closest names: Strip")


def test_refuses_to_overwrite_input(good_glb, capsys):
    r = good_glb.parent / "r.toml"
    r.write_text('input = "good.glb"\noutput = "good.glb"\nout_dir = "."\n')
    before = good_glb.read_bytes()
    assert main(["run", str(r), "--no-progress"]) == 2
    assert "overwrite" in capsys.readouterr().err
    assert good_glb.read_bytes() == before


def test_failing_step_leaves_no_output(tmp_path, capsys):
    from tests.builders import box_asset

    gltf_io.save(box_asset(n_boxes=2), tmp_path / "in.glb")
    r = tmp_path / "r.toml"
    r.write_text('input = "in.glb"\n[[steps]]\nop = "fit_budget"\nselect = ["Box0"]\ntriangles = 5\nviews = []\n')
    assert main(["run", str(r), "--out", str(tmp_path / "out"), "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert "steps[0] (fit_budget)" in err and "fit_budget:" in err
    assert not (tmp_path / "out").exists()


def test_head_region_budget_on_an_avatar_without_a_neck_fails_before_any_step(tmp_path, capsys):
    from tests.builders import box_asset

    gltf_io.save(box_asset(n_boxes=2), tmp_path / "in.glb")
    r = tmp_path / "r.toml"
    r.write_text('input = "in.glb"\n[[steps]]\nop = "remove"\nselect = ["Box0"]\n[budget.parts.head]\nregion = "head"\ntriangles_fraction = 0.3\n')
    assert main(["run", str(r), "--out", str(tmp_path / "out"), "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert "budget.parts.head.region" in err and "no neck joint" in err
    assert not (tmp_path / "out").exists()
