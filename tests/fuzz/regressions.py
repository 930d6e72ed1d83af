"""Regression files of issue 13: one small file per class of bad input the fuzz found.

``python -m tests.fuzz.regressions`` (re)writes them under ``tests/data/fuzz/``; each is
built deterministically from a seed of :mod:`tests.fuzz.seeds` by one edit.  ``CASES``
maps file name -> (builder, the Khronos validator error code the file must draw, or
``None`` where the class is a resource limit rather than a spec violation).  Entries in
``BUILT_AT_TEST_TIME`` are too big to keep as files (a 10,000-node chain) and are built
into a temporary folder by the test.
"""

from __future__ import annotations

import copy
import struct
from collections.abc import Callable
from pathlib import Path

import numpy as np

from tests.fuzz.seeds import small_seeds
from tests.fuzz.strategies import dump_json, glb_from_json, raw

DATA = Path(__file__).resolve().parents[1] / "data" / "fuzz"


def _seed(name: str):
    return next(s for s in small_seeds() if s.name == name)


def _edit(seed: str, fn: Callable[[dict], None]) -> Callable[[], bytes]:
    """A builder: the seed's document edited by ``fn`` (BIN chunk unchanged), as a GLB."""

    def build() -> bytes:
        s = _seed(seed)
        doc = copy.deepcopy(s.doc)
        fn(doc)
        return glb_from_json(dump_json(doc), s.blob)

    return build


def _edit_gltf(seed: str, fn: Callable[[dict], None]) -> Callable[[], bytes]:
    """Like :func:`_edit` but a ``.gltf`` (JSON text, buffer as a data URI)."""
    from tests.fuzz.strategies import to_gltf_doc

    def build() -> bytes:
        s = _seed(seed)
        doc = to_gltf_doc(s.doc, s.blob)
        fn(doc)
        return dump_json(doc)

    return build


def _bin(seed: str, fn: Callable[[dict, bytearray], None]) -> Callable[[], bytes]:
    """A builder: the seed's BIN chunk edited in place by ``fn(doc, blob)`` (JSON unchanged)."""

    def build() -> bytes:
        s = _seed(seed)
        doc = copy.deepcopy(s.doc)
        blob = bytearray(s.blob)
        fn(doc, blob)
        return glb_from_json(dump_json(doc), bytes(blob))

    return build


def _acc(doc: dict, semantic: str, prim=(0, 0)) -> dict:
    p = doc["meshes"][prim[0]]["primitives"][prim[1]]
    return doc["accessors"][p["indices"] if semantic == "indices" else p["attributes"][semantic]]


def _element_offset(doc: dict, acc: dict, k: int) -> int:
    v = doc["bufferViews"][acc["bufferView"]]
    size = {5120: 1, 5121: 1, 5122: 2, 5123: 2, 5125: 4, 5126: 4}[acc["componentType"]]
    ncomp = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4, "MAT4": 16}[acc["type"]]
    return v.get("byteOffset", 0) + acc.get("byteOffset", 0) + k * v.get("byteStride", size * ncomp)


def _put_f32(doc, blob, acc, k, comp, value):
    struct.pack_into("<f", blob, _element_offset(doc, acc, k) + 4 * comp, value)


# ---------------------------------------------------------------- edits
def _set(path: str, value):
    """``fn(doc)`` setting a dotted path (``nodes.1.children``) to ``value``."""
    keys = [int(k) if k.lstrip("-").isdigit() else k for k in path.split(".")]

    def fn(doc):
        d = doc
        for k in keys[:-1]:
            d = d[k]
        d[keys[-1]] = value

    return fn


def _delete(path: str):
    keys = [int(k) if k.lstrip("-").isdigit() else k for k in path.split(".")]

    def fn(doc):
        d = doc
        for k in keys[:-1]:
            d = d[k]
        del d[keys[-1]]

    return fn


def _append(path: str, value):
    keys = [int(k) if k.lstrip("-").isdigit() else k for k in path.split(".")]

    def fn(doc):
        d = doc
        for k in keys:
            d = d.setdefault(k, []) if isinstance(d, dict) else d[k]
        d.append(value)

    return fn


def _accessor_field(semantic: str, key: str, value, seed_prim=(0, 0)):
    def fn(doc):
        if semantic == "inverseBindMatrices":
            acc = doc["accessors"][doc["skins"][0]["inverseBindMatrices"]]
        else:
            acc = _acc(doc, semantic, seed_prim)
        acc[key] = value
        if key == "componentType":
            acc.pop("min", None)
            acc.pop("max", None)

    return fn


def _view_of(semantic: str, key: str, value):
    def fn(doc):
        doc["bufferViews"][_acc(doc, semantic)["bufferView"]][key] = value

    return fn


def _count_no_view(doc):
    acc = _acc(doc, "POSITION")
    acc.pop("bufferView")
    acc.pop("byteOffset", None)
    acc["count"] = 10**12


def _ibm_count(doc):
    doc["accessors"][doc["skins"][0]["inverseBindMatrices"]]["count"] = 1


def _joints_beyond(doc, blob):
    acc = _acc(doc, "JOINTS_0")
    k = _acc(doc, "POSITION")["count"] - 1  # top vertex: all weight on joint slot 1
    struct.pack_into("<H", blob, _element_offset(doc, acc, k) + 2, 7)


def _nan_in(semantic: str, value: float, comp: int = 0):
    def fn(doc, blob):
        if semantic == "target POSITION":
            acc = doc["accessors"][doc["meshes"][0]["primitives"][0]["targets"][0]["POSITION"]]
        elif semantic == "inverseBindMatrices":
            acc = doc["accessors"][doc["skins"][0]["inverseBindMatrices"]]
        elif semantic == "animation output":
            acc = doc["accessors"][doc["animations"][0]["samplers"][0]["output"]]
        else:
            acc = _acc(doc, semantic)
        _put_f32(doc, blob, acc, 1, comp, value)

    return fn


def _png(fn: Callable[[bytearray, int, int], None]):
    def edit(doc, blob):
        v = doc["bufferViews"][doc["images"][0]["bufferView"]]
        fn(blob, v.get("byteOffset", 0), v["byteLength"])

    return edit


def _png_bad_ihdr(blob, off, n):
    blob[off + 16 : off + 24] = b"\xff" * 8  # width and height: 4294967295 x 4294967295, CRC wrong


def _png_bad_magic(blob, off, n):
    blob[off + 1 : off + 4] = b"XYZ"


def _png_truncated_view(doc):
    doc["bufferViews"][doc["images"][0]["bufferView"]]["byteLength"] = 20


def _offset_without_view(doc):
    acc = _acc(doc, "indices")  # the fuzz flipped "bufferView" to "bufferVieW": all-zero indices, still in range
    acc["byteOffset"] = 0
    acc["bufferVieW"] = acc.pop("bufferView")


def _anim_output_stride(doc):
    acc = doc["accessors"][doc["animations"][0]["samplers"][2]["output"]]
    doc["bufferViews"][acc["bufferView"]]["byteStride"] = 4


def _no_bounds(doc):
    acc = doc["accessors"][doc["meshes"][0]["primitives"][0]["targets"][0]["POSITION"]]
    del acc["min"], acc["max"]


def _deep_doc(depth: int) -> Callable[[], bytes]:
    def build() -> bytes:
        doc = {"asset": {"version": "2.0"}, "extras": raw("[" * depth + "]" * depth)}
        return glb_from_json(dump_json(doc), b"")

    return build


def _deep_gltf(depth: int) -> Callable[[], bytes]:
    def build() -> bytes:
        return dump_json({"asset": {"version": "2.0"}, "scenes": [{"nodes": [], "extras": raw('{"a":' * depth + "1" + "}" * depth)}]})

    return build


def node_chain(n: int = 10_000) -> bytes:
    """A valid GLB whose node tree is one chain ``n`` deep with the mesh at the bottom."""
    s = _seed("strips_fans")
    doc = copy.deepcopy(s.doc)
    mesh_node = doc["nodes"][0]
    doc["nodes"] = [{"name": f"n{i}", "children": [i + 1]} for i in range(n)] + [mesh_node]
    doc["scenes"] = [{"nodes": [0]}]
    return glb_from_json(dump_json(doc), s.blob)


# ---------------------------------------------------------------- recipes
def _recipe(text: str) -> Callable[[], bytes]:
    return lambda: text.encode("utf-8")


RECIPE_OK = """version = 1
input = "in.glb"
[[steps]]
op = "decimate"
select = ["Strip"]
ratio = 0.5
[budget]
preset = "vrchat-pc-good"
"""

# name -> (builder, Khronos error code the file must draw, or None where Khronos gives no
# error: resource limits, and what a loader must refuse but the validator cannot judge)
CASES: dict[str, tuple[Callable[[], bytes], str | None]] = {
    # graph
    "node_loop_self.glb": (_edit("skinned_morph", _append("nodes.2.children", 2)), "NODE_LOOP"),
    "node_loop_ancestor.glb": (_edit("skinned_morph", _append("nodes.2.children", 0)), "NODE_LOOP"),
    "node_two_parents.glb": (_edit("skinned_morph", _append("nodes.3.children", 2)), "NODE_PARENT_OVERRIDE"),
    "scene_index_out_of_range.glb": (_edit("skinned_morph", _set("scene", 5)), "UNRESOLVED_REFERENCE"),
    "scene_index_negative.glb": (_edit("skinned_morph", _set("scene", -1)), "INVALID_INDEX"),
    "scene_node_out_of_range.glb": (_edit("skinned_morph", _set("scenes.0.nodes", [0, 4])), "UNRESOLVED_REFERENCE"),
    "scene_node_negative.glb": (_edit("skinned_morph", _set("scenes.0.nodes", [-1])), "INVALID_INDEX"),
    # accessors and buffer views
    "bytestride_negative.glb": (_edit("skinned_morph", _view_of("POSITION", "byteStride", -4)), "VALUE_NOT_IN_RANGE"),
    "bytestride_zero.glb": (_edit("skinned_morph", _view_of("POSITION", "byteStride", 0)), "VALUE_NOT_IN_RANGE"),
    "bytestride_one.glb": (_edit("skinned_morph", _view_of("POSITION", "byteStride", 1)), "VALUE_NOT_IN_RANGE"),
    "bytestride_too_small.glb": (_edit("skinned_morph", _view_of("POSITION", "byteStride", 8)), "ACCESSOR_SMALL_BYTESTRIDE"),
    "bytestride_huge.glb": (_edit("skinned_morph", _view_of("POSITION", "byteStride", 2**31)), "VALUE_NOT_IN_RANGE"),
    "count_1e12_no_bufferview.glb": (_edit("skinned_morph", _count_no_view), "MESH_PRIMITIVE_UNEQUAL_ACCESSOR_COUNT"),
    "count_negative.glb": (_edit("skinned_morph", _accessor_field("POSITION", "count", -1)), "VALUE_NOT_IN_RANGE"),
    "accessor_offset_negative.glb": (_edit("skinned_morph", _accessor_field("POSITION", "byteOffset", -4)), "VALUE_NOT_IN_RANGE"),
    "bufferview_offset_negative.glb": (_edit("skinned_morph", _view_of("POSITION", "byteOffset", -16)), "VALUE_NOT_IN_RANGE"),
    "bufferview_length_negative.glb": (_edit("skinned_morph", _view_of("POSITION", "byteLength", -1)), "VALUE_NOT_IN_RANGE"),
    "buffer_length_negative.glb": (_edit("skinned_morph", _set("buffers.0.byteLength", -1)), "VALUE_NOT_IN_RANGE"),
    "position_component_uint.glb": (_edit("skinned_morph", _accessor_field("POSITION", "componentType", 5125)), "MESH_PRIMITIVE_ATTRIBUTES_ACCESSOR_INVALID_FORMAT"),
    "position_type_vec2.glb": (_edit("skinned_morph", _accessor_field("POSITION", "type", "VEC2")), "MESH_PRIMITIVE_ATTRIBUTES_ACCESSOR_INVALID_FORMAT"),
    "indices_float.glb": (_edit("skinned_morph", _accessor_field("indices", "componentType", 5126)), "MESH_PRIMITIVE_INDICES_ACCESSOR_INVALID_FORMAT"),
    "ibm_u16.glb": (_edit("skinned_morph", _accessor_field("inverseBindMatrices", "componentType", 5123)), "SKIN_IBM_INVALID_FORMAT"),
    # skins
    "node_skin_out_of_range.glb": (_edit("skinned_morph", _set("nodes.3.skin", 1)), "UNRESOLVED_REFERENCE"),
    "node_skin_negative.glb": (_edit("skinned_morph", _set("nodes.3.skin", -1)), "INVALID_INDEX"),
    "joints_beyond_joint_list.glb": (_bin("skinned_morph", _joints_beyond), "ACCESSOR_JOINTS_INDEX_OOB"),
    "skin_joints_empty.glb": (_edit("skinned_morph", _set("skins.0.joints", [])), "EMPTY_ENTITY"),
    "skin_skeleton_out_of_range.glb": (_edit("skinned_morph", _set("skins.0.skeleton", 9)), "UNRESOLVED_REFERENCE"),
    "skin_joints_duplicate.glb": (_edit("skinned_morph", _set("skins.0.joints", [1, 1])), "DUPLICATE_ELEMENTS"),
    "ibm_count_mismatch.glb": (_edit("skinned_morph", _ibm_count), "INVALID_IBM_ACCESSOR_COUNT"),
    # meshes
    "mesh_zero_primitives.glb": (_edit("strips_fans", _set("meshes.0.primitives", [])), "EMPTY_ENTITY"),
    "mesh_no_primitives.glb": (_edit("strips_fans", _delete("meshes.0.primitives")), "UNDEFINED_PROPERTY"),
    "primitive_mode_7.glb": (_edit("strips_fans", _set("meshes.0.primitives.0.mode", 7)), "VALUE_NOT_IN_RANGE"),
    "primitive_mode_negative.glb": (_edit("strips_fans", _set("meshes.0.primitives.0.mode", -1)), "VALUE_NOT_IN_RANGE"),
    # values
    "nan_position.glb": (_bin("skinned_morph", _nan_in("POSITION", float("nan"))), "ACCESSOR_INVALID_FLOAT"),
    "inf_normal.glb": (_bin("skinned_morph", _nan_in("NORMAL", float("inf"), 2)), "ACCESSOR_INVALID_FLOAT"),
    "nan_morph_delta.glb": (_bin("skinned_morph", _nan_in("target POSITION", float("nan"), 2)), "ACCESSOR_INVALID_FLOAT"),
    "nan_bind_matrix.glb": (_bin("skinned_morph", _nan_in("inverseBindMatrices", float("nan"), 12)), "ACCESSOR_INVALID_FLOAT"),
    "nan_animation_output.glb": (_bin("animated", _nan_in("animation output", float("nan"))), "ACCESSOR_INVALID_FLOAT"),
    "node_translation_1e999.glb": (_edit("skinned_morph", _set("nodes.2.translation", [0, raw("1e999"), 0])), "VALUE_NOT_IN_RANGE"),
    "node_rotation_nan_token.gltf": (_edit_gltf("skinned_morph", _set("nodes.2.rotation", [0, 0, 0, raw("NaN")])), "INVALID_JSON"),
    "nan_token.gltf": (_edit_gltf("strips_fans", _set("materials.0.pbrMetallicRoughness", {"metallicFactor": raw("NaN")})), "INVALID_JSON"),
    "infinity_token.glb": (_edit("strips_fans", _set("materials.0.pbrMetallicRoughness", {"roughnessFactor": raw("Infinity")})), "INVALID_JSON"),
    # extensions
    "extension_required_unknown.glb": (_edit("strips_fans", lambda d: d.update(extensionsUsed=["EXT_fuzz_unknown"], extensionsRequired=["EXT_fuzz_unknown"])), None),
    "extension_object_undeclared.glb": (_edit("strips_fans", _set("extensions", {"KHR_unknown_future": {"x": 1}})), "UNDECLARED_EXTENSION"),
    "extension_object_misplaced.glb": (_edit("quantised", _set("extensions", {"KHR_mesh_quantization": {"x": 1}})), "UNEXPECTED_EXTENSION_OBJECT"),
    # types of properties the tool reads (found by the fuzz)
    "node_name_not_string.glb": (_edit("quantised", _set("nodes.0.name", 72)), "TYPE_MISMATCH"),
    "mesh_name_not_string.glb": (_edit("strips_fans", _set("meshes.0.name", -2.059271016445098e16)), "TYPE_MISMATCH"),
    "scene_nodes_empty.glb": (_edit("tube_3_joints", _set("scenes.0.nodes", [])), "EMPTY_ENTITY"),
    "accessor_offset_without_bufferview.glb": (_edit("strips_fans", _offset_without_view), "UNSATISFIED_DEPENDENCY"),
    "node_skin_without_mesh.glb": (_edit("skinned_morph", _delete("nodes.3.mesh")), "UNSATISFIED_DEPENDENCY"),
    "morph_position_without_bounds.glb": (_edit("skinned_morph", _no_bounds), "MESH_PRIMITIVE_POSITION_ACCESSOR_WITHOUT_BOUNDS"),
    "extension_quantization_not_required.glb": (_edit("strips_fans", _set("extensionsUsed", ["KHR_mesh_quantization"])), "NON_REQUIRED_EXTENSION"),
    "animation_output_bytestride.glb": (_edit("animated", _anim_output_stride), "ANIMATION_SAMPLER_ACCESSOR_WITH_BYTESTRIDE"),
    "node_matrix_shear.glb": (_edit("strips_fans", _set("nodes.0.matrix", [1, 0, 0, 0, 0.5, 1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1])), "NODE_MATRIX_NON_TRS"),
    "bufferview_target_override.glb": (_edit("skinned_morph", _set("bufferViews.3.target", 34963)), "BUFFER_VIEW_TARGET_OVERRIDE"),
    "asset_version_pattern.glb": (_edit("skinned_morph", _set("asset.version", "2.i")), "PATTERN_MISMATCH"),
    "morph_target_empty.glb": (_edit("skinned_morph", _set("meshes.0.primitives.0.targets.0", {})), "EMPTY_ENTITY"),
    "attribute_unaligned.glb": (_edit("quantised", _set("accessors.3.componentType", 5120)), "MESH_PRIMITIVE_ACCESSOR_UNALIGNED"),
    "node_matrix_huge.glb": (_edit("strips_fans", _set("nodes.0.matrix", [1e308, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1])), "NODE_MATRIX_NON_TRS"),
    # images
    # (Khronos only warns on these two: it reads PNG headers, not their CRCs or pixels; the tool must decode)
    "png_corrupt_header.glb": (_bin("textured_png", _png(_png_bad_ihdr)), None),
    "png_bad_magic.glb": (_bin("textured_png", _png(_png_bad_magic)), None),
    "png_truncated.glb": (_edit("textured_png", _png_truncated_view), "IMAGE_UNEXPECTED_EOS"),
    # JSON depth
    "json_deep_nesting.glb": (_deep_doc(5000), None),
    "json_deep_nesting.gltf": (_deep_gltf(1500), None),
    # recipes
    "recipe_deep_nesting.toml": (_recipe(RECIPE_OK.replace('select = ["Strip"]', "select = " + "[" * 1200 + "]" * 1200)), None),
    "recipe_bad_type.toml": (_recipe(RECIPE_OK.replace("ratio = 0.5", 'ratio = "half"')), None),
    "recipe_ratio_nan.toml": (_recipe(RECIPE_OK.replace("ratio = 0.5", "ratio = nan")), None),
    "recipe_unknown_op.toml": (_recipe(RECIPE_OK.replace('op = "decimate"', 'op = "decimat"')), None),
    "recipe_truncated.toml": (_recipe(RECIPE_OK[: RECIPE_OK.index("[budget]") + 4]), None),
    "recipe_not_utf8.toml": (lambda: RECIPE_OK.encode().replace(b"Strip", b"Str\xffip"), None),
}

# too big to keep as files (a 10,000-level chain is ~200 KB of JSON): built by the test
BUILT_AT_TEST_TIME: dict[str, tuple[Callable[[], bytes], str | None]] = {
    "node_chain_10000.glb": (node_chain, None),
}


def write_all(folder: Path = DATA) -> list[Path]:
    folder.mkdir(parents=True, exist_ok=True)
    out = []
    for name, (build, _) in CASES.items():
        p = folder / name
        p.write_bytes(build())
        out.append(p)
    return out


if __name__ == "__main__":
    np.seterr(all="ignore")
    for p in write_all():
        print(f"{p.relative_to(DATA.parents[2])}  {p.stat().st_size} bytes")
