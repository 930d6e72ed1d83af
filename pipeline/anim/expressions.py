"""Facial expressions by meaning, found among an avatar's morph targets by naming convention.

A recipe meant for many avatars cannot name morph targets: the reference avatar blinks
with ``blink_L``/``blink_R``, ARKit rigs (Ready Player Me, Character Creator's ARKit
profile, MetaHuman exports) with ``eyeBlinkLeft``/``eyeBlinkRight``, VRoid with
``Fcl_EYE_Close``, Character Creator with ``Eye_Blink_L``/``Eye_Blink_R``.  A pose
``expr:blink=1`` means the blink, whichever of these the avatar has.  The names are VRM 1.0
expression presets (``blink``, ``blinkLeft``, ``aa``, ``happy``, ...), so they read the same
as the VRM files they will later be taken from.

A VRM avatar says itself which morphs make each expression (VRM 1.0 ``expressions``,
VRM 0.x ``blendShapeMaster``); those binds come first (:func:`vrm_expression`).  Otherwise
each expression lists its conventions in order; the first whose morphs the avatar has
*all* of is used.  An avatar with none (MakeHuman exports carry no morphs) cannot show
the expression: :func:`expression_morphs` returns ``None`` and the caller decides (a
validation pose is skipped with a warning in the report).
"""

from __future__ import annotations

from pipeline.gltf.asset import Asset
from pipeline.gltf.extensions.vrmc_vrm import expressions as vrm1_expressions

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


# VRM 0.x blend shape presets by VRM 1.0 expression name
_VRM0_PRESET = {"blink": "blink", "blinkLeft": "blink_l", "blinkRight": "blink_r", "aa": "a", "happy": "joy", "angry": "angry"}


def _label(asset: Asset, mesh: int | None, k: int) -> str | None:
    if mesh is None or not 0 <= mesh < len(asset.meshes):
        return None
    labels = asset.meshes[mesh].target_labels(mesh)
    return labels[k] if 0 <= k < len(labels) else None


def vrm_expression(asset: Asset, name: str) -> dict[str, float] | None:
    """Morph weights (by target label) of expression ``name`` from the avatar's VRM binds, if any."""
    v1, v0 = asset.extensions.get("VRMC_vrm"), asset.extensions.get("VRM")
    binds: list[tuple[int | None, int, float]] = []
    if isinstance(v1, dict) and name in vrm1_expressions(v1):
        for b in vrm1_expressions(v1)[name].get("morphTargetBinds") or []:
            node = b.get("node", -1)
            mesh = asset.nodes[node].mesh if 0 <= node < len(asset.nodes) else None
            binds.append((mesh, b.get("index", -1), float(b.get("weight", 1.0))))
    elif isinstance(v0, dict) and name in _VRM0_PRESET:
        for g in (v0.get("blendShapeMaster") or {}).get("blendShapeGroups") or []:
            if g.get("presetName") == _VRM0_PRESET[name]:
                binds += [(b.get("mesh"), b.get("index", -1), float(b.get("weight", 100.0)) / 100.0) for b in g.get("binds") or []]
    out = {lab: w for mesh, k, w in binds if (lab := _label(asset, mesh, k)) is not None}
    return out or None
