"""The validation pass on load: valid edge cases keep loading, broken ones name the validator's code."""

from __future__ import annotations

import copy
import json

import numpy as np
import pytest

from pipeline.errors import InputError
from pipeline.gltf import io as gltf_io
from tests.builders import glb_bytes, glb_parts, skinned_strip


@pytest.fixture(scope="module")
def parts():
    return glb_parts(gltf_io.to_glb_bytes(skinned_strip()))


def _load(tmp_path, parts, edit, name="x.glb"):
    doc, blob = copy.deepcopy(parts[0]), bytearray(parts[1])
    out = edit(doc, blob)
    p = tmp_path / name
    p.write_bytes(glb_bytes(doc, bytes(out if out is not None else blob)))
    return gltf_io.load(p)


def _code(tmp_path, parts, edit) -> str:
    with pytest.raises(InputError) as e:
        _load(tmp_path, parts, edit)
    return e.value.message.split(":")[0]


def test_extra_inverse_bind_matrices_load_with_a_warning(tmp_path, parts):
    """The spec allows more matrices than joints; the extra ones are reported, not silently lost."""

    def edit(doc, blob):
        doc["skins"][0]["joints"] = doc["skins"][0]["joints"][:1]
        for n in doc["nodes"]:
            n.pop("skin", None)  # JOINTS_0 name joint 1, which a one-joint skin lacks

    a = _load(tmp_path, parts, edit)
    assert len(a.skins[0].inverse_bind_matrices) == 1
    assert any("inverseBindMatrices" in w and "not carried" in w for w in a.warnings)


def test_malformed_target_names_kept_as_extras_with_a_warning(tmp_path, parts):
    def edit(doc, blob):
        doc["meshes"][0]["extras"] = {"targetNames": "smile"}

    a = _load(tmp_path, parts, edit)
    assert a.meshes[0].target_names is None and a.meshes[0].extras["targetNames"] == "smile"
    assert any("targetNames" in w for w in a.warnings)


def test_long_node_chain_loads_with_its_path(tmp_path, parts):
    """Graph walks are iterative: a 10,000-level chain is no recursion error and no quadratic walk."""

    def edit(doc, blob):
        n0 = len(doc["nodes"])
        doc["nodes"] += [{"children": [n0 + i + 1]} for i in range(9_999)] + [{"name": "leaf", "mesh": 0}]
        doc["scenes"][0]["nodes"].append(n0)

    a = _load(tmp_path, parts, edit)
    leaf = [s for s in a.submeshes() if s.node_path.endswith("leaf")]
    assert len(leaf) == 1 and leaf[0].node_path.count("/") == 9_999


@pytest.mark.parametrize(
    "edit, code",
    [
        (lambda d, b: d["nodes"].extend([{"children": [len(d["nodes"]) + 1]}, {"children": [len(d["nodes"])]}]), "NODE_LOOP"),
        (lambda d, b: d["scenes"][0]["nodes"].append(d["skins"][0]["joints"][1]), "SCENE_NON_ROOT_NODE"),
        (lambda d, b: d["accessors"][0].update(min=[-1, 0, 0]), "ACCESSOR_MIN_MISMATCH"),
        (lambda d, b: d["meshes"][0]["primitives"][0]["attributes"].update(NORMAL=0), "ACCESSOR_VECTOR3_NON_UNIT"),
        (lambda d, b: d["nodes"][0].update(rotation=[0, 0, 0, 2]), "VALUE_NOT_IN_RANGE"),
        (lambda d, b: d["nodes"][0].update(rotation=[0, 0, 0.5, 0.5]), "ROTATION_NON_UNIT"),
        (lambda d, b: d["nodes"][0].update(matrix=[1, 0, 0, 0, 1, 1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1]), "NODE_MATRIX_NON_TRS"),
        (lambda d, b: d["skins"][0].update(skeleton=d["skins"][0]["joints"][1]), "SKIN_SKELETON_INVALID"),
        (lambda d, b: d["meshes"][0]["primitives"][0]["attributes"].update(TEXCOORD_2=2), "MESH_PRIMITIVE_INDEXED_SEMANTIC_CONTINUITY"),
        (lambda d, b: d["meshes"][0]["primitives"][0]["attributes"].update(NORMAL=2), "MESH_PRIMITIVE_ATTRIBUTES_ACCESSOR_INVALID_FORMAT"),
        (lambda d, b: d.update(extensionsRequired=["KHR_texture_transform"]), "UNUSED_EXTENSION_REQUIRED"),
        (lambda d, b: d["bufferViews"][0].update(byteOffset=2), "ACCESSOR_TOTAL_OFFSET_ALIGNMENT"),
    ],
    ids=["loop", "scene-non-root", "min", "normal-unit", "rotation-range", "rotation-unit", "matrix-shear", "skeleton", "continuity", "format", "required-unused", "alignment"],
)
def test_broken_documents_name_the_validator_code(tmp_path, parts, edit, code):
    assert _code(tmp_path, parts, edit) == code


def test_weights_must_sum_to_one(tmp_path, parts):
    doc, blob = parts
    prim = doc["meshes"][0]["primitives"][0]
    view = doc["bufferViews"][doc["accessors"][prim["attributes"]["WEIGHTS_0"]]["bufferView"]]

    def edit(doc, blob):
        w = np.frombuffer(bytes(blob[view["byteOffset"] : view["byteOffset"] + view["byteLength"]]), np.float32).copy()
        w[:4] = [0.5, 0.4, 0.0, 0.0]
        blob[view["byteOffset"] : view["byteOffset"] + 16] = w[:4].tobytes()

    assert _code(tmp_path, parts, edit) == "ACCESSOR_WEIGHTS_NON_NORMALIZED"


def test_strict_json_refuses_nan_and_overflow(tmp_path):
    from pipeline.gltf.io import parse_json

    for text in (b'{"a": NaN}', b'{"a": -Infinity}', b'{"a": 1e999}'):
        with pytest.raises(InputError, match="INVALID_JSON"):
            parse_json(tmp_path / "x.gltf", text, "JSON")
    assert parse_json(tmp_path / "x.gltf", json.dumps({"a": 1.5e300}).encode(), "JSON") == {"a": 1.5e300}


def test_strip_too_short_to_draw_is_kept_not_emptied(tmp_path, parts):
    """A strip of one index draws nothing; converting it would write a count-0 accessor (invalid)."""

    def edit(doc, blob):
        prim = doc["meshes"][0]["primitives"][0]
        prim["mode"] = 5
        doc["accessors"][prim["indices"]]["count"] = 1

    a = _load(tmp_path, parts, edit)
    prim = a.meshes[0].primitives[0]
    assert prim.mode == 5 and len(prim.indices) == 1 and prim.triangle_count == 0
    doc, _ = glb_parts(gltf_io.to_glb_bytes(a))
    assert doc["meshes"][0]["primitives"][0]["mode"] == 5
    assert min(acc["count"] for acc in doc["accessors"]) >= 1
