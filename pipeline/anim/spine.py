"""Automatic spine bend, twist and shoulder motion from the arm targets (§3.1-3.3).

The extension runs *before* the arm IK: it turns the two wrist targets into
spine and clavicle rotations, which move the shoulders; the IK then solves each
arm from its moved shoulder.  All formulas are the paper's, in torso coordinates
(x to the avatar's right, y forward, z up), with ``S`` the *neutral* (rest)
shoulder positions:

* ``V_R = A_R - S_R``, ``V_L = A_L - S_L``, ``V_reach = (V_R + V_L) / 2``
* ``theta_bend = c0 * smoothstep(|V_reach| / L_arm)`` about ``normalize(Z x V_reach)``
* ``V_twist = <V_R.x + V_L.x, V_R.y - V_L.y, 0>``,
  ``theta_twist = c1 * smoothstep(V_w . V_twist / (2 L_arm))`` about +z
* ``theta_raise = c2 * smoothstep(V.z / L_arm)``, ``theta_forward = c3 * smoothstep(V.y / L_arm)``
  per side (the paper's printed formula has ``V.x`` for the raise; its text says the
  raise follows the up/down (z) displacement and the forward motion the y one,
  which is what is implemented)
* the bend (as Euler flexion / lateral bend) and the twist are spread over the
  lower, middle and upper spine joints with weights that each sum to 1.

``smoothstep(x) = 3x^2 - 2x^3`` with ``x`` clamped to [0, 1].  The twist is
signed (a reach to the left twists the other way from a reach to the right), so
it uses the odd extension ``sign(x) * smoothstep(|x|)``; without it mirroring
could not flip the twist.  ``V_reach = 0`` (hands at the shoulders) gives no
bend, and a reach straight up or down gives none either (the axis ``Z x V`` is
undefined there); the bend fades out within ``vertical_fade`` of vertical so the
axis never flips abruptly.

Sign conventions of the outputs: ``twist > 0`` turns the torso to the avatar's
left (counter-clockwise seen from above, the right shoulder comes forward), so
``V_w`` has a negative x and a positive y weight: both a hand moving to the right
(+x) and the left hand reaching forward turn the torso to the right.
"""

from __future__ import annotations

import math
from typing import Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, model_validator

from pipeline.anim.quat import q_to_matrix

SPINE_CONFIG_VERSION = "spine-1"


class SpineConfig(BaseModel):
    """Coefficients of the spine and shoulder extension (one versioned set).

    Angles are degrees.  Weights are (lower, middle, upper) spine joints, i.e. VRM
    ``spine``, ``chest``, ``upperChest`` (MakeHuman ``spine04``, ``spine02``,
    ``spine01``); rigs with two spine joints merge middle and upper.
    """

    model_config = ConfigDict(extra="forbid")
    version: Literal["spine-1"] = Field(SPINE_CONFIG_VERSION, description="config version; bump when a default changes")
    c0: float = Field(10.0, description="c0: maximum torso bend, degrees (default 10)")
    c1: float = Field(14.0, description="c1: maximum torso twist, degrees (default 14)")
    c2: float = Field(8.0, description="c2: maximum shoulder (clavicle) raise, degrees (default 8)")
    c3: float = Field(10.0, description="c3: maximum shoulder forward (protraction) angle, degrees (default 10)")
    twist_weights_xy: tuple[float, float] = Field(
        (-1.0, 1.0), description="V_w = <X_w, Y_w>: lateral and distal contributions to the twist (default (-1, 1))")
    bend_weights: tuple[float, float, float] = Field(
        (0.40, 0.35, 0.25), description="share of the bend per lower/middle/upper spine joint; lumbar flexes most (default 0.40, 0.35, 0.25)")
    twist_weights: tuple[float, float, float] = Field(
        (0.15, 0.35, 0.50), description="share of the twist per lower/middle/upper joint; the thoracic spine rotates most (default 0.15, 0.35, 0.50)")
    vertical_fade: float = Field(
        0.1, ge=0.0, le=1.0, description="the bend fades out when the horizontal part of V_reach is below this fraction of |V_reach| (default 0.1, about 6 degrees from vertical)")

    @model_validator(mode="after")
    def _weights_sum_to_one(self):
        for name in ("bend_weights", "twist_weights"):
            w = getattr(self, name)
            if abs(sum(w) - 1.0) > 1e-6 or min(w) < 0:
                raise ValueError(f"{name} must be non-negative and sum to 1, got {w}")
        return self


def smoothstep(x: float) -> float:
    """``3x^2 - 2x^3`` with ``x`` clamped to [0, 1] (Wyvill et al. 1986)."""
    x = 0.0 if x < 0.0 else 1.0 if x > 1.0 else x
    return x * x * (3.0 - 2.0 * x)


def smoothstep_odd(x: float) -> float:
    """Odd extension ``sign(x) * smoothstep(|x|)`` for signed quantities (the twist)."""
    return smoothstep(x) if x >= 0 else -smoothstep(-x)


def spine_angles(vr, vl, L: float, cfg: SpineConfig):
    """Torso bend (as Euler XYZ), twist and per-side shoulder angles, radians.

    Parameters
    ----------
    vr, vl : 3-sequences
        ``V_R = A_R - S_R`` and ``V_L = A_L - S_L`` in torso coordinates.
    L : float
        Arm length L_arm, same units.

    Returns
    -------
    tuple
        ``(flex, lateral, bend_z, twist, raise_R, fwd_R, raise_L, fwd_L)``: the bend
        rotation as ``Rx(flex) Ry(lateral) Rz(bend_z)`` (flex < 0 bends forward,
        lateral > 0 bends to the right), the twist about +z, and the shoulder raise
        and forward angles (>= 0).
    """
    d2r = math.pi / 180.0
    vx = 0.5 * (vr[0] + vl[0])
    vy = 0.5 * (vr[1] + vl[1])
    vz = 0.5 * (vr[2] + vl[2])
    mag = math.sqrt(vx * vx + vy * vy + vz * vz)
    h = math.hypot(vx, vy)
    flex = lat = bz = 0.0
    if h > 1e-12 and L > 0:
        theta = cfg.c0 * d2r * smoothstep(mag / L)
        if cfg.vertical_fade > 0 and h < cfg.vertical_fade * mag:
            theta *= smoothstep(h / (cfg.vertical_fade * mag))
        kx, ky = -vy / h, vx / h  # Z x V_reach, normalised
        c, s = math.cos(theta), math.sin(theta)
        oc = 1.0 - c
        # Rodrigues elements of the rotation about (kx, ky, 0), then Shoemake's XYZ extraction
        m00 = c + oc * kx * kx
        m01 = oc * kx * ky
        m02 = s * ky
        m12 = -s * kx
        m22 = c
        lat = math.asin(max(-1.0, min(1.0, m02)))
        flex = math.atan2(-m12, m22)
        bz = math.atan2(-m01, m00)
    twist = 0.0
    if L > 0:
        tx = vr[0] + vl[0]
        ty = vr[1] - vl[1]
        xw, yw = cfg.twist_weights_xy
        twist = cfg.c1 * d2r * smoothstep_odd((xw * tx + yw * ty) / (2.0 * L))
        rr = cfg.c2 * d2r * smoothstep(vr[2] / L)
        fr = cfg.c3 * d2r * smoothstep(vr[1] / L)
        rl = cfg.c2 * d2r * smoothstep(vl[2] / L)
        fl = cfg.c3 * d2r * smoothstep(vl[1] / L)
    else:
        rr = fr = rl = fl = 0.0
    return (flex, lat, bz, twist, rr, fr, rl, fl)


def euler_xyz_quat(a: float, b: float, c: float):
    """Quaternion of ``Rx(a) Ry(b) Rz(c)`` (plain floats)."""
    ca, sa = math.cos(0.5 * a), math.sin(0.5 * a)
    cb, sb = math.cos(0.5 * b), math.sin(0.5 * b)
    cc, sc = math.cos(0.5 * c), math.sin(0.5 * c)
    # qx * qy
    x, y, z, w = sa * cb, ca * sb, sa * sb, ca * cb
    # (qx qy) * qz
    return (x * cc + y * sc, y * cc - x * sc, w * sc + z * cc, w * cc - z * sc)


def spread_weights(n_joints: int, w: tuple[float, float, float]) -> tuple[float, ...]:
    """Weights for a rig with fewer than three spine joints (middle and upper merge)."""
    if n_joints >= 3:
        return tuple(w[:3])
    if n_joints == 2:
        return (w[0], w[1] + w[2])
    return (1.0,) if n_joints == 1 else ()


class SpineSolver:
    """Precomputed spine/clavicle joints of a skeleton; turns targets into local deltas.

    ``deltas(A_R, A_L)`` takes world wrist targets and returns ``{node: quat}``
    (local deltas relative to rest) for the spine joints and both clavicles.
    """

    def __init__(self, sk, cfg: SpineConfig | None = None):
        self.cfg = cfg or SpineConfig()
        self.L = sk.arm_length
        self.chain = sk.spine_chain()
        self.wb = spread_weights(len(self.chain), self.cfg.bend_weights)
        self.wt = spread_weights(len(self.chain), self.cfg.twist_weights)
        self.P = {n: tuple(float(v) for v in sk.torso_frame_q(n)) for n in self.chain}
        self.clav = {s: sk.roles.get(f"{s}Shoulder") for s in ("right", "left")}
        for n in self.clav.values():
            if n is not None:
                self.P[n] = tuple(float(v) for v in sk.torso_frame_q(n))
        # conjugating a quaternion (v, w) by unit P is rotating v by P's matrix: keep the
        # matrices as 9-tuples so a frame does 9 multiplies instead of two Hamilton products
        self.R = {}
        for n, q in self.P.items():
            m = q_to_matrix(np.array(q))
            self.R[n] = tuple(float(v) for v in m.ravel())
        self._spine_w = [(n, wb, wt, self.R[n]) for n, wb, wt in zip(self.chain, self.wb, self.wt)]
        self._clav_w = [(self.clav[side], sgn, self.R[self.clav[side]]) for side, sgn in (("right", 1.0), ("left", -1.0))
                        if self.clav[side] is not None]
        self.S_R = tuple(float(v) for v in sk.rest_pos("rightUpperArm"))
        self.S_L = tuple(float(v) for v in sk.rest_pos("leftUpperArm"))
        d2r = math.pi / 180.0
        self._c23 = (self.cfg.c2 * d2r, self.cfg.c3 * d2r)
        T = sk.torso
        self.T = tuple(tuple(float(T[i, j]) for i in range(3)) for j in range(3))  # rows: torso axes in world

    def torso_vectors(self, A_R, A_L):
        """``V_R``, ``V_L`` in torso coordinates from world targets."""
        (x0, x1, x2), (y0, y1, y2), (z0, z1, z2) = self.T
        r = (A_R[0] - self.S_R[0], A_R[1] - self.S_R[1], A_R[2] - self.S_R[2])
        l_ = (A_L[0] - self.S_L[0], A_L[1] - self.S_L[1], A_L[2] - self.S_L[2])
        vr = (x0 * r[0] + x1 * r[1] + x2 * r[2], y0 * r[0] + y1 * r[1] + y2 * r[2], z0 * r[0] + z1 * r[1] + z2 * r[2])
        vl = (x0 * l_[0] + x1 * l_[1] + x2 * l_[2], y0 * l_[0] + y1 * l_[1] + y2 * l_[2], z0 * l_[0] + z1 * l_[1] + z2 * l_[2])
        return vr, vl

    def shoulder_angles(self, A_R, A_L):
        """Only the shoulder part of :func:`spine_angles` (same arithmetic), as its 8-tuple layout.

        The per-frame path evaluates the shoulders on their own staggered clock; the
        bend and twist of that second evaluation would be thrown away.
        """
        L = self.L
        if not L > 0:
            return (0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
        (_x0, _x1, _x2), (y0, y1, y2), (z0, z1, z2) = self.T
        S_R, S_L = self.S_R, self.S_L
        r0, r1, r2 = A_R[0] - S_R[0], A_R[1] - S_R[1], A_R[2] - S_R[2]
        l0, l1, l2 = A_L[0] - S_L[0], A_L[1] - S_L[1], A_L[2] - S_L[2]
        c2r, c3r = self._c23
        out = []
        for x, c in (((z0 * r0 + z1 * r1 + z2 * r2) / L, c2r), ((y0 * r0 + y1 * r1 + y2 * r2) / L, c3r),
                     ((z0 * l0 + z1 * l1 + z2 * l2) / L, c2r), ((y0 * l0 + y1 * l1 + y2 * l2) / L, c3r)):
            x = 0.0 if x < 0.0 else 1.0 if x > 1.0 else x
            out.append(c * (x * x * (3.0 - 2.0 * x)))
        return (0.0, 0.0, 0.0, 0.0, out[0], out[1], out[2], out[3])

    def deltas_from_angles(self, ang, scale_spine: float = 1.0, scale_shoulder: float = 1.0, ang_shoulder=None) -> dict:
        """Local deltas from :func:`spine_angles` output (shoulders from ``ang_shoulder`` if given)."""
        flex, lat, bz, twist, rr, fr, rl, fl = ang
        if ang_shoulder is not None:
            rr, fr, rl, fl = ang_shoulder[4:]
        out = {}
        k = scale_spine
        for n, wb, wt, (r0, r1, r2, r3, r4, r5, r6, r7, r8) in self._spine_w:
            x, y, z, w = euler_xyz_quat(k * wb * flex, k * wb * lat, k * (wb * bz + wt * twist))
            out[n] = (r0 * x + r1 * y + r2 * z, r3 * x + r4 * y + r5 * z, r6 * x + r7 * y + r8 * z, w)
        k = scale_shoulder
        # right clavicle: raise about -y, forward about +z; the left mirrors both
        for n, sgn, (r0, r1, r2, r3, r4, r5, r6, r7, r8) in self._clav_w:
            ra, fa = (rr, fr) if sgn > 0 else (rl, fl)
            x, y, z, w = euler_xyz_quat(0.0, -sgn * k * ra, sgn * k * fa)
            out[n] = (r0 * x + r1 * y + r2 * z, r3 * x + r4 * y + r5 * z, r6 * x + r7 * y + r8 * z, w)
        return out

    def deltas(self, A_R, A_L, scale_spine: float = 1.0, scale_shoulder: float = 1.0) -> dict:
        vr, vl = self.torso_vectors(A_R, A_L)
        return self.deltas_from_angles(spine_angles(vr, vl, self.L, self.cfg), scale_spine, scale_shoulder)
