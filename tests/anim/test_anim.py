"""Animation runtime on synthetic skeletons: spine closed forms, IK, noise, timing, clips."""

from __future__ import annotations

import math

import numpy as np
import pytest

from pipeline.anim import quat as Q
from pipeline.anim.ik import ArmIK, chain_world
from pipeline.anim.interp import PoseTrack, ease
from pipeline.anim.noise import NoiseConfig, NoiseField
from pipeline.anim.skeleton import Skeleton, resolve_bone_map
from pipeline.anim.spine import SpineConfig, SpineSolver, euler_xyz_quat, smoothstep, spine_angles, spread_weights
from pipeline.anim.timing import StaggerConfig, joint_offsets
from tests.builders import humanoid


@pytest.fixture(scope="module")
def sk():
    return Skeleton.from_asset(humanoid())


CFG = SpineConfig()


# ------------------------------------------------------------------ spine closed forms
def test_no_bend_or_twist_with_hands_at_the_shoulders():
    out = spine_angles((0, 0, 0), (0, 0, 0), 0.5, CFG)
    assert all(abs(x) < 1e-15 for x in out)


def test_bend_grows_with_reach_and_saturates():
    L = 0.5
    bends = []
    for r in np.linspace(0, 1.6, 33):
        flex, lat, bz, *_ = spine_angles((0, r * L, 0), (0, r * L, 0), L, CFG)
        bends.append(math.degrees(abs(flex)))
    bends = np.array(bends)
    assert np.all(np.diff(bends) >= -1e-12)
    assert bends[0] == 0 and bends[4] < 0.15 * CFG.c0  # small near the body (r = 0.2)
    assert bends[20] == pytest.approx(CFG.c0, abs=1e-9)  # r = 1.0: full
    assert bends[-1] == pytest.approx(CFG.c0, abs=1e-9)  # saturated beyond reach
    # forward reach bends forward (flex < 0), a reach to the right bends right
    assert spine_angles((0, L, 0), (0, L, 0), L, CFG)[0] < 0
    assert spine_angles((L, 0, 0), (L, 0, 0), L, CFG)[1] > 0


def test_bend_is_additive_over_the_two_arms():
    L = 0.5
    one = abs(spine_angles((0, 0.6 * L, 0), (0, 0, 0), L, CFG)[0])
    two = abs(spine_angles((0, 0.6 * L, 0), (0, 0.6 * L, 0), L, CFG)[0])
    assert two > one > 0


def test_twist_flips_sign_under_mirroring():
    rng = np.random.default_rng(1)
    L = 0.5
    for _ in range(50):
        vr, vl = rng.uniform(-0.6, 0.6, 3), rng.uniform(-0.6, 0.6, 3)
        m = np.array([-1.0, 1.0, 1.0])
        a = spine_angles(vr, vl, L, CFG)
        b = spine_angles(vl * m, vr * m, L, CFG)  # mirror: swap sides and negate x
        assert b[3] == pytest.approx(-a[3], abs=1e-12)  # twist
        assert b[1] == pytest.approx(-a[1], abs=1e-12)  # lateral bend
        assert b[0] == pytest.approx(a[0], abs=1e-12)  # flexion
        assert (b[4], b[5]) == pytest.approx((a[6], a[7]))  # shoulders swap


def test_equal_reaches_cancel_the_one_hand_twist_term():
    L = 0.5
    one = spine_angles((0, 0.5 * L, 0), (0, 0, 0), L, CFG)[3]
    both = spine_angles((0, 0.5 * L, 0), (0, 0.5 * L, 0), L, CFG)[3]
    assert one > 0  # right hand reaching out turns the right shoulder forward
    assert both == pytest.approx(0.0, abs=1e-15)
    # lateral motion adds up: both hands to the right twist more than one
    r1 = spine_angles((0.4 * L, 0, 0), (0, 0, 0), L, CFG)[3]
    r2 = spine_angles((0.4 * L, 0, 0), (0.4 * L, 0, 0), L, CFG)[3]
    opp = spine_angles((0.4 * L, 0, 0), (-0.4 * L, 0, 0), L, CFG)[3]
    assert r2 < r1 < 0 and opp == pytest.approx(0.0, abs=1e-15)


def test_weights_sum_to_one_and_bad_weights_are_refused():
    for n in (1, 2, 3):
        assert sum(spread_weights(n, CFG.bend_weights)) == pytest.approx(1.0)
        assert sum(spread_weights(n, CFG.twist_weights)) == pytest.approx(1.0)
    with pytest.raises(ValueError):
        SpineConfig(bend_weights=(0.5, 0.5, 0.5))
    assert CFG.version == "spine-1"


def test_vertical_reach_gives_no_bend_and_no_nan():
    for v in [(0, 0, 0.5), (0, 0, -0.5), (1e-13, 0, 0.5)]:
        out = spine_angles(v, v, 0.5, CFG)
        assert all(math.isfinite(x) for x in out)
        assert abs(out[0]) < 1e-9 and abs(out[1]) < 1e-9


def test_smoothstep_clamps():
    assert smoothstep(-1) == 0 and smoothstep(2) == 1 and smoothstep(0.5) == 0.5


def test_euler_quat_matches_composition():
    a, b, c = 0.3, -0.2, 0.5
    q = Q.qmul(Q.qmul(Q.q_axis_angle([1, 0, 0], a), Q.q_axis_angle([0, 1, 0], b)), Q.q_axis_angle([0, 0, 1], c))
    assert np.allclose(euler_xyz_quat(a, b, c), q, atol=1e-12)
    m = Q.q_to_matrix(q)
    assert np.allclose(Q.euler_xyz_from_matrix(m), (a, b, c), atol=1e-12)


def test_spread_bend_over_the_rig_adds_up_to_theta(sk):
    sol = SpineSolver(sk)
    L = sk.arm_length
    # both hands far forward: total bend of the upper chest = c0
    fwd = sk.from_torso(np.array([0, 1.2 * L, 0]))
    A_R = tuple(sk.rest_pos("rightUpperArm") + fwd)
    A_L = tuple(sk.rest_pos("leftUpperArm") + fwd)
    d = sol.deltas(A_R, A_L)
    _, q = chain_world(sk, {n: np.array(v) for n, v in d.items()}, sk.roles["upperChest"])
    rel = Q.qmul(q, Q.qconj(sk.world_q[sk.roles["upperChest"]]))
    ang = 2 * math.degrees(math.acos(min(1.0, abs(rel[3]))))
    assert ang == pytest.approx(CFG.c0, abs=0.05)
    # and the chest leans forward (+Z in glTF for this rig)
    up = Q.qrot(np.array(q), [0, 1, 0])
    assert up[2] > 0.1


# ------------------------------------------------------------------ skeleton and bone maps
def test_bone_maps_detect_vrm_and_mixamo():
    name, roles = resolve_bone_map(humanoid())
    assert name == "vrm" and "leftIndexDistal" in roles
    mix = {"hips": "mixamorig:Hips", "spine": "mixamorig:Spine", "chest": "mixamorig:Spine1", "upperChest": "mixamorig:Spine2",
           "neck": "mixamorig:Neck", "head": "mixamorig:Head"}
    for s, k in (("left", "Left"), ("right", "Right")):
        mix.update({f"{s}Shoulder": f"mixamorig:{k}Shoulder", f"{s}UpperArm": f"mixamorig:{k}Arm",
                    f"{s}LowerArm": f"mixamorig:{k}ForeArm", f"{s}Hand": f"mixamorig:{k}Hand"})
    name, roles = resolve_bone_map(humanoid(mix))
    assert name == "mixamo" and roles["leftLowerArm"] == humanoid(mix).node_index("mixamorig:LeftForeArm")
    # overrides win and bad ones are named
    a = humanoid()
    _, roles = resolve_bone_map(a, {"chest": "spine"})
    assert roles["chest"] == a.node_index("spine")
    with pytest.raises(ValueError, match="no node named"):
        resolve_bone_map(a, {"chest": "nope"})


def test_torso_frame_is_independent_of_armature_rotation():
    q = Q.q_axis_angle([0, 1, 0], math.pi)  # facing -Z
    sk = Skeleton.from_asset(humanoid(root_rot=q))
    assert np.allclose(sk.torso[:, 1], [0, 0, -1], atol=1e-9)  # forward
    assert np.allclose(sk.torso[:, 2], [0, 1, 0], atol=1e-9)  # up
    assert sk.arm_length == pytest.approx(0.51)


# ------------------------------------------------------------------ IK
def _solve_fk(sk, ik, T, **kw):
    S, _ = chain_world(sk, {}, ik.upper)
    _, P = chain_world(sk, {}, ik.parent)
    sol = ik.solve(S, P, tuple(T), **kw)
    d = {ik.upper: np.array(sol.upper), ik.lower: np.array(sol.lower)}
    if sol.hand is not None:
        d[ik.hand] = np.array(sol.hand)
    w, e = sk.fk_positions(d, [ik.hand, ik.lower])
    return sol, w, e, np.array(S), d


@pytest.mark.parametrize("bent", [0.0, 25.0])
def test_ik_round_trip_below_a_micrometre(bent):
    sk = Skeleton.from_asset(humanoid(bent=bent))
    rng = np.random.default_rng(3)
    for side in ("left", "right"):
        ik = ArmIK(sk, side)
        S = sk.rest_pos(ik.upper)
        for _ in range(60):
            u = rng.normal(size=3)
            u /= np.linalg.norm(u)
            T = S + u * ik.length * rng.uniform(0.08, 0.97)
            sol, w, e, _, _ = _solve_fk(sk, ik, T, swivel=rng.uniform(-1, 1))
            assert np.linalg.norm(w - T) < 1e-6
            assert np.linalg.norm(e - np.array(sol.elbow)) < 1e-9
            assert sol.reached


def test_ik_elbow_hinge_bends_forward_not_backward(sk):
    ik = ArmIK(sk, "left")
    S = sk.rest_pos(ik.upper)
    T = S + np.array([0.25, 0.0, 0.2])  # in front of the shoulder
    sol, w, e, _, _ = _solve_fk(sk, ik, T, swivel=0.0)
    # the forearm flexes forward of the upper arm: the elbow is below and behind the S-T line
    mid = 0.5 * (S + T)
    assert e[1] < mid[1]


def test_ik_target_beyond_reach_points_the_straight_arm(sk):
    ik = ArmIK(sk, "right")
    S = sk.rest_pos(ik.upper)
    T = S + np.array([-0.3, -0.5, 0.6])
    sol, w, e, _, _ = _solve_fk(sk, ik, T)
    assert not sol.reached
    assert np.linalg.norm(w - S) == pytest.approx(ik.length, rel=1e-3)
    assert np.dot((w - S) / np.linalg.norm(w - S), (T - S) / np.linalg.norm(T - S)) > 1 - 1e-9


def test_ik_target_at_the_shoulder_and_collinear_targets_are_finite(sk):
    ik = ArmIK(sk, "left")
    S = sk.rest_pos(ik.upper)
    sol, w, e, _, _ = _solve_fk(sk, ik, S)
    assert np.all(np.isfinite(w)) and np.all(np.isfinite(sol.upper))
    assert np.linalg.norm(w - S) == pytest.approx(abs(ik.len_a - ik.len_b), abs=1e-9)
    d = (sk.rest_pos(ik.lower) - S) / ik.len_a  # along the straight rest arm
    for r in (0.5, 0.99, 1.0, 1.3):
        sol, w, e, _, _ = _solve_fk(sk, ik, S + d * ik.length * r, soft=0.0)
        assert np.all(np.isfinite(w))
        assert (np.linalg.norm(w - (S + d * ik.length * r)) < 1e-6) == (r <= 1.0)


def test_ik_zero_length_forearm():
    sk = Skeleton.from_asset(humanoid(hand=0.0))
    ik = ArmIK(sk, "left")
    S = sk.rest_pos(ik.upper)
    sol, w, e, _, _ = _solve_fk(sk, ik, S + np.array([0.1, -0.2, 0.1]))
    assert np.all(np.isfinite(w)) and np.allclose(w, e)
    assert np.linalg.norm(w - S) == pytest.approx(ik.len_a)


def test_ik_swivel_mirrors_and_pole_vector(sk):
    L, R = ArmIK(sk, "left"), ArmIK(sk, "right")
    SL, SR = sk.rest_pos(L.upper), sk.rest_pos(R.upper)
    off = np.array([0.1, -0.25, 0.25])
    m = np.array([-1.0, 1.0, 1.0])
    _, wl, el, _, _ = _solve_fk(sk, L, SL + off, swivel=0.5)
    _, wr, er, _, _ = _solve_fk(sk, R, SR + off * m, swivel=0.5)
    assert np.allclose(el * m, er, atol=1e-9)
    # positive swivel moves the elbow outward
    _, _, e0, _, _ = _solve_fk(sk, L, SL + off, swivel=0.0)
    assert el[0] > e0[0]
    pole = SL + np.array([0.0, -1.0, -1.0])
    sol, w, e, _, _ = _solve_fk(sk, L, SL + off, pole=tuple(pole))
    n = np.cross(off, pole - SL)
    assert abs(np.dot(e - SL, n / np.linalg.norm(n))) < 1e-9  # elbow in the S-T-pole plane
    assert np.linalg.norm(w - (SL + off)) < 1e-6


def test_ik_soft_zone_is_continuous_and_monotone(sk):
    ik = ArmIK(sk, "left", soft=0.05)
    S = sk.rest_pos(ik.upper)
    u = np.array([0.3, -0.2, 0.8]) / np.linalg.norm([0.3, -0.2, 0.8])
    dists = []
    for r in np.linspace(0.8, 1.2, 200):
        _, w, _, _, _ = _solve_fk(sk, ik, S + u * ik.length * r)
        dists.append(np.linalg.norm(w - S))
    dists = np.array(dists)
    assert np.all(np.diff(dists) > 0)
    assert np.max(np.diff(dists)) < 0.4 * ik.length / 200 * 1.01 + 1e-12
    assert dists[-1] < ik.length


def test_ik_hand_orientation(sk):
    ik = ArmIK(sk, "left")
    S = sk.rest_pos(ik.upper)
    target_q = tuple(Q.q_axis_angle([0.2, 1, 0.3], 1.1))
    sol, w, e, _, d = _solve_fk(sk, ik, S + np.array([0.2, -0.1, 0.3]), hand_rot=target_q)
    _, q = chain_world(sk, d, ik.hand)
    assert abs(abs(np.dot(q, target_q)) - 1) < 1e-12


# ------------------------------------------------------------------ noise, timing, interpolation
def test_noise_is_seeded_smooth_and_tiered(sk):
    roles = ["spine", "leftUpperArm", "leftHand", "rightHand"]
    nodes = [sk.roles[r] for r in roles]
    f1 = NoiseField(sk, nodes, roles, NoiseConfig(seed=3), idle_sides={"right"})
    f2 = NoiseField(sk, nodes, roles, NoiseConfig(seed=3), idle_sides={"right"})
    f3 = NoiseField(sk, nodes, roles, NoiseConfig(seed=4), idle_sides={"right"})
    ts = np.arange(0, 20, 1 / 30)
    a = np.array([f1.rotvec(t) for t in ts])
    assert np.array_equal(a, np.array([f2.rotvec(t) for t in ts]))
    assert not np.array_equal(a, np.array([f3.rotvec(t) for t in ts]))
    peak = np.degrees(np.abs(a).max(axis=(0, 2)))
    amp = f1.amp_deg
    assert np.all(peak <= amp + 1e-9) and np.all(peak > 0.3 * amp)
    assert amp[0] > amp[2]  # distal joints move less ...
    assert f1.freq[2, 0] > f1.freq[0, 0]  # ... and faster
    assert amp[3] == pytest.approx(amp[2] * 2.5)  # the idle (weak) hand moves more
    step = np.degrees(np.abs(np.diff(a, axis=0)).max())
    assert step < 0.1  # no jitter: under 0.1 degree per frame at 30 fps
    off = NoiseField(sk, nodes, roles, NoiseConfig(enabled=False))
    assert not off.active and np.all(off.rotvec(1.0) == 0)


def test_stagger_order():
    roles = ["leftEye", "neck", "spine", "chest", "upperChest", "leftShoulder", "leftUpperArm"]
    off = joint_offsets(roles, StaggerConfig())
    assert np.all(np.diff(off) < 0)  # eyes lead ... arm last, hips-first inside the spine
    assert off[5] == 0 and off[6] == pytest.approx(-2 / 30)
    assert np.all(joint_offsets(roles, StaggerConfig(enabled=False)) == 0)


def test_pose_track_holds_keys_and_eases():
    q0 = np.array([[0, 0, 0, 1.0]])
    q1 = Q.q_axis_angle([[1, 0, 0]], [1.0])
    tr = PoseTrack([0.0, 1.0], [0.2, 0.5], np.stack([q0, q1]), "ease")
    assert np.allclose(tr.eval(0.1), q0) and np.allclose(tr.eval(1.3), q1)
    ang = [2 * math.acos(min(1, tr.eval(t)[0, 3])) for t in np.linspace(0.2, 1.0, 81)]
    v = np.diff(ang)
    assert v[0] < 0.1 * v.max() and v[-1] < 0.1 * v.max()  # eased in and out
    lin = PoseTrack([0.0, 1.0], [0.2, 0.5], np.stack([q0, q1]), "linear")
    assert 2 * math.acos(lin.eval(0.6)[0, 3]) == pytest.approx(0.5, abs=0.02)
    assert ease(np.array([0.0, 0.5, 1.0])).tolist() == [0.0, 0.5, 1.0]
