"""merge_bones: small leaf bones give their weight to their ancestor; nothing driven goes (issue 15 item 4)."""

import copy

import numpy as np
import pytest

from pipeline.anim.posespec import resolve_pose_spec
from pipeline.anim.skeleton import resolve_bone_map
from pipeline.gltf import io as gltf_io
from pipeline.ops import merge_bones, prune_bones
from pipeline.ops.base import OpContext
from pipeline.render.scene import posed_vertices
from tests.builders import skinned_strip


def _run(a, **kw):
    return merge_bones.run(a, [], merge_bones.Options(op="merge_bones", **kw), OpContext())


def _posed(a, pose):
    world, _ = resolve_pose_spec(a, pose)
    world = a.world_matrices() if world is None else world
    return np.concatenate([posed_vertices(a, sm, world, None)[0] for sm in a.submeshes()])


def _validates(a, path):
    gltf_io.save(a, path)
    gltf_io.load(path)  # JOINTS in range of the shorter list, weights summing to one (checked on load)
    from pipeline.gltf.validator import ValidatorUnavailable, validate

    try:
        assert validate(path)["numErrors"] == 0
    except ValidatorUnavailable:
        pass


def test_strip_child_folds_into_root_and_poses_the_same(tmp_path):
    src = skinned_strip()
    a = copy.deepcopy(src)
    assert _run(a)["merged"] == []  # 'child' carries about half the strip: far over 0.2 %
    m = _run(a, max_share=1.0)
    assert (m["joints_before"], m["joints_after"]) == (2, 1)
    assert m["merged"] == [{"bone": "child", "into": "root", "share": pytest.approx(0.5, abs=0.1), "bones": 1}]
    w0, w = (x.meshes[0].primitives[0].attributes["WEIGHTS_0"] for x in (src, a))
    assert not a.meshes[0].primitives[0].attributes["JOINTS_0"].any()  # every slot is root's (or empty)
    assert np.allclose(w.sum(axis=1), 1.0)
    assert ((w > 0).sum(axis=1) == 1).all() and ((w0 > 0).sum(axis=1) == 2).any()  # both joints' weight in one slot
    # the root's pose carries the child along: the merged vertices sit where they sat
    for pose in ("rest", "rotate:root:x:40", "rotate:root:z:-25"):
        assert np.abs(_posed(src, pose) - _posed(a, pose)).max() < 1e-6, pose
    # bending the child itself no longer moves anything: it really left the skin
    assert np.abs(_posed(a, "rotate:child:x:40") - _posed(a, "rest")).max() < 1e-9
    assert np.abs(_posed(src, "rotate:child:x:40") - _posed(src, "rest")).max() > 0.05
    _validates(a, tmp_path / "strip.glb")


def test_merge_refused_where_rest_is_not_bind():
    a = skinned_strip()
    a.nodes[2].translation = (0.0, 0.6, 0.0)  # node rest pose 0.1 m off the bind pose
    m = _run(a, max_share=1.0)
    assert m["merged"] == [] and m["joints_after"] == 2
    assert m["refused"][0]["bone"] == "child" and m["refused"][0]["rest_shift"] > 0.05


@pytest.fixture(scope="module")
def makehuman_pruned(makehuman_path):
    a = gltf_io.load(makehuman_path)
    prune_bones.run(a, [], prune_bones.Options(op="prune_bones"), OpContext())
    return a


def test_makehuman_merges_small_helpers_and_sign_poses_do_not_move(makehuman_pruned, tmp_path):
    src = makehuman_pruned
    a = copy.deepcopy(src)
    m = _run(a)
    assert (m["joints_before"], m["joints_after"]) == (113, 101)
    merged = {r["bone"] for r in m["merged"]}
    assert {"breast.L", "tongue05.R", "oris07.L", "risorius03.R"} <= merged
    kept = set(a.joint_names())
    assert {"orbicularis03.L", "orbicularis04.R", "jaw", "eye.L", "finger5-3.R"} <= kept  # eyelids, jaw, eyes, fingers
    for pose in ("rest", "THINK@0.5", "POINT", "AGAIN", "rotate:jaw:x:15", "rotate:orbicularis03.L:x:20"):
        assert np.abs(_posed(src, pose) - _posed(a, pose)).max() < 1e-6, pose
    _validates(a, tmp_path / "merged.glb")


def test_driven_and_humanoid_bones_are_never_merged(makehuman_pruned):
    a = copy.deepcopy(makehuman_pruned)
    names = a.joint_names()
    spring, animated = (a.skins[0].joints[names.index(n)] for n in ("levator05.L", "oculi01.R"))
    from pipeline.gltf.asset import Animation, AnimationChannel, AnimationSampler

    a.animations.append(Animation("squint", [AnimationChannel(0, animated, "rotation")], [AnimationSampler(np.array([0.0, 1.0], np.float32), np.zeros(8, np.float32))]))
    a.extensions["VRMC_springBone"] = {"specVersion": "1.0", "springs": [{"joints": [{"node": spring}]}]}
    roles = {a.nodes[i].name for i in resolve_bone_map(a)[1].values()} & set(names)
    m = _run(a, max_share=1.0, keep=["breast.*"])  # everything else that can go, goes
    assert m["joints_after"] < 90  # 81: far past the default 101
    kept = set(a.joint_names())
    assert roles <= kept  # fingers, eyes, jaw, arms, spine: what the runtime drives
    assert {"levator05.L", "oculi01.R", "breast.L", "breast.R"} <= kept
    assert "levator05.R" not in kept  # its mirror image had nothing keeping it


def test_reference_avatar_keeps_its_vrm_toes(reference_path):
    a = gltf_io.load(reference_path)
    m = _run(a, max_share=0.01)
    assert m["merged"] == [] and m["joints_after"] == 55  # toes are VRM humanoid bones
    for n in a.nodes:  # the same bones under other names are just small leaves
        n.name = {"leftToes": "toe.L", "rightToes": "toe.R"}.get(n.name, n.name)
    assert {(r["bone"], r["into"]) for r in _run(a, max_share=0.01)["merged"]} == {("toe.L", "leftFoot"), ("toe.R", "rightFoot")}
