"""Joint-space interpolation between solved key poses (§2.1.4-2.1.6).

Keys are solved with IK once; frames in between interpolate the joints' local
rotations (slerp), so the hand moves on the natural arc of the rotating arm and
the elbow stays put instead of skating as per-frame IK on a straight line makes
it.  Transitions are eased (the quintic minimum-jerk profile: zero velocity and
acceleration at both ends, the smooth acceleration of muscle-driven motion);
``linear`` exists for control renders.  Each joint may run on its own clock
(the stagger) and finger joints finish early (the handshape lead).
"""

from __future__ import annotations

import numpy as np

from pipeline.anim.quat import qnormalize

EASINGS = ("ease", "cubic", "linear")


def ease(u: np.ndarray, kind: str = "ease") -> np.ndarray:
    """Easing of a transition parameter in [0, 1]: quintic (default), cubic smoothstep or linear."""
    u = np.clip(u, 0.0, 1.0)
    if kind == "linear":
        return u
    if kind == "cubic":
        return u * u * (3.0 - 2.0 * u)
    return u * u * u * (u * (u * 6.0 - 15.0) + 10.0)


def shaped(u: np.ndarray, kind: str, antic: np.ndarray, follow: np.ndarray) -> np.ndarray:
    """Eased parameter with optional anticipation (dip below 0 first) and follow-through (overshoot, settle).

    ``antic`` and ``follow`` are amplitudes as fractions of the transition (0 = off).
    """
    a = ease(u, kind)
    if not (np.any(antic) or np.any(follow)):
        return a
    u = np.clip(u, 0.0, 1.0)
    has_a = antic > 0
    has_f = follow > 0
    start = np.where(has_a, 0.2, 0.0)
    end = np.where(has_f, 0.8, 1.0)
    v = np.clip((u - start) / (end - start), 0.0, 1.0)
    out = ease(v, kind)
    out = out - antic * np.sin(np.pi * np.clip(u / 0.4, 0.0, 1.0)) ** 2
    out = out + follow * np.sin(np.pi * np.clip((u - 0.6) / 0.4, 0.0, 1.0)) ** 2
    return out


class PoseTrack:
    """Key poses of J joints with holds, evaluated per joint at its own time.

    Parameters
    ----------
    times, holds : (K,)
        Key times and holds, seconds.
    poses : (K, J, 4)
        Local deltas per key and joint.
    kind : "ease" | "cubic" | "linear"
    rate : (J,), optional
        Fraction of each transition a joint takes (1 = all of it; fingers < 1 finish early).
    antic, follow : (K,), optional
        Anticipation / follow-through amplitude of the transition *into* each key.
    """

    def __init__(self, times, holds, poses, kind: str = "ease", rate=None, antic=None, follow=None):
        self.times = np.asarray(times, dtype=np.float64)
        self.holds = np.asarray(holds, dtype=np.float64)
        self.poses = np.asarray(poses, dtype=np.float64)
        K, J = self.poses.shape[:2]
        self.leave = self.times + self.holds
        nxt = np.append(self.times[1:], np.inf)
        self.dur = np.maximum(nxt - self.leave, 1e-9)
        self.kind = kind
        self.rate = np.ones(J) if rate is None else np.asarray(rate, dtype=np.float64)
        self.antic = np.zeros(K) if antic is None else np.asarray(antic, dtype=np.float64)
        self.follow = np.zeros(K) if follow is None else np.asarray(follow, dtype=np.float64)
        self.K, self.J = K, J
        self.cols = np.arange(J)
        # hemisphere-align consecutive keys once so interpolation takes the short way
        for k in range(1, K):
            d = np.sum(self.poses[k] * self.poses[k - 1], axis=-1)
            self.poses[k][d < 0] *= -1.0

    def segment(self, tj: np.ndarray):
        """Key index, next key index and shaped alpha per joint for joint times ``tj``."""
        k = np.clip(np.searchsorted(self.times, tj, side="right") - 1, 0, self.K - 1)
        k1 = np.minimum(k + 1, self.K - 1)
        u = (tj - self.leave[k]) / self.dur[k]
        u = np.clip(u / self.rate, 0.0, 1.0)
        u = np.where(tj < self.times[0], 0.0, u)
        a = shaped(u, self.kind, self.antic[k1], self.follow[k1])
        return k, k1, a

    def eval(self, tj) -> np.ndarray:
        """Local deltas ``(J, 4)`` at per-joint times ``tj`` (scalar or (J,))."""
        tj = np.broadcast_to(np.asarray(tj, dtype=np.float64), (self.J,))
        k, k1, a = self.segment(tj)
        q0 = self.poses[k, self.cols]
        q1 = self.poses[k1, self.cols]
        # nlerp with a slerp-like correction is plenty for key-to-key steps; it is
        # exact at a = 0 and 1, keeps extrapolation (anticipation/overshoot) sane and
        # costs a handful of vector ops
        return qnormalize(q0 + a[:, None] * (q1 - q0))

    def eval_values(self, values: np.ndarray, t: float) -> np.ndarray:
        """Interpolate per-key vectors ``values`` (K, ...) with the same timing (joint 0's rate)."""
        tj = np.asarray([t], dtype=np.float64)
        k = int(np.clip(np.searchsorted(self.times, t, side="right") - 1, 0, self.K - 1))
        k1 = min(k + 1, self.K - 1)
        u = float(np.clip((t - self.leave[k]) / self.dur[k], 0.0, 1.0)) if t >= self.times[0] else 0.0
        a = float(shaped(np.array([u]), self.kind, self.antic[k1:k1 + 1], self.follow[k1:k1 + 1])[0])
        del tj
        return values[k] + a * (values[k1] - values[k])
