"""The generated reference avatar: an offline-quality signing avatar shaped like the paper's.

``build_reference()`` returns an :class:`~pipeline.gltf.asset.Asset`; ``write_reference(path)``
saves it (byte-identical on every run).  Triangle budgets follow Table 1 of the source
paper (eyelashes 17,356; teeth and tongue 8,929; hair 8,088; head 6,180; sweater
8,300; hands 3,922 each); see :mod:`pipeline.reference.assembly`.
"""

from __future__ import annotations

from pathlib import Path

DEFAULT_PATH = Path(__file__).resolve().parents[2] / "assets_src" / "reference_avatar.glb"


def build_reference():
    from pipeline.reference.assembly import build_reference as _build

    return _build()


def reference_bytes() -> bytes:
    """GLB bytes of the reference avatar."""
    from pipeline.gltf.io import to_glb_bytes

    return to_glb_bytes(build_reference())


def write_reference(path=DEFAULT_PATH) -> Path:
    """Generate and atomically write the reference avatar GLB; returns the path."""
    from pipeline.files import atomic_write

    path = Path(path)
    atomic_write(path, reference_bytes())
    return path
