"""Recipe [validation]: options, pose specs, before/after diffs with per-region thresholds."""

from __future__ import annotations

import copy
import json

import numpy as np
import pytest
from pydantic import ValidationError

from pipeline.anim.posespec import resolve_pose_spec
from pipeline.errors import InputError
from pipeline.recipe.validation import ValidationOptions, rig_timings, run_validation


def _without(asset, prefix: str):
    out = copy.deepcopy(asset)
    hit = 0
    for n in out.nodes:
        if n.mesh is not None and (out.meshes[n.mesh].name or "").startswith(prefix):
            n.mesh = None
            hit += 1
    assert hit, f"no mesh named {prefix}*"
    return out


def test_options_defaults_and_threshold_precedence():
    o = ValidationOptions()
    assert o.rig == "three_point_fill" and "face" in o.views and o.poses == ["rest"]
    assert o.threshold.fail == 0.016 and o.threshold.failpercent == 1.0
    o = ValidationOptions(
        threshold={"failpercent": 2.0},
        thresholds={"face": {"fail": 0.05}, "*.eyes": {"failpercent": 0.5}, "face.eyes": {"flip_max": 0.1}},
    )
    t = o.threshold_for("face", "eyes")
    assert (t.fail, t.failpercent, t.flip_max) == (0.05, 0.5, 0.1)
    t = o.threshold_for("upper_body", "eyes")
    assert (t.fail, t.failpercent, t.flip_max) == (0.016, 0.5, 0.05)
    t = o.threshold_for("upper_body", "image")
    assert (t.fail, t.failpercent) == (0.016, 2.0)


@pytest.mark.parametrize(
    "data, word",
    [({"views": ["selfie"]}, "unknown view"), ({"thresholds": {"face.nose": {}}}, "unknown region"), ({"colour": 1}, "Extra"),
     ({"rig": "studio"}, "three_point_fill"), ({"threshold": {"failpercent": 200}}, "less than")],
)
def test_options_reject_bad_input(data, word):
    with pytest.raises(ValidationError, match=word):
        ValidationOptions(**data)


def test_pose_specs(skinned_asset):
    assert resolve_pose_spec(skinned_asset, "rest") == (None, None)
    world, morphs = resolve_pose_spec(skinned_asset, "bulge=0.5")
    assert world is None and morphs == {"bulge": 0.5}
    with pytest.raises(InputError, match="'blink_L' not found; available: bulge"):
        resolve_pose_spec(skinned_asset, "bulge=1,blink_L=1", source="r.toml")
    assert resolve_pose_spec(skinned_asset, "blink_L=1", strict=False)[1] == {"blink_L": 1.0}
    with pytest.raises(InputError, match="name=weight"):
        resolve_pose_spec(skinned_asset, "bulge=lots")
    with pytest.raises(InputError, match="NO_SUCH_SIGN"):
        resolve_pose_spec(skinned_asset, "NO_SUCH_SIGN@0.5")


def test_identical_output_passes_and_writes_images(skinned_asset, tmp_path):
    opts = ValidationOptions(views=["full", "back"], size=48, supersample=1, poses=["rest", "bulge=1"], timing_frames=2)
    rows = run_validation(skinned_asset, copy.deepcopy(skinned_asset), opts, tmp_path)
    assert rows and all(r["passed"] and r["flip_mean"] == 0 for r in rows)
    assert {r["pose"] for r in rows} == {"rest", "bulge=1"}
    assert not any(r["view"] == "back" and r["region"] != "image" for r in rows), "no eye/mouth scores from behind"
    for r in rows:
        assert set(r) >= {"view", "pose", "region", "flip_mean", "psnr", "passed"}
        for p in r["images"].values():
            assert (tmp_path / p).is_file()
    t = rig_timings(tmp_path)
    assert {x["rig"] for x in t} == {"six_point", "three_point_fill"} and all(x["median_ms"] > 0 for x in t)
    json.dumps(rows)  # rows go straight into report.json


def test_a_lost_morph_fails_only_where_it_shows(skinned_asset, tmp_path):
    out = copy.deepcopy(skinned_asset)
    out.meshes[0].primitives[0].targets = []
    out.meshes[0].target_names = []
    out.meshes[0].weights = None
    opts = ValidationOptions(views=["three_quarter"], size=48, supersample=1, poses=["rest", "bulge=1"], regions=["image"], time_rigs=False)
    rows = {r["pose"]: r for r in run_validation(skinned_asset, out, opts, tmp_path)}
    assert rows["rest"]["passed"] and not rows["bulge=1"]["passed"]
    assert "bulge" in rows["bulge=1"]["warning"]


def test_lashes_removed_fail_the_face_view_but_shoes_removed_pass(makehuman_path, tmp_path):
    from pipeline.gltf.io import load

    src = load(makehuman_path)
    opts = ValidationOptions(views=["face"], size=128, supersample=1, time_rigs=False)
    lashes = run_validation(src, _without(src, "Eyelashes"), opts, tmp_path / "lashes")
    shoes = run_validation(src, _without(src, "Shoes"), opts, tmp_path / "shoes")
    by = {r["region"]: r for r in lashes}
    assert not by["eyes"]["passed"], by["eyes"]
    assert by["eyes"]["flip_mean"] > 0.05
    assert by["mouth"]["passed"]
    assert all(r["passed"] for r in shoes) and all(r["flip_mean"] == 0 for r in shoes)
    diff = tmp_path / "lashes" / by["eyes"]["images"]["diff"]
    from pipeline.texture.images import read_rgba

    heat = read_rgba(diff)
    assert heat.shape[:2] == (128, 128) and np.asarray(heat)[..., :3].max() > 0.5


def test_report_html_puts_failures_first_and_embeds_images(skinned_asset, tmp_path):
    from pipeline.recipe.report_html import write_html

    out = copy.deepcopy(skinned_asset)
    out.materials[0].base_color_factor = (0.1, 0.8, 0.1, 1.0)  # visibly different from every view
    opts = ValidationOptions(views=["full", "back"], size=32, supersample=1, regions=["image"], timing_frames=1,
                             thresholds={"back": {"failpercent": 100.0, "flip_max": 1.0}})
    rows = run_validation(skinned_asset, out, opts, tmp_path)
    assert [r["passed"] for r in rows] == [False, True]
    (tmp_path / "step.png").write_bytes((tmp_path / rows[0]["images"]["before"]).read_bytes())
    report = {
        "recipe": "r.toml", "passed": False, "validation": rows[::-1],
        "budget": [{"metric": "triangles", "part": None, "limit": 10, "actual": 5, "ok": True},
                   {"metric": "bones", "part": None, "limit": 1, "actual": 2, "ok": False}],
        "input": {"triangles": 64, "draw_calls": 1}, "output": {"triangles": 64, "draw_calls": 1},
        "steps": [{"op": "weld", "matched": ["Strip"], "before": {"triangles": 64, "draw_calls": 1}, "after": {"triangles": 64, "draw_calls": 1},
                   "seconds": 0.01, "metrics": {"merged": 3, "images": [{"label": "atlas <preview>", "path": "step.png"}]}}],
    }
    page = write_html(report, tmp_path).read_text()
    assert page.index("<b>full</b>") < page.index("<b>back</b>"), "failing views come first"
    assert page.index(">bones<") < page.index(">triangles<"), "failing budget rows come first"
    assert page.count("data:image/png;base64,") == 2 * 3 + 1, "before/after/diff per view plus the step image, embedded"
    assert "atlas &lt;preview&gt;" in page and "merged=3" in page
    assert "six_point" in page and "three_point_fill" in page, "rig timings are shown"
    assert "FAIL" in page


def test_reference_avatar_poses_and_lashes(reference_path, tmp_path):
    from pipeline.gltf.io import load

    src = load(reference_path)
    opts = ValidationOptions(views=["face"], size=96, supersample=1, poses=["rest", "blink_L=1,blink_R=1", "THINK"], time_rigs=False)
    rows = run_validation(src, _without(src, "Eyelashes"), opts, tmp_path)
    eyes = {r["pose"]: r for r in rows if r["region"] == "eyes"}
    assert set(eyes) == {"rest", "blink_L=1,blink_R=1", "THINK"}
    assert not eyes["rest"]["passed"], "17k-triangle lashes gone must show in the eye region"
    same = run_validation(src, copy.deepcopy(src), opts.model_copy(update={"poses": ["blink_L=1,blink_R=1", "THINK"]}), tmp_path / "same")
    assert all(r["passed"] and r["flip_mean"] == 0 for r in same)


def test_bone_map_reaches_sign_poses(makehuman_path):
    """A renamed wrist breaks the built-in map; `bone_map` in [validation] repairs it."""
    from pipeline.errors import InputError
    from pipeline.gltf import io as gltf_io
    from pipeline.recipe.validation import ValidationOptions

    a = gltf_io.load(makehuman_path)
    a.nodes[a.node_index("wrist.L")].name = "L_wrist_custom"
    a.nodes[a.node_index("wrist.R")].name = "R_wrist_custom"
    with pytest.raises(InputError):
        resolve_pose_spec(a, "THINK@0.5")
    opts = ValidationOptions(views=["face"], poses=["THINK@0.5"], bone_map={"leftHand": "L_wrist_custom", "rightHand": "R_wrist_custom"})
    world, _ = resolve_pose_spec(a, "THINK@0.5", bone_map=opts.bone_map)
    assert world is not None and world.shape == (len(a.nodes), 4, 4)


def test_rotation_pose_spec_opens_the_jaw(reference_path):
    from pipeline.anim.posespec import resolve_pose_spec
    from pipeline.errors import InputError
    from pipeline.gltf import io as gltf_io

    a = gltf_io.load(reference_path)
    world, morphs = resolve_pose_spec(a, "rotate:jaw:x:20")
    rest = a.world_matrices()
    jaw = a.node_index("jaw")
    assert morphs is None
    assert not np.allclose(world[jaw], rest[jaw]) and np.allclose(world[a.node_index("head")], rest[a.node_index("head")])
    for bad in ("rotate:nojaw:x:20", "rotate:jaw:q:20", "rotate:jaw:x:wide"):
        with pytest.raises(InputError, match="pose"):
            resolve_pose_spec(a, bad)


def test_expression_poses_follow_each_avatars_naming(reference_path, makehuman_path, skinned_asset, tmp_path):
    from pipeline.anim.posespec import PoseUnavailable
    from pipeline.gltf import io as gltf_io

    ref = gltf_io.load(reference_path)
    assert resolve_pose_spec(ref, "expr:blink=1")[1] == {"blink_L": 1.0, "blink_R": 1.0}
    assert resolve_pose_spec(ref, "expr:blinkLeft=0.5,surprised=1")[1] == {"blink_L": 0.5, "brow_raise": 1.0}
    arkit = copy.deepcopy(skinned_asset)
    arkit.meshes[0].target_names = ["eyeBlinkLeft"]
    arkit.meshes[0].primitives[0].targets = arkit.meshes[0].primitives[0].targets[:1]
    assert resolve_pose_spec(arkit, "expr:blinkLeft=1")[1] == {"eyeBlinkLeft": 1.0}
    with pytest.raises(InputError, match="unknown expression 'wink'"):
        resolve_pose_spec(ref, "expr:wink=1")
    mh = gltf_io.load(makehuman_path)
    with pytest.raises(PoseUnavailable, match="no morphs for expression 'blink'.*no named morph targets"):
        resolve_pose_spec(mh, "expr:blink=1")
    # a validation run skips it and says so; the other poses are judged
    warnings: list[str] = []
    opts = ValidationOptions(views=["face"], size=48, supersample=1, poses=["expr:blink=1", "rest"], regions=["image"], time_rigs=False)
    rows = run_validation(mh, mh, opts, tmp_path, warnings)
    assert {r["pose"] for r in rows} == {"rest"}
    assert len(warnings) == 1 and warnings[0].startswith("validation.poses[0]: skipped:")


def test_rotation_names_a_joint_by_humanoid_role(makehuman_path):
    from pipeline.gltf import io as gltf_io

    a = gltf_io.load(makehuman_path)
    with pytest.raises(KeyError):
        a.node_index("neck")
    world, _ = resolve_pose_spec(a, "rotate:neck:y:45")
    neck, head = a.node_index("neck01"), a.node_index("head")
    rest = a.world_matrices()
    assert np.allclose(world[neck][:3, 3], rest[neck][:3, 3]) and not np.allclose(world[neck][:3, :3], rest[neck][:3, :3])
    assert not np.allclose(world[head][:3, 3], rest[head][:3, 3])  # the head swings with the neck
