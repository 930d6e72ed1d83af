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

import bisect

import numpy as np

EASINGS = ("ease", "cubic", "linear")
"""Transition easings :func:`ease` knows, the default first."""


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
        self._times = self.times.tolist()
        self._leave = self.leave.tolist()
        self._dur = self.dur.tolist()
        self._shaped = bool(np.any(self.antic) or np.any(self.follow))
        self.cols = np.arange(J)
        # hemisphere-align consecutive keys once so interpolation takes the short way
        for k in range(1, K):
            d = np.sum(self.poses[k] * self.poses[k - 1], axis=-1)
            self.poses[k][d < 0] *= -1.0
        # per-frame gather table: row k * J + j holds key k's pose of joint j and its
        # difference to key k + 1 (zero after the last key), so a frame is one gather
        # and one multiply-add instead of two fancy-indexed reads and a subtraction
        nxt_k = np.minimum(np.arange(K) + 1, K - 1)
        self._idx_cache: dict = {}
        self._table0 = np.ascontiguousarray(self.poses.reshape(K * J, 4))
        self._table_d = np.ascontiguousarray((self.poses[nxt_k] - self.poses).reshape(K * J, 4))

    def segment(self, tj: np.ndarray):
        """Key index, next key index and shaped alpha per joint for joint times ``tj``."""
        k = np.clip(np.searchsorted(self.times, tj, side="right") - 1, 0, self.K - 1)
        k1 = np.minimum(k + 1, self.K - 1)
        u = (tj - self.leave[k]) / self.dur[k]
        u = np.clip(u / self.rate, 0.0, 1.0)
        u = np.where(tj < self.times[0], 0.0, u)
        a = shaped(u, self.kind, self.antic[k1], self.follow[k1]) if self._shaped else ease(u, self.kind)
        return k, k1, a

    def eval(self, tj) -> np.ndarray:
        """Local deltas ``(J, 4)`` at per-joint times ``tj`` (scalar or (J,))."""
        tj = np.broadcast_to(np.asarray(tj, dtype=np.float64), (self.J,))
        k, k1, a = self.segment(tj)
        return self._blend(k, k1, a)

    def _blend(self, k, k1, a):
        q0 = self.poses[k, self.cols]
        q1 = self.poses[k1, self.cols]
        # normalised lerp between hemisphere-aligned keys: exact at the keys, smooth,
        # sane under extrapolation (anticipation/overshoot) and a handful of vector ops
        q = q0 + a[:, None] * (q1 - q0)
        return q / np.sqrt(np.einsum("ij,ij->i", q, q))[:, None]

    def eval_groups(self, t: float, group_offsets: list[float], group_rates: list[float], group_of: np.ndarray,
                    normalize: bool = True) -> np.ndarray:
        """Like :meth:`eval` when joints share a few (offset, rate) clocks: one scalar
        segment lookup per clock instead of a vectorised one per joint (the per-frame path).

        ``normalize=False`` returns the unnormalised blend, for callers that normalise
        anyway after multiplying (the noise), which saves a pass over the joints.
        """
        t = float(t)  # numpy scalars (np.arange frame times) are slow in scalar arithmetic
        rows, al = [], []
        if self._shaped or self.kind != "ease":
            alpha = self.alpha_scalar
            for off, rate in zip(group_offsets, group_rates):
                k, _k1, a = alpha(t + off, rate)
                rows.append(k)
                al.append(a)
        else:  # alpha_scalar inlined for the default easing (nine clocks a frame)
            times, leave, dur, kmax, t0 = self._times, self._leave, self._dur, self.K - 1, self._times[0]
            bis = bisect.bisect_right
            for off, rate in zip(group_offsets, group_rates):
                tg = t + off
                k = bis(times, tg) - 1
                k = 0 if k < 0 else (kmax if k > kmax else k)
                rows.append(k)
                if tg < t0:
                    al.append(0.0)
                    continue
                u = (tg - leave[k]) / dur[k] / rate
                u = 0.0 if u < 0.0 else 1.0 if u > 1.0 else u
                al.append(u * u * u * (u * (u * 6.0 - 15.0) + 10.0))
        # the per-joint gather rows only change when a clock crosses a key: cache them
        # (keyed by the group array's id; the entry keeps that array alive so the id stays its own)
        key = (id(group_of), *rows)
        hit = self._idx_cache.get(key)
        if hit is None:
            if len(self._idx_cache) > 256:
                self._idx_cache.clear()
            hit = self._idx_cache[key] = (group_of, np.array(rows)[np.asarray(group_of)] * self.J + self.cols)
        idx = hit[1]
        q = self._table_d.take(idx, axis=0)
        q *= np.array(al).take(group_of)[:, None]
        q += self._table0.take(idx, axis=0)
        if not normalize:
            return q
        return q / np.sqrt(np.einsum("ij,ij->i", q, q))[:, None]

    def alpha_scalar(self, t: float, rate: float = 1.0) -> tuple[int, int, float]:
        """``(k, k1, alpha)`` for one clock, in plain floats (the per-frame IK path)."""
        t = float(t)  # a numpy scalar here would make every downstream float op several times slower
        k = bisect.bisect_right(self._times, t) - 1
        k = 0 if k < 0 else (self.K - 1 if k > self.K - 1 else k)
        k1 = k + 1 if k + 1 < self.K else k
        if t < self._times[0]:
            return k, k1, 0.0
        u = (t - self._leave[k]) / self._dur[k] / rate
        u = 0.0 if u < 0.0 else 1.0 if u > 1.0 else u
        if self._shaped:
            return k, k1, float(shaped(np.array([u]), self.kind, self.antic[k1:k1 + 1], self.follow[k1:k1 + 1])[0])
        if self.kind == "linear":
            return k, k1, u
        if self.kind == "cubic":
            return k, k1, u * u * (3.0 - 2.0 * u)
        return k, k1, u * u * u * (u * (u * 6.0 - 15.0) + 10.0)

    def eval_values(self, values, t: float):
        """Interpolate per-key rows ``values[k]`` (lists of floats) on one clock."""
        k, k1, a = self.alpha_scalar(t)
        v0, v1 = values[k], values[k1]
        return [x + a * (y - x) for x, y in zip(v0, v1)]
