"""prune_morphs: targets nothing can weight go, everything that addresses the rest follows (issue 15 item 4)."""

import copy

import numpy as np
import pytest

from pipeline.anim.expressions import vrm_expression
from pipeline.gltf import io as gltf_io
from pipeline.gltf.asset import Animation, AnimationChannel, AnimationSampler
from pipeline.gltf.references import keep_references
from pipeline.ops import prune_morphs
from pipeline.ops.base import OpContext
from pipeline.render.scene import posed_vertices
from tests.gltf.test_vrm import BLINK_MESHES, vrm0_avatar, vrm1_avatar

NAMES = ["blink_L", "blink_R", "brow_raise", "brow_furrow", "squint"]


def _run(a, **kw):
    warnings: list[str] = []
    with keep_references(a, warnings):  # as the runner does: VRM indices follow the op
        m = prune_morphs.run(a, [], prune_morphs.Options(op="prune_morphs", **kw), OpContext())
    assert warnings == []
    return m


def _posed(a, morphs):
    world = a.world_matrices()
    return np.concatenate([posed_vertices(a, sm, world, morphs)[0] for sm in a.submeshes()])


def _validates(a, path):
    gltf_io.save(a, path)
    gltf_io.load(path)
    from pipeline.gltf.validator import ValidatorUnavailable, validate

    try:
        assert validate(path)["numErrors"] == 0
    except ValidatorUnavailable:
        pass


def _rename_first(a):
    """``blink_L`` -> ``spare``, which nothing names: an unreferenced target *before* the others."""
    for m in a.meshes:
        if m.target_names:
            m.target_names = ["spare"] + m.target_names[1:]


def test_reference_avatar_loses_only_what_nothing_weights(reference_path, tmp_path):
    src = gltf_io.load(reference_path)
    a = copy.deepcopy(src)
    m = _run(a, poses=["rest", "expr:blink=1", "THINK@0.5"])
    assert (m["morphs_before"], m["morphs_after"]) == (15, 12)
    assert m["removed"] == {k: ["squint"] for k in BLINK_MESHES}
    assert m["meshes"]["Head"] == {"before": 5, "after": 4} and len(m["warnings"]) == 3  # never silent
    head = next(x for x in a.meshes if x.name == "Head")
    assert head.target_names == NAMES[:4] and all(len(p.targets) == 4 for p in head.primitives) and len(head.weights or [0] * 4) == 4
    for morphs in (None, {"blink_L": 1.0, "blink_R": 1.0}, {"brow_furrow": 0.7, "brow_raise": 0.3}):
        assert np.abs(_posed(src, morphs) - _posed(a, morphs)).max() < 1e-6
    _validates(a, tmp_path / "pruned.glb")


def test_keep_list_and_animations_keep_targets(reference_path, tmp_path):
    a = gltf_io.load(reference_path)
    assert _run(copy.deepcopy(a), keep=["squi*"])["morphs_after"] == 15
    _rename_first(a)
    head_node = next(i for i, n in enumerate(a.nodes) if n.mesh is not None and a.meshes[n.mesh].name == "Head")
    keys = np.zeros((2, 5), np.float32)
    keys[1, 4] = 1.0  # the animation moves squint only; its zero column for 'spare' does not count
    a.animations.append(Animation("squint", [AnimationChannel(0, head_node, "weights")], [AnimationSampler(np.array([0.0, 1.0], np.float32), keys.reshape(-1))]))
    m = _run(a)
    assert m["removed"] == {"Head": ["spare"], "Eyelashes": ["spare", "squint"], "Eyebrows": ["spare", "squint"]}  # only the head is animated
    assert m["kept"]["Head:squint"] == "animated"
    assert a.animations[0].samplers[0].output.reshape(2, 4)[1].tolist() == [0, 0, 0, 1]  # its column followed squint
    _validates(a, tmp_path / "animated.glb")


def _moves(a, name):
    """Vertex displacements an expression makes, by the VRM's own binds."""
    morphs = vrm_expression(a, name)
    assert morphs
    return _posed(a, morphs) - _posed(a, None)


@pytest.mark.parametrize("make", [vrm1_avatar, vrm0_avatar], ids=["vrm1", "vrm0"])
def test_vrm_binds_survive_with_remapped_indices(make, reference_path, tmp_path):
    a = make(reference_path)
    _rename_first(a)  # 'spare' (index 0) is unreferenced: every later index moves down by one
    if "VRMC_vrm" in a.extensions:
        ex = a.extensions["VRMC_vrm"]["expressions"]
        del ex["preset"]["blinkLeft"]
        for e in ex["preset"].values():
            if "morphTargetBinds" in e:
                e["morphTargetBinds"] = [b for b in e["morphTargetBinds"] if b["index"] != 0]
        ex["custom"]["squint"] = {"morphTargetBinds": [{**b, "index": 4} for b in ex["custom"]["browRaise"]["morphTargetBinds"]]}
        exprs = ("blink", "browRaise", "squint")
    else:
        group = a.extensions["VRM"]["blendShapeMaster"]["blendShapeGroups"][0]
        group["binds"] = [{**b, "index": 4} for b in group["binds"] if b["index"] == 1]  # blink -> squint alone
        exprs = ("blink",)
    src = copy.deepcopy(a)
    m = _run(a)
    assert m["removed"] == {k: ["spare"] for k in BLINK_MESHES}
    assert m["morphs_after"] == 12 and "squint" in next(x for x in a.meshes if x.name == "Head").target_names
    for name in exprs:
        assert vrm_expression(a, name) == vrm_expression(src, name)  # the same targets, by label
        assert np.abs(_moves(a, name) - _moves(src, name)).max() < 1e-6
        assert np.abs(_moves(a, name)).max() > 1e-3
    binds = [b["index"] for g in a.extensions["VRM"]["blendShapeMaster"]["blendShapeGroups"] for b in g["binds"]] if "VRM" in a.extensions else \
        [b["index"] for b in a.extensions["VRMC_vrm"]["expressions"]["custom"]["squint"]["morphTargetBinds"]]
    assert binds and set(binds) == {3}  # squint was index 4
    _validates(a, tmp_path / "vrm.glb")


def test_makehuman_has_no_morphs(makehuman_path):
    m = _run(gltf_io.load(makehuman_path))
    assert (m["morphs_before"], m["morphs_after"], m["removed"]) == (0, 0, {})
