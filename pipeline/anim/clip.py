"""Clips as data: sparse keys of hand targets, handshapes, holds and optional spine/head keys.

A sign is a TOML file in ``pipeline/data/signs/`` (or any path)::

    name = "THINK"
    hands = "right"              # "right", "left" or "both": the others get idle noise
    [[keys]]
    t = 0.0                      # seconds
    hold = 0.3                   # seconds the pose is held after t
    right = { at = "space", offset = [0.10, 0.0, 0.0], shape = "relaxed" }
    [[keys]]
    t = 0.7
    hold = 0.5
    right = { at = "temple_R", effector = "index_tip", shape = "1", fingers = "up", palm = "left" }
    spine = { flex = 0, lateral = 0, twist = 0 }    # degrees, torso axes, animator's own keys
    head = { nod = 5, tilt = 0, turn = 0 }          # degrees
    morphs = { brow_furrow = 0.6 }

Hand targets are body landmarks of :class:`~pipeline.anim.skeleton.Skeleton`
(``space``, ``chest``, ``chin``, ``temple_R``, ``shoulder_L``...) plus an offset
in torso axes (x right, y forward, z up), metres for a body with a 0.50 m arm,
scaled to the avatar.  ``effector`` is the point of the hand put on the target:
``wrist`` (default), ``palm``, ``index_tip``, ``middle_tip``, ``thumb_tip``.
``fingers`` and ``palm`` orient the hand (``up``, ``down``, ``left``, ``right``,
``forward``, ``back`` or a 3-vector); without them the hand keeps its rest
rotation relative to the forearm.  A side missing from a key holds its previous
spec.  ``anticipate`` and ``follow`` on a key add a counter-motion before, and an
overshoot after, the transition *into* that key (fractions of the transition,
e.g. 0.08); both are off unless the clip or the config sets them.

A sequence file (``kind = "sequence"``) lists signs by name and chains them with
transitions of ``transition`` seconds; see :func:`sequence_clip`.
"""

from __future__ import annotations

import tomllib
from pathlib import Path
from typing import Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError

from pipeline.anim.ik import DEFAULT_SWIVEL_DEG
from pipeline.errors import InputError

SIGNS_DIR = Path(__file__).resolve().parents[1] / "data" / "signs"

DIRECTIONS = {"right": (1.0, 0.0, 0.0), "left": (-1.0, 0.0, 0.0), "forward": (0.0, 1.0, 0.0), "back": (0.0, -1.0, 0.0),
              "up": (0.0, 0.0, 1.0), "down": (0.0, 0.0, -1.0)}

Direction = Literal[tuple(DIRECTIONS)] | tuple[float, float, float]


class HandKey(BaseModel):
    """Where one hand goes at a key."""

    model_config = ConfigDict(extra="forbid")
    at: str = Field("space", description="body landmark the target is relative to (default 'space', neutral signing space)")
    offset: tuple[float, float, float] = Field((0.0, 0.0, 0.0), description="offset from the landmark, torso axes, metres for a 0.50 m arm")
    effector: Literal["wrist", "palm", "index_tip", "middle_tip", "thumb_tip"] = Field("wrist", description="hand point put on the target")
    shape: str | dict | None = Field(None, description="handshape preset name or inline table (default: previous)")
    fingers: Direction | None = Field(None, description="direction the fingers point, torso axes (default: free)")
    palm: Direction | None = Field(None, description="direction the palm faces, torso axes (default: free)")
    swivel: float | None = Field(None, description=f"elbow swivel angle, degrees, positive out (default {DEFAULT_SWIVEL_DEG:g})")


class Key(BaseModel):
    model_config = ConfigDict(extra="forbid")
    t: float = Field(..., ge=0, description="key time, seconds")
    hold: float = Field(0.0, ge=0, description="hold after the key, seconds (default 0)")
    right: HandKey | None = None
    left: HandKey | None = None
    spine: dict[str, float] | None = Field(None, description="animator spine key: flex/lateral/twist degrees (torso axes)")
    head: dict[str, float] | None = Field(None, description="head key: nod/tilt/turn degrees")
    eyes: dict[str, float] | None = Field(None, description="gaze: up/right degrees")
    morphs: dict[str, float] | None = Field(None, description="morph target weights")
    anticipate: float = Field(0.0, ge=0, le=0.5, description="counter-motion before the transition into this key, fraction (default 0)")
    follow: float = Field(0.0, ge=0, le=0.5, description="overshoot after arriving at this key, fraction (default 0)")


class Clip(BaseModel):
    model_config = ConfigDict(extra="forbid")
    name: str
    kind: Literal["sign"] = "sign"
    description: str = ""
    hands: Literal["right", "left", "both"] = Field("right", description="sides under purposeful control")
    keys: list[Key]
    missing: list[str] = Field(default_factory=list, description="sequence glosses the library lacks (played as a neutral beat)")

    @property
    def duration(self) -> float:
        k = self.keys[-1]
        return k.t + k.hold

    def idle_sides(self) -> set[str]:
        return set() if self.hands == "both" else {"left" if self.hands == "right" else "right"}


class SequenceItem(BaseModel):
    model_config = ConfigDict(extra="forbid")
    sign: str
    hold: float = Field(0.0, ge=0, description="extra hold at the end of this sign, seconds")


class Sequence(BaseModel):
    model_config = ConfigDict(extra="forbid")
    name: str
    kind: Literal["sequence"]
    description: str = ""
    transition: float = Field(0.35, gt=0, description="seconds from one sign's last key to the next sign's first (default 0.35)")
    sentences: list[list[SequenceItem]] = Field(default_factory=list)
    pause: float = Field(0.5, ge=0, description="hold between sentences, seconds")


def _read(path: Path) -> dict:
    try:
        with open(path, "rb") as f:
            return tomllib.load(f)
    except OSError as e:
        raise InputError(path, None, f"cannot read clip: {e.strerror}") from None
    except tomllib.TOMLDecodeError as e:
        raise InputError(path, None, f"invalid TOML: {e}") from None


def _located(path, e: ValidationError) -> InputError:
    err = e.errors()[0]
    place = ".".join(str(p) for p in err["loc"])
    return InputError(path, place, err["msg"])


def library() -> dict[str, Path]:
    """Name -> file of every clip and sequence in the built-in sign library."""
    out = {}
    for p in sorted(SIGNS_DIR.glob("*.toml")):
        out[p.stem.upper()] = p
    return out


def find_clip(name: str) -> Path:
    p = Path(name)
    if p.suffix == ".toml" and p.is_file():
        return p
    lib = library()
    key = name.upper()
    if key not in lib:
        raise InputError(name, None, f"unknown clip; the library has {', '.join(lib)}")
    return lib[key]


def load_clip(name: str) -> Clip:
    """A sign clip by library name or path; a sequence is expanded into one clip."""
    path = find_clip(name)
    data = _read(path)
    try:
        if data.get("kind") == "sequence":
            return sequence_clip(Sequence.model_validate(data), path)
        clip = Clip.model_validate(data)
    except ValidationError as e:
        raise _located(path, e) from None
    ts = [k.t for k in clip.keys]
    if not ts:
        raise InputError(path, "keys", "a clip needs at least one key")
    for i in range(1, len(clip.keys)):
        prev = clip.keys[i - 1]
        if clip.keys[i].t < prev.t + prev.hold:
            raise InputError(path, f"keys[{i}].t", f"key at {clip.keys[i].t} s starts before the previous hold ends ({prev.t + prev.hold} s)")
    return clip


def sequence_clip(seq: Sequence, path: Path | None = None) -> Clip:
    """Chain signs: each sign's keys are shifted to follow the previous sign after ``transition``.

    The first key of each sign is the place its motion starts from, so it is
    dropped for every sign but the first (the transition replaces it).
    """
    keys: list[Key] = []
    hands: set[str] = set()
    missing: list[str] = []
    lib = library()
    items = [(si, item) for si, sentence in enumerate(seq.sentences) for item in sentence]
    for n, (si, item) in enumerate(items):
        if item.sign.upper() in lib:
            clip = load_clip(item.sign)
            ks = list(clip.keys)
            hands.add(clip.hands)
        else:  # a neutral beat: hands come together in signing space
            missing.append(item.sign)
            beat = HandKey(at="space", offset=(0.07, -0.1, 0.0), shape="flat", palm="left", fingers="forward")
            beat_l = HandKey(at="space", offset=(-0.07, -0.1, -0.02), shape="flat", palm="right", fingers="forward")
            ks = [Key(t=0.0, hold=0.0), Key(t=0.5, hold=0.25, right=beat, left=beat_l)]
        last_sign = n == len(items) - 1
        if keys:
            ks = ks[1:] or ks  # the transition from the previous sign replaces its start pose
        if not last_sign and len(ks) > 1:
            ks = ks[:-1]  # ... and the next sign replaces its return to rest (co-articulation)
        base = ks[0].t
        start = 0.0 if not keys else keys[-1].t + keys[-1].hold + seq.transition
        for k in ks:
            keys.append(k.model_copy(update={"t": start + (k.t - base)}))
        extra = item.hold + (seq.pause if (not last_sign and items[n + 1][0] != si) else 0.0)
        if extra:
            keys[-1] = keys[-1].model_copy(update={"hold": keys[-1].hold + extra})
    if not keys:
        raise InputError(path or seq.name, "sentences", "a sequence needs at least one sign")
    both = "both" if ("both" in hands or len(hands) != 1) else next(iter(hands))
    return Clip(name=seq.name, description=seq.description, hands=both, keys=keys, missing=missing)
