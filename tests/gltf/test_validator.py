"""Outputs pass the Khronos glTF validator with no errors (skips without Node)."""


from pipeline.gltf import io as gltf_io
from pipeline.gltf.validator import validate
from tests.builders import skinned_strip


def _errors(report):
    return [m for m in report["messages"] if m["severity"] == 0]


def test_skinned_morph_asset_is_valid(validator_ready, tmp_path):
    p = tmp_path / "strip.glb"
    gltf_io.save(skinned_strip(), p)
    rep = validate(p)
    assert rep["numErrors"] == 0, _errors(rep)


def test_makehuman_resave_is_valid(validator_ready, makehuman_path, tmp_path):
    p = tmp_path / "mh.glb"
    gltf_io.save(gltf_io.load(makehuman_path), p)
    rep = validate(p)
    assert rep["numErrors"] == 0, _errors(rep)


def test_validator_catches_errors(validator_ready, tmp_path):
    """The check can fail: a broken index accessor is an error for the validator."""
    import json
    import struct

    p = tmp_path / "strip.glb"
    gltf_io.save(skinned_strip(), p)
    data = p.read_bytes()
    jlen = struct.unpack("<I", data[12:16])[0]
    doc = json.loads(data[20 : 20 + jlen])
    doc["accessors"][doc["meshes"][0]["primitives"][0]["indices"]]["componentType"] = 5126  # float indices: invalid
    j = json.dumps(doc).encode()
    j += b" " * (-len(j) % 4)
    rest = data[20 + jlen :]
    body = struct.pack("<I4s", len(j), b"JSON") + j + rest
    bad = tmp_path / "bad.glb"
    bad.write_bytes(struct.pack("<4sII", b"glTF", 2, 12 + len(body)) + body)
    assert validate(bad)["numErrors"] > 0


def test_batch_validator_matches_single_runs(validator_ready, tmp_path):
    """One Node process for many files gives the same reports, in order, and survives bad files."""
    from pipeline.gltf.validator import BatchValidator, validate_many

    good = tmp_path / "strip.glb"
    gltf_io.save(skinned_strip(), good)
    junk = tmp_path / "junk.glb"
    junk.write_bytes(b"glTF\x02\x00")
    reports = validate_many([good, junk, tmp_path / "missing.glb", good])
    assert [r["numErrors"] for r in (reports[0], reports[1], reports[3])] == [0, validate(junk)["numErrors"], 0]
    assert reports[1]["numErrors"] > 0
    assert "error" in reports[2]
    with BatchValidator(timeout=30) as v:
        assert v.validate(good)["messages"] == validate(good)["messages"]
