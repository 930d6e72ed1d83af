"""Analytic two-bone arm IK: shoulder -> elbow -> wrist, with an elbow swivel angle.

The arm is solved in closed form (Tolani, Goswami and Badler 2000): the elbow
flexion follows from the shoulder-target distance alone (law of cosines about a
hinge axis fixed in the forearm), and the remaining freedom, the elbow's position
on the circle around the shoulder-wrist axis, is the *swivel angle* (or a pole
vector).  That is O(1), exact and deterministic, which §4 of the paper relies on.

Conventions
-----------
* Swivel 0 puts the elbow towards ``elbow_ref`` (torso axes: down and a little
  back) projected off the shoulder-wrist axis; positive swivel turns the elbow
  *outward* (away from the body) on either side, so left/right are mirror images.
* Targets nearer than ``| |a| - |b| |`` or farther than ``|a| + |b|`` are clamped;
  a soft zone of ``soft * (|a| + |b|)`` below full extension eases the approach to
  a straight arm (no velocity pop as the elbow locks).  ``reached`` says whether
  the wrist lands on the target (within ``tol``).
* Bones may have twist joints between the IK joints (MakeHuman's ``upperarm02``,
  ``lowerarm02``): they keep their rest rotation and are folded into the constant
  rest offsets.

The solver works on plain float tuples (see :mod:`pipeline.anim.quat`): a single
arm is a few hundred flops, so numpy's per-call overhead would dominate.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from pipeline.anim.quat import pconj, pmul, prot, qconj, qmul, qrot

DEFAULT_SWIVEL_DEG = 20.0
DEFAULT_SOFT = 0.02
#: elbow reference direction in torso axes (x right, y forward, z up)
DEFAULT_ELBOW_REF = (0.0, -0.35, -1.0)


def _t(v):
    return tuple(float(x) for x in v)


def _sub(a, b):
    return (a[0] - b[0], a[1] - b[1], a[2] - b[2])


def _dot(a, b):
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def _cross(a, b):
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


def _norm(a):
    return math.sqrt(a[0] * a[0] + a[1] * a[1] + a[2] * a[2])


def _unit(a, fallback=(1.0, 0.0, 0.0)):
    n = _norm(a)
    if n < 1e-12:
        return fallback
    return (a[0] / n, a[1] / n, a[2] / n)


def _q_from_frames(e1, e2, f1, f2):
    """Rotation taking orthonormal pair (e1, e2) to (f1, f2): ``M = F E^T`` then Shepperd, plain floats."""
    e3 = _cross(e1, e2)
    f3 = _cross(f1, f2)
    m00 = f1[0] * e1[0] + f2[0] * e2[0] + f3[0] * e3[0]
    m01 = f1[0] * e1[1] + f2[0] * e2[1] + f3[0] * e3[1]
    m02 = f1[0] * e1[2] + f2[0] * e2[2] + f3[0] * e3[2]
    m10 = f1[1] * e1[0] + f2[1] * e2[0] + f3[1] * e3[0]
    m11 = f1[1] * e1[1] + f2[1] * e2[1] + f3[1] * e3[1]
    m12 = f1[1] * e1[2] + f2[1] * e2[2] + f3[1] * e3[2]
    m20 = f1[2] * e1[0] + f2[2] * e2[0] + f3[2] * e3[0]
    m21 = f1[2] * e1[1] + f2[2] * e2[1] + f3[2] * e3[1]
    m22 = f1[2] * e1[2] + f2[2] * e2[2] + f3[2] * e3[2]
    return mat3_to_quat(m00, m01, m02, m10, m11, m12, m20, m21, m22)


def mat3_to_quat(m00, m01, m02, m10, m11, m12, m20, m21, m22):
    """Unit quaternion of a rotation matrix given by its elements (Shepperd's method)."""
    tr = m00 + m11 + m22
    if tr > 0:
        s = math.sqrt(tr + 1.0) * 2
        q = ((m21 - m12) / s, (m02 - m20) / s, (m10 - m01) / s, 0.25 * s)
    elif m00 > m11 and m00 > m22:
        s = math.sqrt(1.0 + m00 - m11 - m22) * 2
        q = (0.25 * s, (m01 + m10) / s, (m02 + m20) / s, (m21 - m12) / s)
    elif m11 > m22:
        s = math.sqrt(1.0 + m11 - m00 - m22) * 2
        q = ((m01 + m10) / s, 0.25 * s, (m12 + m21) / s, (m02 - m20) / s)
    else:
        s = math.sqrt(1.0 + m22 - m00 - m11) * 2
        q = ((m02 + m20) / s, (m12 + m21) / s, 0.25 * s, (m10 - m01) / s)
    n = math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
    return (q[0] / n, q[1] / n, q[2] / n, q[3] / n)


@dataclass(slots=True)
class ArmSolution:
    """Local rotation deltas (relative to rest) and diagnostics of one arm solve."""

    upper: tuple  # delta quaternion of the upper-arm joint
    lower: tuple  # delta quaternion of the forearm joint
    hand: tuple | None  # delta of the hand joint when an orientation was asked for
    elbow: tuple  # world position of the elbow
    wrist: tuple  # world position of the wrist
    reached: bool
    error: float  # |wrist - target|, world units
    distance: float  # |target - shoulder| / (|a| + |b|)


class ArmIK:
    """Precomputed two-bone chain of one arm of a :class:`~pipeline.anim.skeleton.Skeleton`.

    Parameters
    ----------
    sk : Skeleton
    side : "left" | "right"
    swivel_deg : float
        Default swivel angle, degrees, positive = elbow out (default 20).
    soft : float
        Soft zone as a fraction of the arm length (default 0.02; 0 disables).
    """

    def __init__(self, sk, side: str, swivel_deg: float = DEFAULT_SWIVEL_DEG, soft: float = DEFAULT_SOFT,
                 elbow_ref=DEFAULT_ELBOW_REF, tol: float = 1e-6):
        self.side = side
        self.sign = 1.0 if side == "left" else -1.0
        self.upper = sk.roles[f"{side}UpperArm"]
        self.lower = sk.roles[f"{side}LowerArm"]
        self.hand = sk.roles[f"{side}Hand"]
        self.parent = int(sk.parents[self.upper])
        self.swivel = math.radians(swivel_deg)
        self.soft = soft
        self.tol = tol
        W = sk.rest_world
        wq = sk.world_q
        S, E, H = W[self.upper, :3, 3], W[self.lower, :3, 3], W[self.hand, :3, 3]
        qu, ql = wq[self.upper], wq[self.lower]
        self.a_u = _t(qrot(qconj(qu), E - S))
        self.b_l = _t(qrot(qconj(ql), H - E))
        self.q_ul = _t(qmul(qconj(qu), ql))
        hp = int(sk.parents[self.hand])
        self.q_lhp = _t(qmul(qconj(ql), wq[hp]))  # lower -> hand's parent, at rest
        self.len_a = _norm(self.a_u)
        self.len_b = _norm(self.b_l)
        self.length = self.len_a + self.len_b
        # hinge axis in the forearm's rest frame: the rest bend plane when the rest
        # arm is bent forward enough, else "flex towards forward"
        up_dir = _unit(_t(E - S), _t(sk.torso[:, 2] * -1))
        fwd = _t(sk.torso[:, 1])
        hinge_w = _unit(_cross(up_dir, fwd), _t(sk.torso[:, 0]))
        if self.len_a > 1e-9 and self.len_b > 1e-9:
            bend = _cross(_unit(_t(E - S)), _unit(_t(H - E)))
            if _norm(bend) > 0.05 and _dot(bend, hinge_w) > 0:
                hinge_w = _unit(bend)
        self.n_l = prot(_t(qconj(ql)), hinge_w)
        self.n_u = prot(self.q_ul, self.n_l)
        self.b_u = prot(self.q_ul, self.b_l)
        self.rest_q_u = _t(sk.rest_q[self.upper])
        self.rest_q_h = _t(sk.rest_q[self.hand])
        self.parent_rest_q = _t(wq[self.parent]) if self.parent >= 0 else (0.0, 0.0, 0.0, 1.0)
        self.elbow_ref = _t(sk.from_torso(np.asarray(elbow_ref, dtype=np.float64)))
        self.side_dir = _t(sk.torso[:, 0] * (-self.sign))  # outward, world
        self._precompute()

    def _precompute(self):
        """Per-chain constants of the closed form, so a solve only does what depends on the target.

        The law-of-cosines terms depend on the rest bones and the hinge alone, and
        the elbow reference turns with ``P * conj(parent_rest_q)``, so both are
        folded here once instead of being re-derived every frame.
        """
        au, bu, n = self.a_u, self.b_u, self.n_u
        bn = _dot(bu, n)
        bperp = (bu[0] - bn * n[0], bu[1] - bn * n[1], bu[2] - bn * n[2])
        Pc = _dot(au, bperp)
        Qs = _dot(au, _cross(n, bperp))
        self._R0 = math.hypot(Pc, Qs)
        self._phi = math.atan2(Qs, Pc)
        self._Kc = _dot(au, n) * bn
        self._dmin = abs(self.len_a - self.len_b)
        pr = pconj(self.parent_rest_q)
        self._elbow_ref_p = prot(pr, self.elbow_ref)  # rotate by P after this = rotate by P * conj(rest)
        self._side_dir_p = prot(pr, self.side_dir)
        self._rest_q_u_c = pconj(self.rest_q_u)
        self._au_unit = _unit(au, (1.0, 0.0, 0.0))
        self._e2_eps = 1e-9 * max(self.length, 1e-9)
        # hand delta = conj(rest_h) conj(q_lhp) conj(ql) conj(q_ul) conj(Ru) hand_rot, where ql is a
        # rotation about the fixed hinge nl: conj(ql) = cos h + sin h (-nl, 0), so everything left of
        # conj(Ru) is cos h * K1 + sin h * K2 with constant K1, K2
        C1 = pmul(pconj(self.rest_q_h), pconj(self.q_lhp))
        nl = self.n_l
        C1n = pmul(C1, (-nl[0], -nl[1], -nl[2], 0.0))
        self._K1 = pmul(C1, pconj(self.q_ul))
        self._K2 = pmul(C1n, pconj(self.q_ul))
        # Rodrigues constants of the forearm turning about the hinge n: R bu = bu c + (n x bu) s + n (n.bu)(1 - c)
        self._nxb = _cross(n, bu)
        self._nnb = (n[0] * _dot(n, bu), n[1] * _dot(n, bu), n[2] * _dot(n, bu))
        self._swivel_cs = (self.swivel, math.cos(self.sign * self.swivel), math.sin(self.sign * self.swivel))

    # ------------------------------------------------------------------ solve
    def solve(self, S, P, T, swivel: float | None = None, pole=None, hand_rot=None, soft: float | None = None) -> ArmSolution:
        """Solve the arm for a wrist target.

        Parameters
        ----------
        S : 3-tuple
            World position of the upper-arm joint in the current pose.
        P : 4-tuple
            World rotation of the upper arm's parent in the current pose (carries
            spine and clavicle; the elbow reference turns with it).
        T : 3-tuple
            Wrist target, world.
        swivel : float, optional
            Swivel angle in radians (default: the chain's).
        pole : 3-tuple, optional
            World point the elbow should point towards (overrides swivel).
        hand_rot : 4-tuple, optional
            World rotation the hand joint should have.
        """
        du, ql, dh, Ru, w_u, d_raw = self._core(S, P, T, swivel, pole, hand_rot, soft)
        L = self.length
        el = prot(Ru, self.a_u)
        elbow = (S[0] + el[0], S[1] + el[1], S[2] + el[2])
        wv = prot(Ru, w_u)
        wrist = (S[0] + wv[0], S[1] + wv[1], S[2] + wv[2])
        ex, ey, ez = wrist[0] - T[0], wrist[1] - T[1], wrist[2] - T[2]
        err = math.sqrt(ex * ex + ey * ey + ez * ez)
        return ArmSolution(du, ql, dh, elbow, wrist, err <= self.tol * max(1.0, L), err, d_raw / L if L > 0 else math.inf)

    def rotations(self, S, P, T, hand_rot=None):
        """``(upper, lower, hand)`` deltas only, default swivel: :meth:`solve` without diagnostics (per frame)."""
        return self._core(S, P, T, None, None, hand_rot, None)[:3]

    def _core(self, S, P, T, swivel, pole, hand_rot, soft):
        a, b = self.len_a, self.len_b
        L = self.length
        vx, vy, vz = T[0] - S[0], T[1] - S[1], T[2] - S[2]
        d_raw = math.sqrt(vx * vx + vy * vy + vz * vz)
        soft = self.soft if soft is None else soft
        d = d_raw
        sz = soft * L
        if sz > 0 and d > L - sz:
            d = L - sz + sz * (1.0 - math.exp(-(d - (L - sz)) / sz))
        if d < self._dmin:
            d = self._dmin
        if d > L:
            d = L
        # --- elbow flexion delta about the hinge (law of cosines, general hinge)
        au, bu, n = self.a_u, self.b_u, self.n_u
        R0 = self._R0
        if R0 < 1e-12:
            delta = 0.0
        else:
            c = (0.5 * (d * d - a * a - b * b) - self._Kc) / R0
            delta = self._phi + math.acos(-1.0 if c < -1.0 else 1.0 if c > 1.0 else c)
            delta = math.atan2(math.sin(delta), math.cos(delta))
        nl = self.n_l
        h = 0.5 * delta
        sh = math.sin(h)
        ch = math.cos(h)
        ql = (nl[0] * sh, nl[1] * sh, nl[2] * sh, ch)
        # w_u = au + (bu turned by delta about n), Rodrigues with precomputed n x bu and n (n . bu)
        cd = 1.0 - 2.0 * sh * sh
        sd = 2.0 * sh * ch
        oc = 1.0 - cd
        nxb, nnb = self._nxb, self._nnb
        wu0 = au[0] + (bu[0] * cd + nxb[0] * sd + nnb[0] * oc)
        wu1 = au[1] + (bu[1] * cd + nxb[1] * sd + nnb[1] * oc)
        wu2 = au[2] + (bu[2] * cd + nxb[2] * sd + nnb[2] * oc)
        w_u = (wu0, wu1, wu2)
        # --- local frame: e1 along shoulder->wrist, e2 towards the elbow
        nw = math.sqrt(wu0 * wu0 + wu1 * wu1 + wu2 * wu2)
        e1 = (wu0 / nw, wu1 / nw, wu2 / nw) if nw >= 1e-12 else self._au_unit
        ad = au[0] * e1[0] + au[1] * e1[1] + au[2] * e1[2]
        e2 = (au[0] - ad * e1[0], au[1] - ad * e1[1], au[2] - ad * e1[2])
        ne = math.sqrt(e2[0] * e2[0] + e2[1] * e2[1] + e2[2] * e2[2])
        if ne < self._e2_eps:
            e2 = _cross(e1, n)
            ne = _norm(e2)
        if ne < 1e-12:
            e2 = _unit(_cross(e1, (0.0, 0.0, 1.0)), (0.0, 1.0, 0.0))
        else:
            e2 = (e2[0] / ne, e2[1] / ne, e2[2] / ne)
        # --- world frame: f1 towards the target, f2 the desired elbow direction
        if d_raw > 1e-12:
            f1 = (vx / d_raw, vy / d_raw, vz / d_raw)
        else:  # target at the shoulder: keep the current wrist direction
            f1 = _unit(prot(pmul(P, self.rest_q_u), w_u), (0.0, -1.0, 0.0))
        if pole is not None:
            r = _sub(pole, S)
            sw = 0.0
        else:
            r = prot(P, self._elbow_ref_p)
            sw = self.swivel if swivel is None else swivel
        rd = r[0] * f1[0] + r[1] * f1[1] + r[2] * f1[2]
        rp = (r[0] - rd * f1[0], r[1] - rd * f1[1], r[2] - rd * f1[2])
        nr = math.sqrt(rp[0] * rp[0] + rp[1] * rp[1] + rp[2] * rp[2])
        if nr < 1e-9:
            r = prot(P, self._side_dir_p)
            rd = _dot(r, f1)
            rp = (r[0] - rd * f1[0], r[1] - rd * f1[1], r[2] - rd * f1[2])
            nr = _norm(rp)
        if nr < 1e-12:
            rp = _unit(_cross(f1, (0.0, 0.0, 1.0)), (0.0, 1.0, 0.0))
        else:
            rp = (rp[0] / nr, rp[1] / nr, rp[2] / nr)
        if sw != 0.0:
            if sw == self._swivel_cs[0]:
                c, s = self._swivel_cs[1:]
            else:
                s_ang = self.sign * sw
                c, s = math.cos(s_ang), math.sin(s_ang)
            k0 = f1[1] * rp[2] - f1[2] * rp[1]
            k1 = f1[2] * rp[0] - f1[0] * rp[2]
            k2 = f1[0] * rp[1] - f1[1] * rp[0]
            rp = (rp[0] * c + k0 * s, rp[1] * c + k1 * s, rp[2] * c + k2 * s)
        Ru = _q_from_frames(e1, e2, f1, rp)  # world rotation of the upper arm
        du = pmul(self._rest_q_u_c, pmul(pconj(P), Ru))
        dh = None
        if hand_rot is not None:
            k1, k2 = self._K1, self._K2
            X = (ch * k1[0] + sh * k2[0], ch * k1[1] + sh * k2[1], ch * k1[2] + sh * k2[2], ch * k1[3] + sh * k2[3])
            dh = pmul(X, pmul(pconj(Ru), hand_rot))
        return du, ql, dh, Ru, w_u, d_raw


def chain_world(sk, deltas: dict, node: int):
    """World (position, rotation) of ``node`` for a pose, as float tuples (walks the ancestors)."""
    chain = []
    i = int(node)
    while i >= 0:
        chain.append(i)
        i = int(sk.parents[i])
    pos = (0.0, 0.0, 0.0)
    rot = (0.0, 0.0, 0.0, 1.0)
    scl = (1.0, 1.0, 1.0)
    for i in reversed(chain):
        q = _t(sk.rest_q[i])
        if i in deltas:
            q = pmul(q, _t(deltas[i]))
        t = sk.rest_t[i]
        ts = (scl[0] * float(t[0]), scl[1] * float(t[1]), scl[2] * float(t[2]))
        off = prot(rot, ts)
        pos = (pos[0] + off[0], pos[1] + off[1], pos[2] + off[2])
        rot = pmul(rot, q)
        s = sk.rest_s[i]
        scl = (scl[0] * float(s[0]), scl[1] * float(s[1]), scl[2] * float(s[2]))
    return pos, rot

