"""prune_bones: unweighted joints leave the skin; nothing moves, nothing needed goes (issue 15 item 4)."""

import copy

import numpy as np
import pytest

from pipeline.anim.posespec import resolve_pose_spec
from pipeline.gltf import io as gltf_io
from pipeline.mesh.bones import joint_weights
from pipeline.ops import prune_bones
from pipeline.ops.base import OpContext
from pipeline.render.scene import posed_vertices


def _run(a, **kw):
    return prune_bones.run(a, [], prune_bones.Options(op="prune_bones", **kw), OpContext())


@pytest.fixture(scope="module")
def makehuman(makehuman_path):
    return gltf_io.load(makehuman_path)


def test_makehuman_drops_its_unweighted_joints_and_poses_the_same(makehuman, tmp_path):
    a = copy.deepcopy(makehuman)
    m = _run(a)
    assert (m["joints_before"], m["joints_after"]) == (163, 113)  # under VRChat PC Good's 150
    assert "toe1-1.L" in m["removed"] and "root" not in m["removed"]  # root is the humanoid hips
    assert (joint_weights(a, 0) > 0).sum() == 112
    for pose in ("rest", "THINK@0.5", "rotate:jaw:x:15"):
        w0, _ = resolve_pose_spec(makehuman, pose)
        w1, _ = resolve_pose_spec(a, pose)
        w0 = makehuman.world_matrices() if w0 is None else w0
        w1 = a.world_matrices() if w1 is None else w1
        for s0, s1 in zip(makehuman.submeshes(), a.submeshes()):
            assert np.abs(posed_vertices(makehuman, s0, w0, None)[0] - posed_vertices(a, s1, w1, None)[0]).max() < 1e-6, (pose, s0.name)
    path = tmp_path / "pruned.glb"
    gltf_io.save(a, path)
    b = gltf_io.load(path)  # every JOINTS index is in range of the shorter joint list (checked on load)
    assert len(b.skins[0].joints) == 113
    from pipeline.gltf.validator import ValidatorUnavailable, validate

    try:
        assert validate(path)["numErrors"] == 0
    except ValidatorUnavailable:
        pass


def test_needed_joints_stay(makehuman):
    a = copy.deepcopy(makehuman)
    names = a.joint_names()
    toe = a.skins[0].joints[names.index("toe2-1.L")]
    from pipeline.gltf.asset import Animation, AnimationChannel, AnimationSampler

    a.animations.append(Animation("wiggle", [AnimationChannel(0, toe, "rotation")], [AnimationSampler(np.array([0.0, 1.0], np.float32), np.zeros(8, np.float32))]))
    spring, constrained = (a.skins[0].joints[names.index(n)] for n in ("toe3-1.L", "toe4-1.L"))
    a.extensions["VRMC_springBone"] = {"specVersion": "1.0", "springs": [{"joints": [{"node": spring}]}]}
    a.nodes[constrained].extensions["VRMC_node_constraint"] = {"constraint": {"rotation": {"source": spring}}}
    m = _run(a, keep=["special0*"])
    assert "toe2-1.L" not in m["removed"]  # animated
    assert "toe3-1.L" not in m["removed"] and "toe4-1.L" not in m["removed"]  # VRM spring bone, constraint
    assert not any(n.startswith("special0") for n in m["removed"])  # kept by the recipe
    assert "toe1-1.L" in m["removed"]


def test_reference_avatar_has_nothing_to_prune(reference_path):
    a = gltf_io.load(reference_path)
    m = _run(a)
    assert m["removed"] == [] and m["joints_after"] == m["joints_before"] == 55
