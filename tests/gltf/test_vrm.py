"""VRM 0.x and 1.0 kept through the ops (issue 14 item 3).

The avatars are the project's reference avatar dressed as VRM in code (no public VRM
avatar with a licence that allows committing it was at hand): a humanoid map over its
VRM-named joints, expressions bound to the blink morphs of three meshes, a colour bind on
the sweater, spring bones, a node constraint and first-person annotations.  A recipe
then turns the lashes into cards, decimates the tongue and merges the draw calls, and the
output must still be a VRM whose every index means what it meant.
"""

import copy

import numpy as np
import pytest
from scipy.spatial import cKDTree

from pipeline.anim.expressions import vrm_expression
from pipeline.anim.skeleton import ROLES, resolve_bone_map
from pipeline.gltf import io
from pipeline.recipe.runner import run_recipe
from pipeline.render.scene import posed_vertices

BLINK_MESHES = ("Head", "Eyelashes", "Eyebrows")
RECIPE = """
input = "in.glb"
output = "out.glb"
[[steps]]
op = "cards"
kind = "eyelashes"
select = ["role:eyelashes"]
[[steps]]
op = "decimate"
select = ["role:tongue"]
ratio = 0.3
[[steps]]
op = "merge"
"""


def _ids(a):
    nodes = {n.name: i for i, n in enumerate(a.nodes)}
    meshes = {a.meshes[n.mesh].name: (i, n.mesh) for i, n in enumerate(a.nodes) if n.mesh is not None}
    return nodes, meshes


def vrm1_avatar(path):
    a = io.load(path)
    nodes, meshes = _ids(a)
    names = a.meshes[meshes["Head"][1]].target_names

    def binds(*targets):
        return [{"node": meshes[m][0], "index": names.index(t), "weight": 1.0} for m in BLINK_MESHES for t in targets]

    a.extensions["VRMC_vrm"] = {
        "specVersion": "1.0",
        "meta": {"name": "reference", "authors": ["avatar-pipeline tests"], "licenseUrl": "https://vrm.dev/licenses/1.0/"},
        "humanoid": {"humanBones": {r: {"node": nodes[r]} for r in ROLES if r in nodes}},
        "firstPerson": {"meshAnnotations": [{"node": i, "type": "both" if m == "Hair" else "auto"} for m, (i, _) in meshes.items()]},
        "lookAt": {"type": "bone", "offsetFromHeadBone": [0.0, 0.06, 0.0]},
        "expressions": {
            "preset": {
                "blink": {"morphTargetBinds": binds("blink_L", "blink_R")},
                "blinkLeft": {"morphTargetBinds": binds("blink_L")},
                "happy": {"materialColorBinds": [{"material": [m.name for m in a.materials].index("sweater"), "type": "color", "targetValue": [1, 0, 0, 1]}]},
            },
            "custom": {"browRaise": {"morphTargetBinds": binds("brow_raise")}},
        },
    }
    a.extensions["VRMC_springBone"] = {
        "specVersion": "1.0",
        "colliders": [{"node": nodes["head"], "shape": {"sphere": {"offset": [0, 0, 0], "radius": 0.1}}}],
        "colliderGroups": [{"colliders": [0]}],
        "springs": [{"name": "neck", "joints": [{"node": nodes["neck"]}, {"node": nodes["head"]}], "colliderGroups": [0], "center": nodes["hips"]}],
    }
    a.nodes[nodes["leftEye"]].extensions["VRMC_node_constraint"] = {"specVersion": "1.0", "constraint": {"rotation": {"source": nodes["rightEye"], "weight": 0.5}}}
    a.extensions_used += ["VRMC_vrm", "VRMC_springBone", "VRMC_node_constraint"]
    return a


def vrm0_avatar(path):
    a = io.load(path)
    nodes, meshes = _ids(a)
    head_mesh = meshes["Head"][1]
    names = a.meshes[head_mesh].target_names
    blink = [{"mesh": meshes[m][1], "index": names.index(t), "weight": 100} for m in BLINK_MESHES for t in ("blink_L", "blink_R")]
    a.extensions["VRM"] = {
        "exporterVersion": "avatar-pipeline-tests",
        "specVersion": "0.0",
        "meta": {"title": "reference", "author": "avatar-pipeline tests", "licenseName": "CC0"},
        "humanoid": {"humanBones": [{"bone": r, "node": nodes[r], "useDefaultValues": True} for r in ROLES if r in nodes and "Twist" not in r]},
        "firstPerson": {"firstPersonBone": nodes["head"], "meshAnnotations": [{"mesh": m, "firstPersonFlag": "Auto"} for _, m in meshes.values()]},
        "blendShapeMaster": {
            "blendShapeGroups": [
                {"name": "Blink", "presetName": "blink", "binds": blink, "materialValues": []},
                {"name": "Joy", "presetName": "joy", "binds": [], "materialValues": [{"materialName": "sweater", "propertyName": "_Color", "targetValue": [1, 0, 0, 1]}]},
            ]
        },
        "secondaryAnimation": {
            "boneGroups": [{"comment": "neck", "bones": [nodes["neck"]], "center": nodes["hips"], "colliderGroups": [0]}],
            "colliderGroups": [{"node": nodes["head"], "colliders": [{"offset": {"x": 0, "y": 0, "z": 0}, "radius": 0.1}]}],
        },
        "materialProperties": [
            {"name": m.name, "shader": "VRM/MToon", "renderQueue": 2000, "floatProperties": {}, "vectorProperties": {},
             "textureProperties": {"_MainTex": m.base_color_texture.index} if m.base_color_texture else {}, "keywordMap": {}, "tagMap": {}}
            for m in a.materials
        ],
    }
    a.extensions_used.append("VRM")
    return a


def _run(asset, tmp_path):
    io.save(asset, tmp_path / "in.glb")
    (tmp_path / "r.toml").write_text(RECIPE)
    code, report, out_dir = run_recipe(tmp_path / "r.toml", tmp_path / "out", quiet=True, progress=False)
    assert code == 0
    return io.load(tmp_path / "in.glb"), io.load(out_dir / "out.glb"), report


def _moved(asset, morphs, parts):
    """Rest positions and displacements of the vertices an expression moves, over ``parts``."""
    world = asset.world_matrices()
    rest, disp = [], []
    for sm in asset.submeshes():
        if parts is not None and sm.name not in parts:
            continue
        p0, _ = posed_vertices(asset, sm, world, None)
        p1, _ = posed_vertices(asset, sm, world, morphs)
        moved = np.linalg.norm(p1 - p0, axis=1) > 1e-6
        rest.append(p0[moved])
        disp.append((p1 - p0)[moved])
    return np.concatenate(rest), np.concatenate(disp)


def _same_motion(src, out, name):
    """Every vertex the expression moved on the parts kept as they were still moves the same way."""
    r0, d0 = _moved(src, vrm_expression(src, name), {"Head", "Eyebrows"})
    r1, d1 = _moved(out, vrm_expression(out, name), None)
    assert len(r0) > 100
    dist, idx = cKDTree(r1).query(r0)
    assert dist.max() < 1e-5, f"{name}: {int((dist > 1e-5).sum())} moved vertices lost"
    assert np.abs(d1[idx] - d0).max() < 1e-5


def _node_names(a, idx):
    return [a.nodes[i].name for i in idx]


def test_vrm1_kept_through_cards_decimate_and_merge(reference_path, tmp_path):
    src, out, report = _run(vrm1_avatar(reference_path), tmp_path)
    v0, v1 = src.extensions["VRMC_vrm"], out.extensions["VRMC_vrm"]
    assert {"VRMC_vrm", "VRMC_springBone", "VRMC_node_constraint"} <= set(out.extensions_used)
    bones0, bones1 = v0["humanoid"]["humanBones"], v1["humanoid"]["humanBones"]
    assert bones1.keys() == bones0.keys()
    assert all(out.nodes[bones1[b]["node"]].name == src.nodes[bones0[b]["node"]].name for b in bones0)
    assert resolve_bone_map(out)[0] == "vrm-extension"
    for name in ("blink", "blinkLeft", "browRaise"):
        _same_motion(src, out, name)
    assert len(out.meshes) < len(src.meshes)  # merged for real
    # the colour bind kept its own material: merge left the sweater alone, and said so
    bind = v1["expressions"]["preset"]["happy"]["materialColorBinds"][0]
    assert out.materials[bind["material"]].name == "sweater"
    merge = next(s for s in report["steps"] if s["op"] == "merge")["metrics"]
    assert any(s["part"] == "Sweater" and "happy" in s["reason"] for s in merge["skipped"])
    # every annotation names a node that draws; spring joints, centre and constraint follow their nodes
    assert all(out.nodes[a["node"]].mesh is not None for a in v1["firstPerson"]["meshAnnotations"])
    spring = out.extensions["VRMC_springBone"]["springs"][0]
    assert _node_names(out, [j["node"] for j in spring["joints"]] + [spring["center"]]) == ["neck", "head", "hips"]
    assert out.nodes[out.extensions["VRMC_springBone"]["colliders"][0]["node"]].name == "head"
    eye = next(n for n in out.nodes if n.name == "leftEye")
    assert out.nodes[eye.extensions["VRMC_node_constraint"]["constraint"]["rotation"]["source"]].name == "rightEye"


def test_vrm0_kept_through_cards_decimate_and_merge(reference_path, tmp_path):
    src, out, report = _run(vrm0_avatar(reference_path), tmp_path)
    v0, v1 = src.extensions["VRM"], out.extensions["VRM"]
    assert "VRM" in out.extensions_used
    assert [(b["bone"], out.nodes[b["node"]].name) for b in v1["humanoid"]["humanBones"]] == [(b["bone"], src.nodes[b["node"]].name) for b in v0["humanoid"]["humanBones"]]
    _same_motion(src, out, "blink")
    assert all(0 <= a["mesh"] < len(out.meshes) for a in v1["firstPerson"]["meshAnnotations"])
    assert len(v1["firstPerson"]["meshAnnotations"]) == len(out.meshes)
    # one material property per output material, in order (UniVRM and three-vrm read them by index)
    props = v1["materialProperties"]
    assert [p["name"] for p in props] == [m.name for m in out.materials]
    kept = {p["name"]: p for p in props}
    assert kept["sweater"]["shader"] == "VRM/MToon"
    assert kept["sweater"]["textureProperties"]["_MainTex"] == out.materials[[m.name for m in out.materials].index("sweater")].base_color_texture.index
    assert any("materialProperties" in w for w in report["warnings"])  # the MToon look of atlased parts is not kept silently
    groups = v1["secondaryAnimation"]
    assert _node_names(out, groups["boneGroups"][0]["bones"] + [groups["boneGroups"][0]["center"], groups["colliderGroups"][0]["node"]]) == ["neck", "hips", "head"]


@pytest.mark.parametrize("make", [vrm1_avatar, vrm0_avatar], ids=["vrm1", "vrm0"])
def test_round_trip_keeps_the_extension_json(make, reference_path, tmp_path):
    a = make(reference_path)
    io.save(a, tmp_path / "a.vrm.glb")
    b = io.load(tmp_path / "a.vrm.glb")
    for key in ("VRMC_vrm", "VRMC_springBone", "VRM"):
        assert b.extensions.get(key) == copy.deepcopy(a.extensions.get(key))


def test_vrm_output_validates(reference_path, tmp_path):
    from pipeline.gltf.validator import ValidatorUnavailable, validate

    _run(vrm1_avatar(reference_path), tmp_path)
    try:
        rep = validate(tmp_path / "out" / "out.glb")
    except ValidatorUnavailable as e:
        pytest.skip(f"Khronos glTF validator unavailable: {e}")
    assert rep["numErrors"] == 0, [m for m in rep["messages"] if m["severity"] == 0][:5]
