"""Seeded Perlin noise on held postures (§3.6).

A body never comes fully to rest, so every major joint gets a small, smooth
random rotation.  Following the paper's three guidelines: the amplitude falls
and the frequency rises towards distal joints, and joints that are not under
purposeful control (the weak arm in a one-handed sign) get a larger amplitude.
Values are tuned to sit just above the threshold of visibility.

Default amplitudes (degrees, per axis, the noise's peak) and frequencies (Hz):

============  =====  =====     ============  =====  =====
joint         amp    freq      joint         amp    freq
============  =====  =====     ============  =====  =====
hips          0.4    0.15      shoulder      0.6    0.30
spine         0.5    0.20      upperArm      0.6    0.35
chest         0.4    0.22      lowerArm      0.5    0.45
upperChest    0.4    0.25      hand          0.4    0.60
neck          0.5    0.30      fingers       0.3    0.80
head          0.5    0.35      eyes          0.0    -
============  =====  =====     ============  =====  =====

``idle_gain`` (default 2.5) multiplies the arm, hand and finger amplitudes of a
side the clip marks as not under control.  Noise is 1-D gradient (Perlin) noise
per joint axis with a seeded permutation and per-channel phase, so a seed gives
the same motion on every run and machine.
"""

from __future__ import annotations

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from pipeline.anim.quat import _QMUL, q_to_matrix

DEFAULT_AMP_DEG = {"hips": 0.4, "spine": 0.5, "chest": 0.4, "upperChest": 0.4, "neck": 0.5, "head": 0.5,
                   "Shoulder": 0.6, "UpperArm": 0.6, "LowerArm": 0.5, "Hand": 0.4, "finger": 0.3}
DEFAULT_FREQ_HZ = {"hips": 0.15, "spine": 0.20, "chest": 0.22, "upperChest": 0.25, "neck": 0.30, "head": 0.35,
                   "Shoulder": 0.30, "UpperArm": 0.35, "LowerArm": 0.45, "Hand": 0.60, "finger": 0.80}
FINGER_WORDS = ("Thumb", "Index", "Middle", "Ring", "Little")


class NoiseConfig(BaseModel):
    """Held-posture noise settings."""

    model_config = ConfigDict(extra="forbid")
    enabled: bool = Field(True, description="add noise at all (default on; the paper's control clips had it too)")
    seed: int = Field(7, description="noise seed (default 7)")
    gain: float = Field(1.0, ge=0, description="global amplitude multiplier (default 1)")
    idle_gain: float = Field(2.5, ge=0, description="amplitude multiplier for a side not under purposeful control (default 2.5)")
    amplitude_deg: dict[str, float] = Field(default_factory=lambda: dict(DEFAULT_AMP_DEG),
                                            description="peak amplitude per joint class, degrees (see module docs)")
    frequency_hz: dict[str, float] = Field(default_factory=lambda: dict(DEFAULT_FREQ_HZ),
                                           description="frequency per joint class, Hz (see module docs)")


def joint_class(role: str) -> str | None:
    if any(f in role for f in FINGER_WORDS):
        return "finger"
    if role in ("hips", "spine", "chest", "upperChest", "neck", "head"):
        return role
    for k in ("Shoulder", "UpperArm", "LowerArm", "Hand"):
        if role.endswith(k) and "Twist" not in role:
            return k
    return None


class Perlin1D:
    """Vectorised 1-D gradient noise with a seeded permutation; output in about [-1, 1]."""

    def __init__(self, seed: int):
        rng = np.random.default_rng(seed)
        perm = rng.permutation(256)
        self.perm = np.concatenate([perm, perm]).astype(np.int64)
        self.grad = rng.uniform(-1.0, 1.0, 256)
        # the gradients at a cell's two ends, looked up through the permutation once
        self.g0 = self.grad[self.perm[:256]]
        self.g1 = self.grad[self.perm[1:257]]

    def __call__(self, x: np.ndarray) -> np.ndarray:
        i0 = np.floor(x)
        f = x - i0
        i = i0.astype(np.int64) & 255
        g0 = self.grad[self.perm[i]]
        g1 = self.grad[self.perm[i + 1]]
        u = f * f * f * (f * (f * 6.0 - 15.0) + 10.0)
        n0 = g0 * f
        n1 = g1 * (f - 1.0)
        return 2.0 * (n0 + u * (n1 - n0))

    def half(self, x: np.ndarray) -> np.ndarray:
        """Half the noise (``__call__ / 2``, the same arithmetic) in place-updated temporaries.

        The per-frame path folds the factor 2 into its gains; numpy's cost here is
        per call, not per element, so this is written as few calls as possible.
        """
        i0 = np.floor(x)
        f = x - i0
        i = i0.astype(np.intp)
        g0 = self.g0.take(i, mode="wrap")  # wrap = i mod 256 = i & 255, one call fewer
        g1 = self.g1.take(i, mode="wrap")
        u = f * 6.0
        u -= 15.0
        u *= f
        u += 10.0
        u *= f
        u *= f
        u *= f
        g0 *= f  # n0
        f -= 1.0
        g1 *= f  # n1
        g1 -= g0
        g1 *= u
        g1 += g0
        return g1


class NoiseField:
    """Noise rotations for a fixed set of joints.

    Parameters
    ----------
    sk : Skeleton
    nodes, roles : lists
        The driven joints (node indices and their humanoid roles).
    cfg : NoiseConfig
    idle_sides : set of "left"/"right"
        Sides not under purposeful control (amplitude times ``idle_gain``).
    """

    def __init__(self, sk, nodes: list[int], roles: list[str], cfg: NoiseConfig, idle_sides=()):
        self.cfg = cfg
        amp = np.zeros(len(nodes))
        freq = np.ones(len(nodes))
        for k, r in enumerate(roles):
            c = joint_class(r)
            if c is None or not cfg.enabled:
                continue
            a = cfg.amplitude_deg.get(c, 0.0) * cfg.gain
            if any(r.startswith(s) for s in idle_sides) and c in ("UpperArm", "LowerArm", "Hand", "finger"):
                a *= cfg.idle_gain
            amp[k] = np.radians(a)
            freq[k] = cfg.frequency_hz.get(c, 0.3)
        self.amp_deg = np.degrees(amp)
        self.amp = np.repeat(amp, 3).reshape(-1, 3)
        self.freq = np.repeat(freq, 3).reshape(-1, 3)
        rng = np.random.default_rng(cfg.seed + 1)
        self.phase = rng.uniform(0, 256, size=(len(nodes), 3))
        self.noise = Perlin1D(cfg.seed)
        P = np.array([sk.torso_frame_q(n) for n in nodes]) if nodes else np.zeros((0, 4))
        # conjugating a rotation by P is rotating its axis by P: keep P as 3x3 matrices
        self.M = q_to_matrix(P) if nodes else np.zeros((0, 3, 3))
        self.M_half = 0.5 * self.M
        # per-frame constants: h = M_half @ (amp * 2 * noise/2) = (M * amp) @ (noise/2)
        self._M_amp = self.M * amp[:, None, None]
        self._freq_flat = self.freq.ravel().copy()
        self._phase_flat = self.phase.ravel().copy()
        # q * (h, 0) is bilinear in q and h, and h = M_amp n is linear in the raw noise n,
        # so q * (h, 1) = q + (q outer n) @ W with one (12, 4) matrix per joint
        self._W = np.einsum("jcd,acx->jadx", self._M_amp, _QMUL.reshape(4, 4, 4)[:, :3, :]).reshape(len(nodes), 12, 4)
        self.active = bool(amp.any())

    def rotvec(self, t: float) -> np.ndarray:
        """Noise rotation vectors, torso axes, radians, ``(J, 3)``."""
        return self.amp * self.noise(t * self.freq + self.phase)

    def _h(self, t: float) -> np.ndarray:
        """Vector part ``h`` of the unnormalised noise quaternion ``(h, 1)``, local axes, ``(J, 3)``."""
        x = self._freq_flat * t
        x += self._phase_flat
        return np.einsum("jab,jb->ja", self._M_amp, self.noise.half(x).reshape(-1, 3))

    def quats(self, t: float) -> np.ndarray:
        """Noise as local deltas ``(J, 4)`` (torso-axis rotations moved into each joint)."""
        h = self._h(t)
        # (h, 1) normalised is a rotation by 2 atan(|r|/2) = |r| (1 - |r|^2/12): exact
        # enough for sub-degree noise and cheaper than sin/cos per joint
        q = np.empty((len(h), 4))
        q[:, :3] = h
        q[:, 3] = 1.0
        return q / np.sqrt(1.0 + np.einsum("ij,ij->i", h, h))[:, None]

    def apply(self, q: np.ndarray, t: float) -> np.ndarray:
        """``q * noise(t)`` for unit local deltas ``q`` ``(J, 4)``: what the runtime adds per frame.

        The product is formed with the *unnormalised* noise quaternion ``(h, 1)``
        (``q + q * (h, 0)``, through the per-joint matrices ``W``) and normalised once
        at the end; ``|q * p| = |q| |p|`` makes that the same rotation as multiplying
        by the normalised noise, with one normalisation instead of two.
        """
        x = self._freq_flat * t
        x += self._phase_flat
        n = self.noise.half(x).reshape(-1, 1, 3)
        J = len(q)
        out = np.matmul((q[:, :, None] * n).reshape(J, 1, 12), self._W).reshape(J, 4)
        out += q
        return out / np.sqrt(np.einsum("ij,ij->i", out, out))[:, None]
