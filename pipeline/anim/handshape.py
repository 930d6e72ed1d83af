"""Handshapes as finger-curl presets, turned into finger joint rotations.

A handshape gives, per finger, the curl of its three joints as a fraction of a
full flexion (proximal 80, intermediate 95, distal 70 degrees; the thumb 35, 40,
55), a spread in degrees and, for the thumb, an opposition fraction (0 beside
the index, 1 across the palm, 50 degrees about the hand's long axis).  Curls are
relative to the rig's rest pose, so 0 is the modelled hand.

Axes come from the rest skeleton: the hand's long axis ``d`` (wrist to middle
finger), the palm normal ``n`` (from the index-little line, with the chirality of
each side), and per finger the flexion axis ``normalize(d_f x n)``, so a curl
closes every finger towards the palm on any rig.
"""

from __future__ import annotations

import numpy as np

from pipeline.anim.quat import q_axis_angle, qconj, qmul
from pipeline.anim.skeleton import FINGERS, SEGMENTS

MAX_CURL_DEG = {"finger": (80.0, 95.0, 70.0), "Thumb": (35.0, 40.0, 55.0)}
OPPOSITION_DEG = 50.0

#: preset name -> {finger: [proximal, intermediate, distal] curls}, "spread" degrees, "opp" thumb opposition
PRESETS: dict[str, dict] = {
    "rest": {},
    "relaxed": {"Index": [0.15, 0.2, 0.15], "Middle": [0.2, 0.25, 0.2], "Ring": [0.25, 0.3, 0.2], "Little": [0.3, 0.35, 0.25],
                "Thumb": [0.1, 0.2, 0.2], "opp": 0.2},
    "flat": {"Thumb": [0.0, 0.1, 0.1], "opp": 0.35, "spread": -2.0},  # B
    "5": {"Thumb": [0.0, 0.0, 0.0], "opp": 0.0, "spread": 12.0},
    "fist": {"Index": [1, 1, 0.9], "Middle": [1, 1, 0.9], "Ring": [1, 1, 0.9], "Little": [1, 1, 0.9],
             "Thumb": [0.6, 0.6, 0.5], "opp": 0.8},  # S
    "A": {"Index": [1, 1, 0.9], "Middle": [1, 1, 0.9], "Ring": [1, 1, 0.9], "Little": [1, 1, 0.9],
          "Thumb": [0.0, 0.1, 0.1], "opp": 0.1},
    "1": {"Index": [0.0, 0.0, 0.0], "Middle": [1, 1, 0.9], "Ring": [1, 1, 0.9], "Little": [1, 1, 0.9],
          "Thumb": [0.6, 0.7, 0.5], "opp": 0.9},
    "bent": {"Index": [0.9, 0.05, 0.0], "Middle": [0.9, 0.05, 0.0], "Ring": [0.9, 0.05, 0.0], "Little": [0.9, 0.05, 0.0],
             "Thumb": [0.1, 0.1, 0.1], "opp": 0.4},
    "flatO": {"Index": [0.55, 0.45, 0.3], "Middle": [0.55, 0.45, 0.3], "Ring": [0.6, 0.45, 0.3], "Little": [0.6, 0.45, 0.3],
              "Thumb": [0.4, 0.4, 0.3], "opp": 1.0},
    "C": {"Index": [0.4, 0.45, 0.3], "Middle": [0.4, 0.45, 0.3], "Ring": [0.4, 0.45, 0.3], "Little": [0.4, 0.45, 0.3],
          "Thumb": [0.2, 0.3, 0.2], "opp": 0.5},
    "Y": {"Index": [1, 1, 0.9], "Middle": [1, 1, 0.9], "Ring": [1, 1, 0.9], "Little": [0, 0, 0],
          "Thumb": [0.0, 0.0, 0.0], "opp": 0.0, "spread": 10.0},
    "X": {"Index": [0.2, 0.9, 0.8], "Middle": [1, 1, 0.9], "Ring": [1, 1, 0.9], "Little": [1, 1, 0.9],
          "Thumb": [0.6, 0.6, 0.5], "opp": 0.8},
}


def handshape_spec(shape) -> dict:
    """A preset name or an inline table (a preset plus overrides: ``{base = "1", Thumb = [...]}``)."""
    if shape is None:
        return {}
    if isinstance(shape, str):
        if shape not in PRESETS:
            raise KeyError(f"unknown handshape {shape!r}; presets: {', '.join(PRESETS)}")
        return PRESETS[shape]
    spec = dict(PRESETS.get(shape.get("base", "rest"), {}))
    spec.update({k: v for k, v in shape.items() if k != "base"})
    return spec


class HandRig:
    """Finger joints and their axes of one hand."""

    def __init__(self, sk, side: str):
        self.side = side
        r = sk.roles
        W = sk.rest_world[:, :3, 3]
        hand = r[f"{side}Hand"]
        self.joints: dict[str, list[int]] = {f: [r[f"{side}{f}{g}"] for g in SEGMENTS if f"{side}{f}{g}" in r] for f in FINGERS}
        self.world_q = sk.world_q
        mid = self.joints["Middle"][0] if self.joints["Middle"] else None
        wrist = W[hand]
        d = (W[mid] - wrist) if mid is not None else -sk.torso[:, 2]
        d = d / (np.linalg.norm(d) or 1.0)
        if self.joints["Index"] and self.joints["Little"]:
            a = W[self.joints["Index"][0]] - W[self.joints["Little"][0]]
        else:
            a = sk.torso[:, 1]
        n = np.cross(d, a) if side == "left" else np.cross(a, d)
        n = n - np.dot(n, d) * d
        n = n / (np.linalg.norm(n) or 1.0)
        self.d, self.n = d, n
        self.axes: dict[int, np.ndarray] = {}
        for _f, js in self.joints.items():
            for k, j in enumerate(js):
                nxt = js[k + 1] if k + 1 < len(js) else None
                df = (W[nxt] - W[j]) if nxt is not None else (W[j] - W[js[k - 1]] if k > 0 else d)
                df = df / (np.linalg.norm(df) or 1.0)
                ax = np.cross(df, n)
                if np.linalg.norm(ax) < 1e-6:
                    ax = np.cross(d, n)
                self.axes[j] = ax / np.linalg.norm(ax)
        # thumb opposition: about the hand's long axis, sign that swings the thumb towards the palm
        self.opp_axis = d.copy()
        th = self.joints["Thumb"]
        if len(th) >= 2:
            t = W[th[1]] - W[th[0]]
            if np.dot(np.cross(d, t), n) < 0:
                self.opp_axis = -d

    def deltas(self, shape) -> dict[int, np.ndarray]:
        """Local deltas of this hand's finger joints for a handshape."""
        spec = handshape_spec(shape)
        out: dict[int, np.ndarray] = {}
        for f, js in self.joints.items():
            curls = spec.get(f, [0.0, 0.0, 0.0])
            mx = MAX_CURL_DEG["Thumb" if f == "Thumb" else "finger"]
            for k, j in enumerate(js):
                ang = np.radians(float(curls[k]) * mx[k]) if k < len(curls) else 0.0
                qw = q_axis_angle(self.axes[j], ang)
                if k == 0 and f == "Thumb" and spec.get("opp"):
                    qw = qmul(q_axis_angle(self.opp_axis, np.radians(OPPOSITION_DEG * float(spec["opp"]))), qw)
                if k == 0 and f != "Thumb" and spec.get("spread"):
                    sgn = {"Index": 1.5, "Middle": 0.5, "Ring": -0.5, "Little": -1.5}[f]
                    side_dir = 1.0 if self.side == "left" else -1.0
                    qw = qmul(q_axis_angle(self.n, side_dir * np.radians(sgn * float(spec["spread"]))), qw)
                wq = self.world_q[j]
                out[j] = qmul(qmul(qconj(wq), qw), wq)
        return out
