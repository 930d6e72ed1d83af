"""Staggered onsets (§3.5): eyes -> neck -> spine -> clavicle -> arm.

A sparse key is meant to happen at one instant, but people do not move all
joints at once: the gaze leads, the neck follows, the spine (hips first) and the
clavicles come next and the arm arrives last.  The runtime evaluates each joint's
animation at ``t + offset`` so a joint with a positive offset *leads* the
animator's timing; offsets are given in frames at the clip's frame rate and
converted to seconds, so the stagger is a few frames whatever ``--fps`` is.

Defaults (frames at 30 fps; the paper's example is spine -2, shoulder 0, arm +2
around the animator's key, i.e. offsets +2, 0, -2 here): eyes +5, head +4,
neck +4, spine +2.6 / +2.0 / +1.4 (lower, middle, upper: the hips initiate),
hips +3.0, clavicles 0, arm -2 (upper arm, forearm and hand), fingers -2 (their
handshape lead is a separate compression of the transition, see
:mod:`pipeline.anim.interp`).
"""

from __future__ import annotations

import numpy as np
from pydantic import BaseModel, ConfigDict, Field


class StaggerConfig(BaseModel):
    """Onset offsets per joint group, in frames (positive = starts and arrives earlier)."""

    model_config = ConfigDict(extra="forbid")
    enabled: bool = Field(True, description="stagger onsets at all (off for control renders; default on)")
    reference_fps: float = Field(30.0, description="frame rate the offsets are counted at (default 30)")
    eyes: float = Field(5.0, description="eye gaze lead, frames (default 5)")
    head: float = Field(4.0, description="head lead, frames (default 4)")
    neck: float = Field(4.0, description="neck lead, frames (default 4)")
    hips: float = Field(3.0, description="hips lead, frames (default 3)")
    spine_lower: float = Field(2.6, description="lower spine lead, frames (default 2.6)")
    spine_middle: float = Field(2.0, description="middle spine lead, frames (default 2.0)")
    spine_upper: float = Field(1.4, description="upper spine lead, frames (default 1.4)")
    shoulder: float = Field(0.0, description="clavicle offset, frames (default 0)")
    arm: float = Field(-2.0, description="upper arm, forearm and hand offset, frames (default -2: arrives last)")
    fingers: float = Field(-2.0, description="finger joints offset, frames (default -2, with the arm)")


def role_group(role: str) -> str:
    """The stagger group of a humanoid role."""
    if role.endswith("Eye"):
        return "eyes"
    if role in ("head", "jaw"):
        return "head"
    if role == "neck":
        return "neck"
    if role == "hips":
        return "hips"
    if role == "spine":
        return "spine_lower"
    if role == "chest":
        return "spine_middle"
    if role == "upperChest":
        return "spine_upper"
    if role.endswith("Shoulder"):
        return "shoulder"
    if any(f in role for f in ("Thumb", "Index", "Middle", "Ring", "Little")):
        return "fingers"
    return "arm"


def joint_offsets(roles: list[str], cfg: StaggerConfig) -> np.ndarray:
    """Per-joint time offsets in seconds (zeros when the stagger is off)."""
    if not cfg.enabled:
        return np.zeros(len(roles))
    return np.array([getattr(cfg, role_group(r)) / cfg.reference_fps for r in roles], dtype=np.float64)
