"""Facial expressions by meaning, found among an avatar's morph targets by naming convention.

A recipe meant for many avatars cannot name morph targets: the reference avatar blinks
with ``blink_L``/``blink_R``, ARKit rigs (Ready Player Me, Character Creator's ARKit
profile, MetaHuman exports) with ``eyeBlinkLeft``/``eyeBlinkRight``, VRoid with
``Fcl_EYE_Close``, Character Creator with ``Eye_Blink_L``/``Eye_Blink_R``.  A pose
``expr:blink=1`` means the blink, whichever of these the avatar has.  The names are VRM 1.0
expression presets (``blink``, ``blinkLeft``, ``aa``, ``happy``, ...), so they read the same
as the VRM files they will later be taken from.

Each expression lists its conventions in order; the first whose morphs the avatar has
*all* of is used.  An avatar with none (MakeHuman exports carry no morphs) cannot show
the expression: :func:`expression_morphs` returns ``None`` and the caller decides (a
validation pose is skipped with a warning in the report).
"""

from __future__ import annotations

EXPRESSIONS: dict[str, tuple[tuple[str, ...], ...]] = {
    "blink": (
        ("blink_L", "blink_R"), ("eyeBlinkLeft", "eyeBlinkRight"), ("eyeBlink_L", "eyeBlink_R"),
        ("Eye_Blink_L", "Eye_Blink_R"), ("Fcl_EYE_Close",), ("blink",), ("Blink",), ("eyesClosed",),
    ),
    "blinkLeft": (("blink_L",), ("eyeBlinkLeft",), ("eyeBlink_L",), ("Eye_Blink_L",), ("Fcl_EYE_Close_L",), ("blinkLeft",)),
    "blinkRight": (("blink_R",), ("eyeBlinkRight",), ("eyeBlink_R",), ("Eye_Blink_R",), ("Fcl_EYE_Close_R",), ("blinkRight",)),
    "aa": (("jawOpen",), ("viseme_aa",), ("Fcl_MTH_A",), ("Mouth_Open",), ("mouthOpen",), ("aa",), ("A",)),
    "happy": (("mouthSmileLeft", "mouthSmileRight"), ("mouthSmile_L", "mouthSmile_R"), ("Fcl_ALL_Joy",), ("happy",), ("mouthSmile",)),
    "surprised": (("brow_raise",), ("browInnerUp",), ("Fcl_ALL_Surprised",), ("surprised",)),
    "angry": (("brow_furrow",), ("browDownLeft", "browDownRight"), ("Fcl_ALL_Angry",), ("angry",)),
}


def expression_morphs(name: str, known: set[str]) -> tuple[str, ...] | None:
    """The morph targets that show expression ``name`` on an avatar with morphs ``known``.

    Raises
    ------
    KeyError
        For an expression name not in :data:`EXPRESSIONS`.
    """
    for convention in EXPRESSIONS[name]:
        if all(m in known for m in convention):
            return convention
    return None
