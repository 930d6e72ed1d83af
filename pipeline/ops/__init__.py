"""Operation registry: one module per op under ``pipeline/ops/``.

Add a new op by creating ``pipeline/ops/<name>.py`` (see :mod:`pipeline.ops.base`)
and appending its module name to ``OP_MODULES``.  The recipe's discriminated
``[[steps]]`` union is built from this list, so an unknown ``op`` is a located error.
"""

from __future__ import annotations

import importlib
from types import ModuleType

OP_MODULES = [
    "remove",
    "weld",
    "merge",
    "decimate",
    "guarded_decimate",
    "fit_budget",
    "decimate_hidden",
    "cards",
    "prune_bones",
    "merge_bones",
    "prune_morphs",
    "encode_textures",
]


def load_ops() -> dict[str, ModuleType]:
    """``NAME -> module`` for every registered op."""
    out = {}
    for m in OP_MODULES:
        mod = importlib.import_module(f"pipeline.ops.{m}")
        out[mod.NAME] = mod
    return out
