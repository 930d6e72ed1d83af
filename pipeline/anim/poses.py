"""Named sign poses for validation renders: ``"THINK@0.5"`` -> local overrides and morphs.

Spec grammar: ``NAME[@TIME]`` where ``NAME`` is a clip of the sign library (or a
``.toml`` path) and ``TIME`` is seconds from the clip's start (``THINK@0.9``), or a
percentage of its duration (``THINK@50%``).  Without ``@`` the pose is the clip's
main key: the one with the longest hold.  An optional ``:control`` suffix poses
the paper's control condition (no automatic spine).

Validation diffs the original and the optimised avatar in the same pose, so the
pose is deterministic and without noise or stagger: both avatars are posed from
their own skeletons with identical keys and get identical joint rotations when the
skeleton is unchanged.
"""

from __future__ import annotations

import numpy as np

from pipeline.anim.clip import load_clip
from pipeline.anim.noise import NoiseConfig
from pipeline.anim.runtime import Animator, AnimOptions
from pipeline.anim.skeleton import BoneMapError, Skeleton
from pipeline.anim.timing import StaggerConfig
from pipeline.errors import InputError
from pipeline.gltf.asset import Asset


def parse_spec(spec: str) -> tuple[str, str | None, bool]:
    """``(clip name, time part or None, control?)``."""
    s = spec.strip()
    control = False
    if s.endswith(":control"):
        s, control = s[: -len(":control")], True
    name, at, when = s.partition("@")
    if not name:
        raise ValueError(f"pose spec {spec!r} has no sign name (expected NAME@SECONDS or NAME@PERCENT%)")
    return name.strip(), (when.strip() if at else None), control


def pose_time(clip, when: str | None) -> float:
    if when is None:
        k = max(clip.keys, key=lambda k: (k.hold, -k.t))
        return k.t + 0.5 * k.hold
    try:
        if when.endswith("%"):
            return float(when[:-1]) / 100.0 * clip.duration
        return float(when.rstrip("s"))
    except ValueError:
        raise ValueError(f"pose time {when!r} is not seconds or a percentage") from None


def resolve_pose(asset: Asset, spec: str, bone_map: dict[str, str] | None = None) -> tuple[dict[int, np.ndarray], dict[str, float]]:
    """Local 4x4 overrides per node index and morph weights for a pose spec.

    Raises ``KeyError``/``ValueError`` with a one-line reason for an unknown sign,
    a bad time or a skeleton the bone maps cannot place.
    """
    name, when, control = parse_spec(spec)
    try:
        clip = load_clip(name)
    except InputError as e:
        raise KeyError(f"unknown sign {name!r}: {e.message}") from None
    t = pose_time(clip, when)
    if not (0.0 <= t <= clip.duration + 1e-9):
        raise ValueError(f"time {t:g} s outside the clip {clip.name} (0..{clip.duration:g} s)")
    try:
        sk = Skeleton.from_asset(asset, bone_map)
    except BoneMapError as e:
        raise ValueError(str(e)) from None
    opts = AnimOptions(noise=NoiseConfig(enabled=False), stagger=StaggerConfig(enabled=False), spine=not control)
    an = Animator(sk, clip, opts)
    return an.local_overrides(t), an.morphs(t)
