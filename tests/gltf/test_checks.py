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


def _bound(key: str, c: int, value: float):
    return lambda d, b: d["accessors"][0][key].__setitem__(c, value)


_MIN0 = np.float32(-0.1)  # POSITION min x of the strip, as stored
_BELOW = float(np.nextafter(_MIN0, np.float32(-1)))  # the next float32 down
BOUNDS = [
    # declared as a short decimal that rounds to the stored float32 (gltfpack prints 9 digits)
    (_bound("min", 0, -0.1), None),
    (_bound("min", 0, float(_MIN0) + 0.49 * (_BELOW - float(_MIN0))), None),
    (_bound("min", 0, float(_MIN0) + 0.51 * (_BELOW - float(_MIN0))), "ACCESSOR_MIN_MISMATCH"),
    (_bound("min", 0, _BELOW), "ACCESSOR_MIN_MISMATCH"),
    # halfway between two float32s rounds to the even one: -0.1f is odd, 1.0f even
    (_bound("min", 0, (float(_MIN0) + _BELOW) / 2), "ACCESSOR_MIN_MISMATCH"),
    (_bound("max", 1, 1 + 2**-24), None),
    (_bound("max", 1, float(np.nextafter(1 + 2**-24, 2))), "ACCESSOR_MAX_MISMATCH"),
    (_bound("min", 0, -1e39), "ACCESSOR_MIN_MISMATCH"),  # beyond float32: infinity
    # integer accessors (5: UNSIGNED_SHORT indices, 3: UNSIGNED_BYTE joints): integers that fit
    (lambda d, b: d["accessors"][5].update(min=[0.0]), None),
    (lambda d, b: d["accessors"][5].update(min=[0.5]), "ARRAY_TYPE_MISMATCH"),
    (lambda d, b: d["accessors"][5].update(min=[-1]), "INVALID_GL_VALUE"),
    (lambda d, b: d["accessors"][3].update(min=[0, 0, 0, 1e-7]), "ARRAY_TYPE_MISMATCH"),
    (lambda d, b: d["accessors"][5].update(min=[1]), "ACCESSOR_MIN_MISMATCH"),
]
BOUND_IDS = ["decimal", "under-half-ulp", "over-half-ulp", "one-ulp", "tie-to-odd", "tie-to-even", "over-tie", "overflow", "int-as-float", "int-fraction", "int-range", "int-tiny", "int-off"]


@pytest.mark.parametrize("edit, code", BOUNDS, ids=BOUND_IDS)
def test_float_bounds_compare_as_float32_and_integer_bounds_exactly(tmp_path, parts, edit, code):
    """Declared bounds are read as the validator reads them: float32-rounded, or integers of the type."""
    assert parts[0]["accessors"][0]["min"][0] == float(_MIN0) and parts[0]["accessors"][0]["max"][1] == 1.0
    if code is None:
        _load(tmp_path, parts, edit)
    else:
        assert _code(tmp_path, parts, edit) == code


def test_bounds_verdicts_are_the_validators(tmp_path, parts):
    """Each case above gets the same verdict and code from the Khronos validator (skips without it)."""
    from pipeline.gltf.validator import ValidatorUnavailable, ensure_validator, validate_many

    try:
        ensure_validator()
    except ValidatorUnavailable as e:
        pytest.skip(f"Khronos glTF validator unavailable: {e}")
    paths = []
    for k, (edit, _) in enumerate(BOUNDS):
        doc = copy.deepcopy(parts[0])
        edit(doc, None)
        paths.append(tmp_path / f"{BOUND_IDS[k]}.glb")
        paths[-1].write_bytes(glb_bytes(doc, parts[1]))
    # the validator adds ACCESSOR_ELEMENT_OUT_OF_*_BOUND beside a mismatch where data lie outside
    # the declared bound (int-off); the loader stops at the mismatch, the first issue
    found = [sorted({m["code"] for m in r["messages"] if m["severity"] == 0}) for r in validate_many(paths)]
    assert found == [[] if code is None else sorted({code, "ACCESSOR_ELEMENT_OUT_OF_MIN_BOUND"} if k == BOUND_IDS.index("int-off") else {code}) for k, (_, code) in enumerate(BOUNDS)]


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
