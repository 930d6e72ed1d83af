"""Animation runtime on the shared MakeHuman avatar: bone map, sign library, poses, CLI."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from pipeline.anim import quat as Q
from pipeline.anim.clip import library, load_clip
from pipeline.anim.ik import chain_world
from pipeline.anim.noise import NoiseConfig
from pipeline.anim.runtime import Animator, AnimOptions, frame_times
from pipeline.anim.skeleton import Skeleton
from pipeline.anim.timing import StaggerConfig


@pytest.fixture(scope="module")
def mh(makehuman_path):
    from pipeline.gltf.io import load

    a = load(makehuman_path)
    return a, Skeleton.from_asset(a)


def test_makehuman_bone_map(mh):
    a, sk = mh
    assert sk.map_name == "makehuman"
    names = {r: a.nodes[i].name for r, i in sk.roles.items()}
    assert names["spine"] == "spine04" and names["upperChest"] == "spine01"
    assert names["leftShoulder"] == "clavicle.L" and names["rightHand"] == "wrist.R"
    assert names["leftIndexProximal"] == "finger2-1.L" and names["rightThumbDistal"] == "finger1-3.R"
    assert 0.4 < sk.arm_length < 0.5
    assert np.allclose(sk.torso[:, 1], [0, 0, 1], atol=1e-9)  # faces +Z


@pytest.mark.parametrize("name", sorted(library()))
def test_every_library_clip_solves_its_keys(mh, name):
    _, sk = mh
    clip = load_clip(name)
    an = Animator(sk, clip)
    for kp in an.keys:
        assert max(kp.error.values()) < 1e-6
        assert all(kp.reached.values())
    q = np.array([an.pose(t) for t in frame_times(min(an.duration, 4.0), 30)])
    assert np.all(np.isfinite(q))


def _upper_chest_world(sk, an, t):
    d = an.deltas(t)
    return chain_world(sk, d, sk.roles["upperChest"])[1]


def test_far_reach_bends_and_twists_the_torso_and_the_shoulder_follows(mh):
    _, sk = mh
    quiet = dict(noise=NoiseConfig(enabled=False))
    treat = Animator(sk, load_clip("POINT"), AnimOptions(**quiet))
    ctrl = Animator(sk, load_clip("POINT"), AnimOptions(spine=False, stagger=StaggerConfig(enabled=False), **quiet))
    t = 1.2  # the point's hold
    qt, qc = np.array(_upper_chest_world(sk, treat, t)), np.array(_upper_chest_world(sk, ctrl, t))
    rest = sk.world_q[sk.roles["upperChest"]]
    assert np.allclose(qc, rest, atol=1e-9)  # control: the spine does not move
    rel = Q.qmul(qt, Q.qconj(rest))
    fwd = Q.qrot(rel, sk.torso[:, 1]) @ sk.torso  # where the chest's forward axis now points, torso axes
    up = Q.qrot(rel, sk.torso[:, 2]) @ sk.torso
    assert fwd[0] < -0.05  # twisted to the left, towards the point
    assert up[1] > 0.02 or up[0] < -0.02  # bent towards the reach
    sh = sk.roles["rightUpperArm"]
    p_t = sk.fk_positions(treat.deltas(t), [sh])[0]
    p_c = sk.fk_positions(ctrl.deltas(t), [sh])[0]
    assert sk.to_torso(p_t - p_c)[1] > 0.02  # the right shoulder comes forward
    # the extension extends the reach: the treatment reaches the far point, the control falls short
    assert max(treat.keys[1].error.values()) < 1e-6
    assert ctrl.keys[1].error["right"] >= treat.keys[1].error["right"]


def test_nothing_snaps(mh):
    _, sk = mh
    an = Animator(sk, load_clip("THINK"))
    ts = frame_times(an.duration, 30)
    q = np.array([an.pose(t) for t in ts])  # (F, J, 4)
    step = 2 * np.degrees(np.arccos(np.clip(np.abs(np.sum(q[1:] * q[:-1], axis=-1)), 0, 1)))
    fingers = np.array([an.groups[k] == "fingers" for k in range(len(an.roles))])
    assert step[:, ~fingers].max() < 16.0  # degrees per frame at 30 fps (a 70 degree elbow change in 0.45 s peaks near 13)
    assert step[:, fingers].max() < 25.0  # a handshape closes fast (it leads the arm), but smoothly
    accel = np.abs(np.diff(step, axis=0))
    assert accel.max() < 0.5 * step.max()  # bell-shaped speed profiles, no velocity jumps
    hands = [sk.roles["leftHand"], sk.roles["rightHand"]]
    w = np.array([sk.fk_positions(an.deltas(t), hands) for t in ts])
    speed = np.linalg.norm(np.diff(w, axis=0), axis=-1) * 30
    assert speed.max() < 4.0  # m/s: fast signing, not a teleport
    assert np.abs(np.diff(speed, axis=0)).max() < 0.45 * speed.max()  # the speed ramps over frames, it does not jump


def test_joint_space_interpolation_is_smoother_than_linear(mh):
    _, sk = mh
    quiet = dict(noise=NoiseConfig(enabled=False))
    clip = load_clip("POINT")
    hand = [sk.roles["rightHand"]]

    def jerk(opts):
        an = Animator(sk, clip, opts)
        w = np.array([sk.fk_positions(an.deltas(t), hand)[0] for t in frame_times(an.duration, 30)])
        return np.sqrt(np.mean(np.sum(np.diff(w, n=3, axis=0) ** 2, axis=-1)))

    assert jerk(AnimOptions(**quiet)) < 0.6 * jerk(AnimOptions(interpolation="linear", **quiet))


def test_per_frame_ik_reaches_targets_on_holds(mh):
    _, sk = mh
    opts = AnimOptions(interpolation="ik", noise=NoiseConfig(enabled=False), stagger=StaggerConfig(enabled=False))
    an = Animator(sk, load_clip("THINK"), opts)
    kp = an.keys[1]
    t = an.clip.keys[1].t + 0.2
    w = sk.fk_positions(an.deltas(t), [sk.roles["rightHand"]])[0]
    assert np.linalg.norm(w - kp.wrist_targets["right"]) < 1e-6


def test_handshape_leads_the_arm(mh):
    _, sk = mh
    an = Animator(sk, load_clip("INFORM"), AnimOptions(noise=NoiseConfig(enabled=False), stagger=StaggerConfig(enabled=False)))
    k1, k2 = an.clip.keys[1], an.clip.keys[2]
    t = k1.t + k1.hold + 0.7 * (k2.t - k1.t - k1.hold)  # 70% through the transition
    q = an.pose(t)
    finger = an.col[sk.roles["rightIndexIntermediate"]]
    arm = an.col[sk.roles["rightLowerArm"]]

    def progress(c):
        a, b = an.track.poses[1, c], an.track.poses[2, c]
        tot = 2 * math.acos(min(1, abs(np.dot(a, b))))
        done = 2 * math.acos(min(1, abs(np.dot(a, q[c]))))
        return done / tot

    assert progress(finger) > 0.99 > progress(arm)


def test_resolve_pose(mh):
    from pipeline.anim.poses import resolve_pose

    a, sk = mh
    local, morphs = resolve_pose(a, "THINK@0.9")
    assert sk.roles["rightUpperArm"] in local and morphs == {"brow_furrow": pytest.approx(0.5)}
    again, _ = resolve_pose(a, "THINK@0.9")
    assert all(np.array_equal(local[k], again[k]) for k in local)  # deterministic
    pct, _ = resolve_pose(a, "THINK@50%")
    assert pct.keys() == local.keys()
    with pytest.raises(KeyError):
        resolve_pose(a, "NOSUCHSIGN@1")
    with pytest.raises(ValueError):
        resolve_pose(a, "THINK@99")
    with pytest.raises(ValueError):
        resolve_pose(a, "THINK@soon")


def test_animate_cli_metrics_and_frames(makehuman_path, tmp_path, capsys):
    from pipeline.cli import main

    rc = main(["animate", str(makehuman_path), "--clip", "POINT", "--out", str(tmp_path), "--json", "--every", "40", "--size", "64"])
    assert rc == 0
    m = json.loads(capsys.readouterr().out)
    for k in ("runtime_us_median", "runtime_ik_per_frame_us_median", "skinning_ms_median", "ik_error_max_m",
              "onset_frames_relative_to_arm", "wrist_rms_jerk", "noise_amplitude_deg"):
        assert k in m
    assert m["ik_error_max_m"] < 1e-6
    on = m["onset_frames_relative_to_arm"]
    assert on["eyes"] < on["spine_lower"] <= on["spine_upper"] <= on["shoulder"] < on["arm"] == 0
    assert m["wrist_rms_jerk"]["right"]["ratio_to_linear"] < 1.0
    assert len(list((tmp_path / "frames").glob("*.png"))) == math.ceil(m["frames"] / 40)
    assert main(["animate", str(makehuman_path), "--clip", "NOPE", "--out", str(tmp_path), "--no-render"]) == 2


def test_reference_avatar_through_the_vrm_map(reference_path):
    from pipeline.gltf.io import load

    sk = Skeleton.from_asset(load(reference_path))
    assert sk.map_name == "vrm" and all(r in sk.roles for r in ("upperChest", "leftThumbDistal", "rightLittleDistal"))
    for name in ("THINK", "POINT"):
        an = Animator(sk, load_clip(name))
        assert all(max(kp.error.values()) < 1e-6 and all(kp.reached.values()) for kp in an.keys)
