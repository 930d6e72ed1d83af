"""``run`` with output encodings: an ``encode_textures`` step, ``[write] mesh`` and ``run --mesh``."""

import json

from pipeline.cli import main
from pipeline.gltf import io as gltf_io
from pipeline.gltf.asset import Material
from pipeline.texture.images import encode_png
from tests.builders import glb_parts, pattern, quad

RECIPE = 'input = "in.glb"\noutput = "out.glb"\n[[steps]]\nop = "encode_textures"\nquality = 40\n'


def _setup(tmp_path, recipe: str):
    gltf_io.save(quad(Material(name="m"), image=encode_png(pattern(32, 32, 0))), tmp_path / "in.glb")
    (tmp_path / "r.toml").write_text(recipe)
    return tmp_path / "r.toml"


def _doc(out):
    return glb_parts((out / "out.glb").read_bytes())[0]


def test_write_table_and_texture_step(tmp_path):
    recipe = _setup(tmp_path, RECIPE + '[write]\nmesh = "meshopt"\n')
    assert main(["run", str(recipe), "--no-progress", "--out", str(tmp_path / "o")]) == 0
    doc = _doc(tmp_path / "o")
    assert set(doc["extensionsRequired"]) == {"EXT_meshopt_compression", "KHR_mesh_quantization", "KHR_texture_basisu"}
    rep = json.loads((tmp_path / "o" / "report.json").read_text())
    assert rep["write"] == {"mesh": "meshopt", "position_bits": 14, "bytes": (tmp_path / "o" / "out.glb").stat().st_size}
    assert rep["steps"][0]["metrics"]["images"][0]["codec"] == "etc1s"


def test_run_mesh_flag_overrides_the_recipe(tmp_path):
    recipe = _setup(tmp_path, RECIPE + '[write]\nmesh = "meshopt"\n')
    assert main(["run", str(recipe), "--no-progress", "--out", str(tmp_path / "o"), "--mesh", "none"]) == 0
    assert _doc(tmp_path / "o")["extensionsRequired"] == ["KHR_texture_basisu"]
    assert main(["run", str(recipe), "--no-progress", "--out", str(tmp_path / "q"), "--mesh", "quantize"]) == 0
    assert "KHR_mesh_quantization" in _doc(tmp_path / "q")["extensionsRequired"]


def test_bad_write_option_is_located(tmp_path, capsys):
    recipe = _setup(tmp_path, RECIPE + '[write]\nmesh = "draco"\n')
    assert main(["run", str(recipe), "--no-progress", "--out", str(tmp_path / "o")]) == 2
    assert "write.mesh" in capsys.readouterr().err
    recipe.write_text(RECIPE + "[write]\nposition_bit = 12\n")
    assert main(["run", str(recipe), "--no-progress", "--out", str(tmp_path / "o")]) == 2
    assert "did you mean 'position_bits'" in capsys.readouterr().err
