"""The optimised per-frame runtime gives the same poses as the original implementation.

``tests/data/anim_reference_*.npz`` were computed by the runtime *before* the
per-frame optimisation (commit 94dfa97): whole-skeleton poses of POINT and THINK
at nine frames in three modes (per-frame IK, default joint-space playback,
per-frame IK in the control condition), single-arm IK solves with every option
(swivel, pole, hand orientation, no soft zone) for random targets, and spine /
clavicle deltas for random targets.  Any change in results beyond 1e-9 fails,
so speed-ups cannot silently change the animation.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from pipeline.anim import quat as Q
from pipeline.anim.clip import load_clip
from pipeline.anim.ik import ArmIK
from pipeline.anim.runtime import Animator, AnimOptions
from pipeline.anim.skeleton import Skeleton
from pipeline.anim.spine import SpineSolver
from tests.builders import humanoid

DATA = Path(__file__).resolve().parents[1] / "data"
TOL = 1e-9

MODES = {
    "ik": lambda: AnimOptions(interpolation="ik"),
    "ease": lambda: AnimOptions(),
    "ikctl": lambda: AnimOptions.control().model_copy(update={"interpolation": "ik"}),
}


def _poses(sk, ref):
    for clip in ("POINT", "THINK"):
        c = load_clip(clip)
        for mode, opts in MODES.items():
            an = Animator(sk, c, opts())
            ts = ref[f"{clip}_{mode}_t"]
            assert np.allclose(ts, np.linspace(0.0, an.duration, len(ts)), atol=1e-12)
            got = np.stack([an.pose(float(t)) for t in ts])
            err = float(np.abs(got - ref[f"{clip}_{mode}"]).max())
            assert err < TOL, f"{clip} {mode}: pose differs from the reference by {err:.3g}"


def _ik_and_spine(sk, ref):
    # the same random cases, in the same order, as when the reference was made
    rng = np.random.default_rng(11)
    for side in ("left", "right"):
        ik = ArmIK(sk, side)
        S = tuple(float(v) for v in sk.rest_pos(f"{side}UpperArm"))
        rows = []
        for _ in range(40):
            T = tuple(float(v) for v in np.array(S) + rng.normal(scale=0.35, size=3))
            P = tuple(float(v) for v in Q.qnormalize(np.array(sk.world_q[ik.parent]) + rng.normal(scale=0.1, size=4)))
            hr = tuple(float(v) for v in Q.qnormalize(rng.normal(size=4)))
            pole = tuple(float(v) for v in np.array(S) + rng.normal(scale=0.3, size=3))
            for kw in ({}, {"swivel": 0.7}, {"pole": pole}, {"hand_rot": hr}, {"soft": 0.0}, {"swivel": 0.0, "hand_rot": hr}):
                s = ik.solve(S, P, T, **kw)
                rows.append(list(s.upper) + list(s.lower) + list(s.hand or (0, 0, 0, 0)) + list(s.elbow)
                            + list(s.wrist) + [s.error, s.distance, float(s.reached)])
        err = float(np.abs(np.array(rows) - ref[f"ik_{side}"]).max())
        assert err < TOL, f"{side} arm IK differs from the reference by {err:.3g}"
    sp = SpineSolver(sk)
    rows = []
    for _ in range(40):
        AR = tuple(float(v) for v in sk.rest_pos("rightUpperArm") + rng.normal(scale=0.4, size=3))
        AL = tuple(float(v) for v in sk.rest_pos("leftUpperArm") + rng.normal(scale=0.4, size=3))
        d = sp.deltas(AR, AL)
        rows.append([v for n in sorted(d) for v in d[n]])
    err = float(np.abs(np.array(rows) - ref["spine"]).max())
    assert err < TOL, f"spine deltas differ from the reference by {err:.3g}"


@pytest.fixture(scope="module")
def synthetic():
    return Skeleton.from_asset(humanoid(bent=0.3)), np.load(DATA / "anim_reference_synthetic.npz")


@pytest.fixture(scope="module")
def makehuman(makehuman_path):
    from pipeline.gltf.io import load

    return Skeleton.from_asset(load(makehuman_path)), np.load(DATA / "anim_reference_makehuman.npz")


def test_synthetic_poses_match_reference(synthetic):
    _poses(*synthetic)


def test_synthetic_ik_and_spine_match_reference(synthetic):
    _ik_and_spine(*synthetic)


def test_makehuman_poses_match_reference(makehuman):
    _poses(*makehuman)


def test_makehuman_ik_and_spine_match_reference(makehuman):
    _ik_and_spine(*makehuman)


def test_vectorised_noise_matches_its_plain_definition(synthetic):
    """``NoiseField.quats`` / ``apply`` (tabulated gradients, folded gains, one normalisation)
    against the noise written out from ``rotvec``: h = M/2 (amp * perlin), q = (h, 1) / |(h, 1)|."""
    from pipeline.anim.noise import NoiseConfig, NoiseField
    from pipeline.anim.runtime import driven_roles

    sk, _ = synthetic
    roles = driven_roles(sk)
    nodes = [sk.roles[r] for r in roles]
    nf = NoiseField(sk, nodes, roles, NoiseConfig(seed=5), idle_sides={"left"})
    rng = np.random.default_rng(2)
    base = Q.qnormalize(rng.normal(size=(len(nodes), 4)))
    for t in (0.0, 0.37, 1.9, 12.25, 301.0, -3.3):
        r = nf.rotvec(t)
        h = np.einsum("jab,jb->ja", nf.M_half, r)
        ref = np.concatenate([h, np.ones((len(h), 1))], axis=1) / np.sqrt(1.0 + (h * h).sum(1))[:, None]
        assert np.abs(nf.quats(t) - ref).max() < TOL
        got = nf.apply(base, t)
        want = Q.qmul(base, ref)
        assert np.abs(got - want).max() < TOL
        assert np.abs(np.linalg.norm(got, axis=1) - 1.0).max() < 1e-12
