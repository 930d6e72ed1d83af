"""Sub-mesh selection for recipe steps and budget parts.

Selectors (all case-sensitive, matched against the mesh name, the node name and the
node path, e.g. ``Armature/Body``):

* a glob: ``"Eyelash*"``, ``"*/Hair*"``; primitives of multi-primitive meshes are
  named ``Mesh#k`` so ``"Body#1"`` picks one primitive;
* ``"re:<regex>"``: a Python regular expression, searched (not anchored);
* ``"material:<glob>"``: by material name.

A selection that matches nothing is an error listing the closest names, because a
silently empty step is the most common recipe bug (a renamed sub-mesh).
"""

from __future__ import annotations

import difflib
import re
from fnmatch import fnmatchcase

from pipeline.errors import InputError
from pipeline.gltf.asset import Asset, SubMesh


def _candidates(asset: Asset, sm: SubMesh) -> list[str]:
    node = asset.nodes[sm.node]
    out = [sm.name, sm.node_path]
    if node.name:
        out.append(node.name)
    mesh_name = asset.meshes[sm.mesh].name
    if mesh_name:
        out.append(mesh_name)
    return out


def names_match(names: list[str], selector: str) -> bool:
    """Whether a glob or ``re:`` selector matches any of ``names`` (``material:`` never does)."""
    if selector.startswith("re:"):
        pat = re.compile(selector[3:])
        return any(pat.search(c) for c in names)
    if selector.startswith("material:"):
        return False
    return any(fnmatchcase(c, selector) for c in names)


def _matches(asset: Asset, sm: SubMesh, selector: str) -> bool:
    if selector.startswith("material:"):
        prim = asset.primitive(sm)
        mat = asset.material_of(prim)
        return mat is not None and mat.name is not None and fnmatchcase(mat.name, selector[len("material:") :])
    return names_match(_candidates(asset, sm), selector)


def validate_selector(selector: str) -> str | None:
    """Return an error message for a malformed selector, else ``None``."""
    if not isinstance(selector, str) or not selector:
        return "selector must be a non-empty string"
    if selector.startswith("re:"):
        try:
            re.compile(selector[3:])
        except re.error as e:
            return f"invalid regular expression {selector[3:]!r}: {e}"
    return None


def select(
    asset: Asset,
    selectors: list[str] | str,
    exclude: list[str] | None = None,
    *,
    allow_empty: bool = False,
    source: str = "recipe",
    place: str = "select",
) -> list[SubMesh]:
    """Sub-meshes matching any selector and no exclude, in scene order.

    Raises
    ------
    InputError
        When nothing matches (unless ``allow_empty``), naming the closest sub-meshes.
    """
    if isinstance(selectors, str):
        selectors = [selectors]
    exclude = exclude or []
    for s in list(selectors) + list(exclude):
        msg = validate_selector(s)
        if msg:
            raise InputError(source, place, msg)
    subs = asset.submeshes()
    chosen = [sm for sm in subs if any(_matches(asset, sm, s) for s in selectors)]
    chosen = [sm for sm in chosen if not any(_matches(asset, sm, s) for s in exclude)]
    if not chosen and not allow_empty:
        names = sorted({sm.name for sm in subs})
        probe = " ".join(s.removeprefix("re:").removeprefix("material:").strip("*") for s in selectors)
        close = difflib.get_close_matches(probe, names, n=5, cutoff=0.0) if names else []
        raise InputError(
            source,
            place,
            f"{selectors!r} matches no sub-mesh; closest names: {', '.join(close) or '(asset has no meshes)'} (set allow_empty = true to allow this)",
        )
    return chosen
