"""The generated reference avatar: an offline-quality signing avatar shaped like the paper's.

``build_reference()`` returns an :class:`~pipeline.gltf.asset.Asset` (byte-identical GLB
on every run; ``avatar-pipeline make-reference`` writes it to :data:`DEFAULT_PATH`).
Triangle budgets follow Table 1 of the source paper (eyelashes 17,356; teeth and tongue
8,929; hair 8,088; head 6,180; sweater 8,300; hands 3,922 each); see
:mod:`pipeline.reference.assembly`.
"""

from __future__ import annotations

from pathlib import Path

from pipeline.reference.assembly import build_reference

DEFAULT_PATH = Path(__file__).resolve().parents[2] / "assets_src" / "reference_avatar.glb"

__all__ = ["DEFAULT_PATH", "build_reference"]
