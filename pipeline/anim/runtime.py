"""The animation runtime: solve a clip's keys, then play it back frame by frame.

Per key (once): resolve the hand targets from body landmarks, run the spine and
shoulder extension (§3.1-3.3) on them, compose the animator's spine and head
keys, solve both arms with the analytic IK from the moved shoulders, set the
handshapes.  Per frame (O(1)): every driven joint is evaluated on its own
staggered clock (§3.5) in joint space between the solved key poses (eased, with
the handshape lead), and seeded Perlin noise is added (§3.6).

``interpolation="ik"`` instead interpolates the hand *targets* in Cartesian space
and re-solves spine and IK every frame (the marionette behaviour of §2.1.4, kept
for control renders and as the per-frame cost benchmark); ``"linear"`` is
joint-space interpolation without easing.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from itertools import chain as _chain
from typing import Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from pipeline.anim import quat as Q
from pipeline.anim.clip import DIRECTIONS, Clip, HandKey, Key
from pipeline.anim.handshape import HandRig
from pipeline.anim.ik import DEFAULT_SOFT, DEFAULT_SWIVEL_DEG, ArmIK, _q_from_frames, chain_world
from pipeline.anim.interp import EASINGS, PoseTrack, ease
from pipeline.anim.noise import NoiseConfig, NoiseField
from pipeline.anim.quat import pmul
from pipeline.anim.skeleton import FINGERS, SEGMENTS, SIDES, Skeleton
from pipeline.anim.spine import SpineConfig, SpineSolver, euler_xyz_quat, spine_angles
from pipeline.anim.timing import StaggerConfig, joint_offsets, role_group

D2R = math.pi / 180.0
chain_from = _chain.from_iterable


class AnimOptions(BaseModel):
    """Everything that changes how a clip is played (defaults = the paper's treatment)."""

    model_config = ConfigDict(extra="forbid")
    spine: bool = Field(True, description="automatic spine and shoulder extension (default on)")
    spine_config: SpineConfig = Field(default_factory=SpineConfig)
    noise: NoiseConfig = Field(default_factory=NoiseConfig)
    stagger: StaggerConfig = Field(default_factory=StaggerConfig)
    interpolation: Literal[(*EASINGS, "ik")] = Field(EASINGS[0], description="joint-space eased (default), cubic, linear, or per-frame IK")
    handshape_lead: float = Field(0.35, ge=0, lt=1, description="fraction of a transition by which the handshape finishes before the arm (default 0.35)")
    anticipation: float = Field(0.0, ge=0, le=0.5, description="anticipation on every transition unless the key sets one (default 0 = off)")
    follow_through: float = Field(0.0, ge=0, le=0.5, description="follow-through on every transition unless the key sets one (default 0 = off)")
    swivel_deg: float = Field(DEFAULT_SWIVEL_DEG, description=f"default elbow swivel, degrees, positive out (default {DEFAULT_SWIVEL_DEG:g})")
    soft: float = Field(DEFAULT_SOFT, ge=0, lt=0.5, description=f"IK soft zone, fraction of arm length (default {DEFAULT_SOFT:g})")

    @classmethod
    def control(cls) -> AnimOptions:
        """The paper's control condition: no automatic spine, no stagger (noise stays, as in §5.1)."""
        return cls(spine=False, stagger=StaggerConfig(enabled=False))


def driven_roles(sk: Skeleton) -> list[str]:
    roles = ["hips", "spine", "chest", "upperChest", "neck", "head", "leftEye", "rightEye"]
    for s in SIDES:
        roles += [f"{s}Shoulder", f"{s}UpperArm", f"{s}LowerArm", f"{s}Hand"]
        roles += [f"{s}{f}{g}" for f in FINGERS for g in SEGMENTS]
    return [r for r in roles if r in sk.roles]


def _dir(v) -> np.ndarray:
    if isinstance(v, str):
        v = DIRECTIONS[v]
    v = np.asarray(v, dtype=np.float64)
    return v / (np.linalg.norm(v) or 1.0)


@dataclass
class KeyPose:
    deltas: dict  # node -> quat
    targets: dict  # side -> world effector target
    wrist_targets: dict  # side -> world wrist target used by the IK
    hand_rot: dict  # side -> world hand rotation or None
    error: dict  # side -> |effector - target|
    reached: dict
    morphs: dict = field(default_factory=dict)


class FrameSolver:
    """Spine extension + clavicles + two-arm IK for one set of targets, plain floats.

    Chain FK from the hips to each upper arm is precomputed as tuples so one
    frame is a few hundred flops; this is the O(1) per-frame path.
    """

    def __init__(self, sk: Skeleton, opts: AnimOptions):
        self.sk = sk
        self.spine = SpineSolver(sk, opts.spine_config)
        self.arms = {s: ArmIK(sk, s, swivel_deg=opts.swivel_deg, soft=opts.soft) for s in SIDES}
        self.use_spine = opts.spine
        # chain FK hips -> upper arm, precomputed as tuples; nodes that are never posed
        # (MakeHuman's spine05, spine03, shoulder01...) are folded into the next step,
        # and the spine part shared by both arms is walked once per frame
        hips = sk.roles["hips"]
        pre = int(sk.parents[hips])
        self.base_pos, self.base_rot = chain_world(sk, {}, pre) if pre >= 0 else ((0.0, 0.0, 0.0), (0.0, 0.0, 0.0, 1.0))
        world_scale = np.linalg.norm(sk.rest_world[:, :3, :3], axis=1).mean(axis=1)
        posed = set(self.spine.chain) | {n for n in self.spine.clav.values() if n is not None} | {hips}
        paths = {}
        for s, arm in self.arms.items():
            chain = []
            i = int(sk.parents[arm.upper])
            while i >= 0 and i != pre:
                chain.append(i)
                i = int(sk.parents[i])
            paths[s] = chain[::-1]  # hips ... upper arm's parent
        common = 0
        while common < min(len(paths["left"]), len(paths["right"])) and paths["left"][common] == paths["right"][common]:
            common += 1

        def steps(nodes):
            out = []
            acc_t, acc_q = (0.0, 0.0, 0.0), (0.0, 0.0, 0.0, 1.0)
            for n in nodes:
                par = int(sk.parents[n])
                ps = float(world_scale[par]) if par >= 0 else 1.0
                t = tuple(float(v) * ps for v in sk.rest_t[n])
                tq = Q.prot(acc_q, t)
                acc_t = (acc_t[0] + tq[0], acc_t[1] + tq[1], acc_t[2] + tq[2])
                acc_q = Q.pmul(acc_q, tuple(float(v) for v in sk.rest_q[n]))
                if n in posed:
                    out.append((n, acc_t, acc_q))
                    acc_t, acc_q = (0.0, 0.0, 0.0), (0.0, 0.0, 0.0, 1.0)
            if acc_t != (0.0, 0.0, 0.0) or acc_q != (0.0, 0.0, 0.0, 1.0):
                out.append((None, acc_t, acc_q))
            return out

        self.trunk = steps(paths["left"][:common])
        self.limbs = {s: steps(paths[s][common:]) for s in SIDES}
        self.upper_t = {}
        for s, arm in self.arms.items():
            par = int(sk.parents[arm.upper])
            self.upper_t[s] = tuple(float(v) * float(world_scale[par]) for v in sk.rest_t[arm.upper])
        # the per-frame walk: the hips are never posed by the solver, so unless a caller poses
        # them their step is a constant start; a limb's trailing rest step folds into the
        # shoulder offset (S = p + R (t_n + q_n t_upper), parent rotation R q_n)
        self._hips = hips
        if self.trunk and self.trunk[0][0] == hips:
            self._fast_base = self._walk(self.base_pos, self.base_rot, self.trunk[:1], {})
            self._fast_trunk = self.trunk[1:]
        else:
            self._fast_base = (self.base_pos, self.base_rot)
            self._fast_trunk = self.trunk
        self._fast_limbs = {}
        for s in SIDES:
            st = self.limbs[s]
            if st and st[-1][0] is None:
                _n, t_n, q_n = st[-1]
                o = Q.prot(q_n, self.upper_t[s])
                self._fast_limbs[s] = (st[:-1], (t_n[0] + o[0], t_n[1] + o[1], t_n[2] + o[2]), q_n)
            else:
                self._fast_limbs[s] = (st, self.upper_t[s], None)

    @staticmethod
    def _walk(pos, rot, steps, deltas):
        """Carry (position, rotation) down precomputed steps; Hamilton products and rotations inlined."""
        px, py, pz = pos
        x, y, z, w = rot
        get = deltas.get
        for n, (vx, vy, vz), q in steps:
            # off = rot applied to the step's offset
            tx = 2.0 * (y * vz - z * vy)
            ty = 2.0 * (z * vx - x * vz)
            tz = 2.0 * (x * vy - y * vx)
            px += vx + w * tx + y * tz - z * ty
            py += vy + w * ty + z * tx - x * tz
            pz += vz + w * tz + x * ty - y * tx
            d = get(n) if n is not None else None
            bx, by, bz, bw = pmul(q, d) if d is not None else q
            x, y, z, w = (w * bx + x * bw + y * bz - z * by,
                          w * by - x * bz + y * bw + z * bx,
                          w * bz + x * by - y * bx + z * bw,
                          w * bw - x * bx - y * by - z * bz)
        return (px, py, pz), (x, y, z, w)

    def shoulders(self, deltas: dict) -> dict:
        """Per side: world position of the upper-arm joint and world rotation of its parent."""
        walk = self._walk
        out = {}
        if self._hips in deltas:
            pos, rot = walk(self.base_pos, self.base_rot, self.trunk, deltas)
            for s in SIDES:
                p, r = walk(pos, rot, self.limbs[s], deltas)
                off = Q.prot(r, self.upper_t[s])
                out[s] = ((p[0] + off[0], p[1] + off[1], p[2] + off[2]), r)
            return out
        pos, rot = walk(*self._fast_base, self._fast_trunk, deltas)
        for s in SIDES:
            steps, t_s, q_n = self._fast_limbs[s]
            p, r = walk(pos, rot, steps, deltas)
            off = Q.prot(r, t_s)
            out[s] = ((p[0] + off[0], p[1] + off[1], p[2] + off[2]), r if q_n is None else pmul(r, q_n))
        return out

    def shoulder(self, side: str, deltas: dict):
        return self.shoulders(deltas)[side]

    def solve(self, A: dict, anim: dict, hand_rot: dict | None = None, swivel: dict | None = None,
              spine_targets: dict | None = None, shoulder_targets: dict | None = None) -> tuple[dict, dict]:
        """Deltas for spine, clavicles and arms.

        ``A`` maps side -> world wrist target; ``anim`` holds the animator's own
        deltas (spine/head keys) that the extension composes with.  The spine and
        shoulders may look at other (staggered) targets than the arms.
        """
        out = dict(anim)
        if self.use_spine:
            sp = self.spine
            st = spine_targets or A
            vr, vl = sp.torso_vectors(st["right"], st["left"])
            ang = spine_angles(vr, vl, sp.L, sp.cfg)
            ang_sh = None
            if shoulder_targets is not None and shoulder_targets is not st:
                vr, vl = sp.torso_vectors(shoulder_targets["right"], shoulder_targets["left"])
                ang_sh = spine_angles(vr, vl, sp.L, sp.cfg)
            for n, q in sp.deltas_from_angles(ang, ang_shoulder=ang_sh).items():
                a = out.get(n)
                out[n] = pmul(a, q) if a is not None else q
        sols = {}
        sh = self.shoulders(out)
        for s in SIDES:
            arm = self.arms[s]
            S, P = sh[s]
            sol = arm.solve(S, P, A[s], swivel=None if not swivel else swivel.get(s),
                            hand_rot=None if not hand_rot else hand_rot.get(s))
            out[arm.upper] = sol.upper
            out[arm.lower] = sol.lower
            if sol.hand is not None:
                out[arm.hand] = sol.hand
            sols[s] = sol
        return out, sols


    def solve_frame(self, A: dict, anim: dict, hand_rot: dict, spine_targets: dict, shoulder_targets: dict) -> dict:
        """:meth:`solve` for the per-frame path: same deltas, default swivel, no diagnostics."""
        out = dict(anim)
        if self.use_spine:
            sp = self.spine
            vr, vl = sp.torso_vectors(spine_targets["right"], spine_targets["left"])
            ang = spine_angles(vr, vl, sp.L, sp.cfg)
            ang_sh = None
            if shoulder_targets is not spine_targets:
                ang_sh = sp.shoulder_angles(shoulder_targets["right"], shoulder_targets["left"])
            for n, q in sp.deltas_from_angles(ang, ang_shoulder=ang_sh).items():
                a = out.get(n)
                out[n] = pmul(a, q) if a is not None else q
        sh = self.shoulders(out)
        for s in SIDES:
            arm = self.arms[s]
            S, P = sh[s]
            du, dl, dh = arm.rotations(S, P, A[s], hand_rot[s])
            out[arm.upper] = du
            out[arm.lower] = dl
            if dh is not None:
                out[arm.hand] = dh
        return out


class Animator:
    """A clip bound to a skeleton: solved keys and per-frame evaluation."""

    def __init__(self, sk: Skeleton, clip: Clip, opts: AnimOptions | None = None):
        self.sk = sk
        self.clip = clip
        self.opts = opts or AnimOptions()
        self.roles = driven_roles(sk)
        self.nodes = [sk.roles[r] for r in self.roles]
        self.col = {n: k for k, n in enumerate(self.nodes)}
        self.solver = FrameSolver(sk, self.opts)
        self.hands = {s: HandRig(sk, s) for s in SIDES}
        self.offsets = joint_offsets(self.roles, self.opts.stagger)
        self.groups = [role_group(r) for r in self.roles]
        self.noise = NoiseField(sk, self.nodes, self.roles, self.opts.noise, clip.idle_sides())
        self.keys = self._solve_keys()
        K, J = len(self.keys), len(self.nodes)
        poses = np.tile([0.0, 0.0, 0.0, 1.0], (K, J, 1))
        for k, kp in enumerate(self.keys):
            for n, q in kp.deltas.items():
                if n in self.col:
                    poses[k, self.col[n]] = q
        rate = np.array([1.0 - self.opts.handshape_lead if g == "fingers" else 1.0 for g in self.groups])
        antic = [k.anticipate or self.opts.anticipation for k in clip.keys]
        follow = [k.follow or self.opts.follow_through for k in clip.keys]
        kind = "ease" if self.opts.interpolation == "ik" else self.opts.interpolation
        times = [k.t for k in clip.keys]
        holds = [k.hold for k in clip.keys]
        self.track = PoseTrack(times, holds, poses, kind, rate, antic, follow)
        clocks = sorted({(float(o), float(r)) for o, r in zip(self.offsets, rate)})
        self._clock_off = [c[0] for c in clocks]
        self._clock_rate = [c[1] for c in clocks]
        self._clock_of = np.array([clocks.index((float(o), float(r))) for o, r in zip(self.offsets, rate)])
        self.anim_track = None
        if self.opts.interpolation == "ik":
            self._init_ik_mode(times, holds, kind, rate)
        self.morph_names = sorted({m for k in clip.keys for m in (k.morphs or {})})
        self.morph_values = np.zeros((K, len(self.morph_names)))
        last = np.zeros(len(self.morph_names))
        for k, key in enumerate(clip.keys):
            for m, v in (key.morphs or {}).items():
                last[self.morph_names.index(m)] = v
            self.morph_values[k] = last

    # ------------------------------------------------------------ key solving
    def _target(self, hk: HandKey) -> np.ndarray:
        try:
            return self.sk.landmark_world(hk.at, hk.offset)
        except KeyError:
            raise ValueError(f"unknown landmark {hk.at!r}; known: {', '.join(self.sk.landmarks)}") from None

    def _hand_rot(self, side: str, hk: HandKey):
        if hk.fingers is None and hk.palm is None:
            return None
        hr = self.hands[side]
        hand = self.sk.roles[f"{side}Hand"]
        d_rest, n_rest = hr.d, hr.n
        fingers = self.sk.from_torso(_dir(hk.fingers)) if hk.fingers is not None else None
        palm = self.sk.from_torso(_dir(hk.palm)) if hk.palm is not None else None
        if fingers is None:  # palm only: keep the fingers as close to rest-carried as possible
            fingers = np.cross(palm, np.cross(d_rest, palm))
            if np.linalg.norm(fingers) < 1e-6:
                fingers = self.sk.torso[:, 2]
        if palm is None:
            palm = n_rest - np.dot(n_rest, fingers) * fingers
        fingers = fingers / np.linalg.norm(fingers)
        palm = palm - np.dot(palm, fingers) * fingers
        if np.linalg.norm(palm) < 1e-6:
            palm = np.cross(fingers, self.sk.torso[:, 0])
        palm = palm / np.linalg.norm(palm)
        q = _q_from_frames(tuple(d_rest), tuple(n_rest), tuple(fingers), tuple(palm))
        return Q.pmul(q, tuple(float(v) for v in self.sk.world_q[hand]))

    def _effector_node_offset(self, side: str, eff: str):
        r = self.sk.roles
        if eff == "wrist":
            return []
        if eff == "palm":
            return [r.get(f"{side}MiddleProximal"), r[f"{side}Hand"]]
        name = {"index_tip": "Index", "middle_tip": "Middle", "thumb_tip": "Thumb"}[eff]
        return [r.get(f"{side}{name}Distal"), r.get(f"{side}{name}Intermediate")]

    def _effector_pos(self, side: str, eff: str, deltas: dict) -> np.ndarray:
        hand = self.sk.roles[f"{side}Hand"]
        nodes = self._effector_node_offset(side, eff)
        if not nodes or nodes[0] is None:
            return self.sk.fk_positions(deltas, [hand])[0]
        p = self.sk.fk_positions(deltas, [n for n in nodes if n is not None])
        if eff == "palm":
            return 0.5 * (p[0] + p[1])
        # fingertip: extend the distal bone by its own length (joints sit at bone roots)
        return p[0] + (p[0] - p[1]) * 0.9

    def _solve_keys(self) -> list[KeyPose]:
        out: list[KeyPose] = []
        prev: dict[str, HandKey] = {}
        shape = {s: None for s in SIDES}
        for key in self.clip.keys:
            hks = {}
            for s in SIDES:
                hk = getattr(key, s) or prev.get(s) or HandKey(at="space", offset=(0.14 if s == "right" else -0.14, 0.0, -0.08), shape="relaxed")
                prev[s] = hk
                hks[s] = hk
                if hk.shape is not None:
                    shape[s] = hk.shape
            anim = self._anim_deltas(key)
            targets = {s: self._target(hks[s]) for s in SIDES}
            hand_rot = {s: self._hand_rot(s, hks[s]) for s in SIDES}
            fingers = {}
            for s in SIDES:
                fingers.update(self.hands[s].deltas(shape[s]))
            swivel = {s: None if hks[s].swivel is None else hks[s].swivel * D2R for s in SIDES}
            wrist_t = {s: targets[s].copy() for s in SIDES}
            deltas: dict = {}
            err = {}
            sols = {}
            for _it in range(8):
                A = {s: tuple(float(v) for v in wrist_t[s]) for s in SIDES}
                # the extension looks at where the hands go (the articulator targets)
                spine_t = {s: tuple(float(v) for v in targets[s]) for s in SIDES}
                deltas, sols = self.solver.solve(A, anim, hand_rot, swivel, spine_targets=spine_t)
                deltas.update(fingers)
                deltas = {n: np.asarray(q, dtype=np.float64) for n, q in deltas.items()}
                done = True
                for s in SIDES:
                    eff = self._effector_pos(s, hks[s].effector, deltas)
                    resid = targets[s] - eff
                    err[s] = float(np.linalg.norm(resid))
                    if err[s] > 1e-7 and hks[s].effector != "wrist":
                        wrist_t[s] = wrist_t[s] + resid
                        done = False
                if done:
                    break
            out.append(KeyPose(deltas, targets, {s: np.asarray(sols[s].wrist) for s in SIDES}, hand_rot, err,
                               {s: bool(sols[s].reached) for s in SIDES}, dict(key.morphs or {})))
        return out

    def _anim_deltas(self, key: Key) -> dict:
        """The animator's own spine, head and gaze keys as local deltas (tuples)."""
        sk = self.sk
        out = {}
        if key.spine:
            chain = sk.spine_chain()
            n = len(chain)
            f, la, tw = (key.spine.get(k, 0.0) * D2R for k in ("flex", "lateral", "twist"))
            for node in chain:  # the animator's spine key is spread evenly
                q = euler_xyz_quat(-f / n, la / n, tw / n)  # flex > 0 = bend forward for authors
                out[node] = tuple(float(v) for v in sk.torso_delta(node, np.array(q)))
        if key.head:
            nod, tilt, turn = (key.head.get(k, 0.0) * D2R for k in ("nod", "tilt", "turn"))
            parts = [(r, w) for r, w in (("neck", 0.4), ("head", 0.6)) if sk.has(r)]
            tot = sum(w for _, w in parts) or 1.0
            for r, w in parts:
                w /= tot
                q = euler_xyz_quat(-nod * w, tilt * w, turn * w)
                out[sk.roles[r]] = tuple(float(v) for v in sk.torso_delta(sk.roles[r], np.array(q)))
        if key.eyes:
            up, right = (key.eyes.get(k, 0.0) * D2R for k in ("up", "right"))
            for s in SIDES:
                if sk.has(f"{s}Eye"):
                    node = sk.roles[f"{s}Eye"]
                    q = euler_xyz_quat(up, 0.0, -right)
                    out[node] = tuple(float(v) for v in sk.torso_delta(node, np.array(q)))
        return out

    # ------------------------------------------------------------ per-frame IK mode
    def _init_ik_mode(self, times, holds, kind, rate):
        K, J = len(self.keys), len(self.nodes)
        anim = np.tile([0.0, 0.0, 0.0, 1.0], (K, J, 1))
        for k, key in enumerate(self.clip.keys):
            d = self._anim_deltas(key)
            for s in SIDES:
                d.update({n: tuple(q) for n, q in self.hands[s].deltas(None).items()})
            for n, q in d.items():
                if n in self.col:
                    anim[k, self.col[n]] = q
            for n in self.nodes:  # fingers from the solved poses (handshapes)
                g = self.groups[self.col[n]]
                if g == "fingers":
                    anim[k, self.col[n]] = self.keys[k].deltas.get(n, (0, 0, 0, 1))
        self.anim_track = PoseTrack(times, holds, anim, kind, rate)
        self.target_values = [[float(v) for s in SIDES for v in kp.wrist_targets[s]] for kp in self.keys]  # K x 6
        hr = []
        for kp in self.keys:
            row = []
            for i, s in enumerate(SIDES):
                # keys without an orientation use the hand's solved world rotation, so the
                # per-frame path always has one and never snaps back to the rest rotation
                q = kp.hand_rot[s]
                if q is None:
                    q = chain_world(self.sk, kp.deltas, self.sk.roles[f"{s}Hand"])[1]
                q = np.asarray(q, dtype=np.float64)
                if hr and np.dot(q, hr[-1][i]) < 0:
                    q = -q
                row.append(q)
            hr.append(row)
        self.hand_rot_values = [[float(v) for row_s in row for v in row_s] for row in hr]  # K x 8
        chain = set(self.sk.spine_chain())
        self._spine_cols = [(k, n) for k, n in enumerate(self.nodes) if n in chain]
        # per-frame constants: the arm clock's targets and hand rotations in one row per key,
        # the stagger offsets in seconds, the spine rows to read back from the base pose
        self._ik_rows = [tv + hv for tv, hv in zip(self.target_values, self.hand_rot_values)]
        st = self.opts.stagger
        fps = st.reference_fps
        self._ik_dt = (st.arm / fps if st.enabled else 0.0, st.spine_middle / fps, st.shoulder / fps, st.enabled)
        self._spine_rows = np.array([k for k, _ in self._spine_cols], dtype=np.intp)
        self._spine_nodes = [n for _, n in self._spine_cols]
        self._scatter_cache: dict = {}

    def _targets_at(self, t: float) -> dict:
        t = float(t)
        v = self.track.eval_values(self.target_values, t)
        return {"left": (v[0], v[1], v[2]), "right": (v[3], v[4], v[5])}

    def pose_ik(self, t: float) -> np.ndarray:
        """Per-frame IK: Cartesian target interpolation, spine + IK solved every frame."""
        # frame times usually come from np.arange / np.linspace: a numpy scalar would turn every
        # float of the solve into a numpy scalar, each operation about ten times slower
        t = float(t)
        arm_dt, spine_dt, sh_dt, staggered = self._ik_dt
        # wrist targets and hand rotations share the arm's clock: one lookup, one row
        k, k1, a = self.track.alpha_scalar(t + arm_dt)
        v = [x + a * (y - x) for x, y in zip(self._ik_rows[k], self._ik_rows[k1])]
        A = {"left": (v[0], v[1], v[2]), "right": (v[3], v[4], v[5])}
        if staggered:
            alpha, rows = self.track.alpha_scalar, self.target_values
            k, k1, a = alpha(t + spine_dt)
            r0, r1 = rows[k], rows[k1]
            v0 = [x + a * (y - x) for x, y in zip(r0, r1)]
            k, k1, a = alpha(t + sh_dt)
            r0, r1 = rows[k], rows[k1]
            v1 = [x + a * (y - x) for x, y in zip(r0, r1)]
            spine_A = {"left": (v0[0], v0[1], v0[2]), "right": (v0[3], v0[4], v0[5])}
            sh_A = {"left": (v1[0], v1[1], v1[2]), "right": (v1[3], v1[4], v1[5])}
        else:
            spine_A = sh_A = A
        hand_rot = {}
        for s, i in (("left", 6), ("right", 10)):
            qx, qy, qz, qw = v[i], v[i + 1], v[i + 2], v[i + 3]
            n = math.sqrt(qx * qx + qy * qy + qz * qz + qw * qw)
            hand_rot[s] = (qx / n, qy / n, qz / n, qw / n)
        noisy = self.noise.active
        # with noise on, the blend stays unnormalised: the noise product normalises every row
        base = self.anim_track.eval_groups(t, self._clock_off, self._clock_rate, self._clock_of, normalize=not noisy)
        anim = {}
        for n, (qx, qy, qz, qw) in zip(self._spine_nodes, base.take(self._spine_rows, axis=0).tolist()):
            if noisy:
                m = math.sqrt(qx * qx + qy * qy + qz * qz + qw * qw)
                qx, qy, qz, qw = qx / m, qy / m, qz / m, qw / m
            anim[n] = (qx, qy, qz, qw)
        deltas = self.solver.solve_frame(A, anim, hand_rot, spine_A, sh_A)
        # scatter the solved joints into the base pose (flat indices cached per key order)
        order = tuple(deltas)
        flat = self._scatter_cache.get(order)
        if flat is None:
            col = self.col
            keep = [n in col for n in order]
            idx = np.array([4 * col[n] + c for n, ok in zip(order, keep) if ok for c in range(4)], dtype=np.intp)
            flat = self._scatter_cache[order] = (idx, keep if not all(keep) else None)
        idx, keep = flat
        qs = deltas.values() if keep is None else [q for q, ok in zip(deltas.values(), keep) if ok]
        base.reshape(-1).put(idx, np.fromiter(chain_from(qs), np.float64, len(idx)))
        return self._add_noise(base, t)

    # ------------------------------------------------------------ playback
    def _add_noise(self, q: np.ndarray, t: float) -> np.ndarray:
        if not self.noise.active:
            return q
        return self.noise.apply(q, t)

    def pose(self, t: float) -> np.ndarray:
        """Local deltas ``(J, 4)`` of the driven joints at time ``t`` seconds."""
        if self.opts.interpolation == "ik":
            return self.pose_ik(t)
        t = float(t)
        if not self.noise.active:
            return self.track.eval_groups(t, self._clock_off, self._clock_rate, self._clock_of)
        return self.noise.apply(self.track.eval_groups(t, self._clock_off, self._clock_rate, self._clock_of, normalize=False), t)

    def deltas(self, t: float) -> dict[int, np.ndarray]:
        q = self.pose(t)
        return {n: q[k] for k, n in enumerate(self.nodes)}

    def local_overrides(self, t: float) -> dict[int, np.ndarray]:
        """Local 4x4 matrices of the driven nodes at time ``t`` (for rendering/skinning)."""
        return self.sk.local_matrices(self.deltas(t))

    def morphs(self, t: float) -> dict[str, float]:
        if not self.morph_names:
            return {}
        fps = self.opts.stagger.reference_fps
        lead = self.opts.stagger.head / fps if self.opts.stagger.enabled else 0.0
        v = self.track.eval_values(self.morph_values, t + lead)
        return {m: float(x) for m, x in zip(self.morph_names, v)}

    @property
    def duration(self) -> float:
        return self.clip.duration + 0.3  # let the stagger and follow-through settle

    def key_errors(self) -> list[dict]:
        return [kp.error for kp in self.keys]


def frame_times(duration: float, fps: float) -> np.ndarray:
    n = max(1, int(math.floor(duration * fps + 1e-9)) + 1)
    return np.arange(n) / fps


__all__ = ["AnimOptions", "Animator", "FrameSolver", "frame_times", "ease"]
