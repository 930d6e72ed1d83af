"""Sub-mesh selection for recipe steps and budget parts.

Selectors (all case-sensitive, matched against the mesh name, the node name and the
node path, e.g. ``Armature/Body``):

* a glob: ``"Eyelash*"``, ``"*/Hair*"``; primitives of multi-primitive meshes are
  named ``Mesh#k`` so ``"Body#1"`` picks one primitive;
* ``"re:<regex>"``: a Python regular expression, searched (not anchored);
* ``"material:<glob>"``: by material name;
* ``"role:<role>"``: by part role (:mod:`pipeline.gltf.roles`: eyelashes, eyebrows, eyes,
  teeth, tongue, hair, head, body, clothing, accessory), so one recipe fits avatars
  from any exporter.

A selection that matches nothing is an error listing the closest names, because a
silently empty step is the most common recipe bug (a renamed sub-mesh).
"""

from __future__ import annotations

import difflib
import re
from fnmatch import fnmatchcase

from pipeline.errors import InputError
from pipeline.gltf.asset import Asset, SubMesh
from pipeline.gltf.roles import ROLES, is_merged, roles


def _candidates(asset: Asset, sm: SubMesh) -> list[str]:
    node = asset.nodes[sm.node]
    out = [sm.name, sm.node_path]
    if node.name:
        out.append(node.name)
    mesh_name = asset.meshes[sm.mesh].name
    if mesh_name:
        out.append(mesh_name)
    return out


def names_match(names: list[str], selector: str, role: str | None = None) -> bool:
    """Whether a selector matches any of ``names`` or, for ``role:``, ``role`` (``material:`` never does)."""
    if selector.startswith("re:"):
        pat = re.compile(selector[3:])
        return any(pat.search(c) for c in names)
    if selector.startswith("role:"):
        return role == selector[5:]
    if selector.startswith("material:"):
        return False
    return any(fnmatchcase(c, selector) for c in names)


def _matches(asset: Asset, sm: SubMesh, selector: str, role_map) -> bool:
    if selector.startswith("role:"):  # a merged draw's parts are counted from merged_from
        return not is_merged(asset, sm) and role_map()[sm.key].role == selector[5:]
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
    if selector.startswith("role:") and selector[5:] not in ROLES:
        close = difflib.get_close_matches(selector[5:], ROLES, n=1)
        hint = f" (did you mean role:{close[0]}?)" if close else ""
        return f"unknown role {selector[5:]!r}; roles: {', '.join(ROLES)}{hint}"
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
    found: list = []

    def role_map():  # classified once per call, and only when a role: selector asks
        if not found:
            found.append(roles(asset))
        return found[0]

    chosen = [sm for sm in subs if any(_matches(asset, sm, s, role_map) for s in selectors)]
    chosen = [sm for sm in chosen if not any(_matches(asset, sm, s, role_map) for s in exclude)]
    if not chosen and not allow_empty:
        raise InputError(source, place, _no_match(asset, subs, selectors, role_map))
    return chosen


def _no_match(asset: Asset, subs: list[SubMesh], selectors: list[str], role_map) -> str:
    """Why nothing matched: the closest names, and the roles present when a role was asked for."""
    names = sorted({sm.name for sm in subs})
    probe = " ".join(s.removeprefix("re:").removeprefix("material:").removeprefix("role:").strip("*") for s in selectors)
    close = difflib.get_close_matches(probe, names, n=5, cutoff=0.0) if names else []
    msg = f"{selectors!r} matches no sub-mesh; closest names: {', '.join(close) or '(asset has no meshes)'}"
    if subs and any(s.startswith("role:") for s in selectors):
        present = sorted({r.role for r in role_map().values()})
        msg += f"; roles present: {', '.join(present)} (see inspect --roles)"
    return msg + " (set allow_empty = true to allow this)"
