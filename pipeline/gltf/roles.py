"""Part roles: what each sub-mesh of an avatar is (eyelashes, teeth, hair, ...).

Recipes that name parts (``"Eyelashes*"``) fit one exporter; recipes that name roles
(``"role:eyelashes"``) fit all of them.  A role is found, in order of trust:

1. ``extras.role`` on the primitive, the mesh or the node: set by the tool's own ops
   (cards keep the role of what they replaced) or by an artist (Blender custom
   properties export as extras);
2. the names the exporters give: MakeHuman (``Eyelashes.eyelashes01``), Ready Player Me
   (``Wolf3D_Teeth``, ``EyeLeft``), VRoid/VRM (materials ``N00_000_00_FaceEyelash_00_FACE``),
   Mixamo (``Beta_Surface``), Character Creator (``CC_Base_Teeth``, material
   ``Std_Eyelash``) and MetaHuman (``eyelashes_lod0_mesh``).  Names are cut into words
   (camelCase, ``_``, ``.``, digits) and the longest matching keyword wins, so
   ``FaceEyelash`` is eyelashes, not head, and ``EyeWear`` an accessory, not eyes.  A
   primitive of a mesh with several is named by its material first (VRoid's ``Face``
   holds the lashes, brows, eyes and mouth as primitives);
3. geometry, for parts whose names say nothing (``mesh0``, ``Object_12``): where the
   part sits against the head and neck joints (or, without a skeleton, the top of the
   figure), how many separate shells it has and their shape (:func:`_by_geometry`).
"""

from __future__ import annotations

import re
from dataclasses import dataclass

import numpy as np

from pipeline.gltf.asset import Asset, SubMesh

ROLES = ("eyelashes", "eyebrows", "teeth", "tongue", "eyes", "hair", "accessory", "clothing", "head", "body")
"""Every role, in the order that breaks a tie between keywords of the same length."""

# A trailing "*" matches any word starting with the keyword ("hair*": hairback, hairs).
KEYWORDS: dict[str, tuple[str, ...]] = {
    "eyelashes": ("eyelash*", "lash*", "eyeline*", "lashline*"),
    "eyebrows": ("eyebrow*", "brow*"),
    "teeth": ("teeth*", "tooth*", "gum", "gums", "mouth*", "saliva"),
    "tongue": ("tongue*",),
    "eyes": ("eye*", "iris*", "pupil*", "cornea*", "sclera*", "tearline*"),
    "hair": ("hair*", "ponytail*", "bangs", "fringe", "braid*", "bun", "beard*", "moustache*", "mustache*", "sideburn*"),
    "accessory": (
        "glass*", "eyewear*", "spectacle*", "headwear*", "hat", "hats", "cap", "helmet*", "headphone*",
        "headband*", "hairclip*", "hairpin*", "earring*", "necklace*", "jewel*", "bracelet*", "watch*",
        "bag", "accessor*", "piercing*", "ribbon*", "horn*", "wing*",
    ),
    "clothing": (
        "cloth*", "outfit*", "top", "tops", "bottom*", "shirt*", "tshirt*", "sweater*", "jacket*", "coat*",
        "hoodie*", "dress*", "skirt*", "pant*", "trouser*", "jean*", "shorts", "shoe*", "boot*", "sneaker*",
        "footwear*", "sock*", "glove*", "suit*", "uniform*", "vest*", "blouse*", "sleeve*", "collar*", "scarf*",
        "legging*", "tights", "underwear*", "costume*", "garment*", "tunic*", "robe*", "kimono*", "belt*",
    ),
    "head": ("head*", "face*", "skull", "scalp", "eyelid*", "ear", "ears", "nose", "lip", "lips", "cartilage", "fuzz"),
    "body": ("body*", "skin*", "torso*", "arm", "arms", "leg", "legs", "hand*", "foot", "feet", "nail*", "alphasurface", "betasurface", "alphajoints", "betajoints"),
}

WEAK_WORDS = ("skin",)
"""Name words too vague to decide alone (gltfpack drops mesh names, leaving ``skin`` materials)."""

_WORDS = re.compile(r"[A-Z]+(?![a-z])|[A-Z]?[a-z]+|[0-9]+")
_HEAD_JOINT = re.compile(r"(^|[_:.\s])(j_bip_c_)?head$", re.I)
_NECK_JOINT = re.compile(r"(^|[_:.\s])(j_bip_c_)?neck[0-9]*$", re.I)
LEFT_EYE_JOINT = re.compile(r"^(j_adj_l_faceeye|lefteye|left_eye|eye[._ -]?l|l[._ -]?eye|eyeleft|eye_left)$", re.I)
"""Left eye joint names: VRM/RPM ``leftEye``/``LeftEye``, MakeHuman ``eye.L``, VRoid ``J_Adj_L_FaceEye``."""
RIGHT_EYE_JOINT = re.compile(r"^(j_adj_r_faceeye|righteye|right_eye|eye[._ -]?r|r[._ -]?eye|eyeright|eye_right)$", re.I)


@dataclass(frozen=True)
class Role:
    """The role of one sub-mesh and what gave it away (shown by ``inspect --roles``)."""

    role: str
    by: str  # "extras", "name: <word>", "material: <word>" or "geometry: <why>"


def words(name: str) -> list[str]:
    """Lower-case words of a name, plus each pair of neighbours joined (``Eye``+``Wear``)."""
    w = [m.lower() for m in _WORDS.findall(name)]
    return w + [a + b for a, b in zip(w, w[1:])]


def role_of_name(name: str) -> tuple[str, str] | None:
    """``(role, keyword)`` for the longest keyword matching a word of ``name``, else None."""
    best: tuple[int, int, str, str] | None = None
    for word in words(name or ""):
        for rank, role in enumerate(ROLES):
            for kw in KEYWORDS[role]:
                stem = kw.rstrip("*")
                if word == stem or (kw.endswith("*") and word.startswith(stem)):
                    cand = (-len(stem), rank, role, word)
                    best = cand if best is None or cand < best else best
    return None if best is None else (best[2], best[3])


def _by_extras(asset: Asset, sm: SubMesh) -> Role | None:
    for extras in (asset.primitive(sm).extras, asset.meshes[sm.mesh].extras, asset.nodes[sm.node].extras):
        r = extras.get("role") if isinstance(extras, dict) else None
        if isinstance(r, str) and r in ROLES:
            return Role(r, "extras")
    return None


def _by_name(asset: Asset, sm: SubMesh) -> Role | None:
    mesh = asset.meshes[sm.mesh]
    mat = asset.material_of(asset.primitive(sm))
    names = [("name", mesh.name), ("name", asset.nodes[sm.node].name), ("material", mat.name if mat else None)]
    if len(mesh.primitives) > 1:
        names = names[2:] + names[:2]
    for kind, name in names:
        hit = role_of_name(name) if name else None
        if hit:
            return Role(hit[0], f"{kind}: {hit[1]}")
    return None


def _by_merge(asset: Asset, sm: SubMesh) -> Role | None:
    """A merged draw holds many roles: it is reported by the one with the most triangles."""
    sources = asset.primitive(sm).extras.get("merged_from")
    if not isinstance(sources, list) or not sources:
        return None
    count: dict[str, int] = {}
    for src in sources:
        if isinstance(src, dict) and src.get("role") in ROLES:
            count[src["role"]] = count.get(src["role"], 0) + int(src.get("triangles", 0))
    if not count:
        return None
    main = max(count, key=lambda r: (count[r], -ROLES.index(r)))
    return Role(main, "merged: " + ", ".join(f"{r} {n}" for r, n in sorted(count.items(), key=lambda kv: -kv[1])))


def is_merged(asset: Asset, sm: SubMesh) -> bool:
    """Whether ``sm`` is a merged draw (its parts' roles live in ``extras.merged_from``)."""
    return bool(asset.primitive(sm).extras.get("merged_from"))


def roles(asset: Asset) -> dict[tuple[int, int, int], Role]:
    """The role of every sub-mesh, keyed by :attr:`SubMesh.key`.

    A part known only by a weak word (:data:`WEAK_WORDS`: a ``skin`` material covers the
    head as often as the hands) is asked of geometry too, which wins when it says head or body.
    """
    out: dict[tuple[int, int, int], Role] = {}
    unnamed, weak = [], {}
    for sm in asset.submeshes():
        r = _by_merge(asset, sm) or _by_extras(asset, sm) or _by_name(asset, sm)
        if r is None or r.by.split(": ")[-1] in WEAK_WORDS:
            unnamed.append(sm)
            weak[sm.key] = r
        else:
            out[sm.key] = r
    if unnamed:
        for key, g in _by_geometry(asset, unnamed).items():
            w = weak.get(key)
            out[key] = g if w is None or g.role in ("head", "body") else w
    return out


@dataclass
class _Part:
    """Rest-pose facts of one sub-mesh that :func:`_by_geometry` decides from."""

    sm: SubMesh
    lo: np.ndarray
    hi: np.ndarray
    shells: np.ndarray  # (k, 3) bounding-box extents of each connected shell
    joint_role: str | None  # the role named by the joint most vertices follow


def _rest_points(asset: Asset, sm: SubMesh, world: np.ndarray) -> tuple[np.ndarray, np.ndarray | None]:
    """World rest positions and, for a skinned part, the node each vertex follows most."""
    prim = asset.primitive(sm)
    p = np.asarray(prim.positions, np.float64)
    skin = asset.nodes[sm.node].skin
    if skin is None or "JOINTS_0" not in prim.attributes or "WEIGHTS_0" not in prim.attributes:
        m = world[sm.node]
        return p @ m[:3, :3].T + m[:3, 3], None
    s = asset.skins[skin]
    slot = np.argmax(prim.attributes["WEIGHTS_0"], axis=1)
    dom = prim.attributes["JOINTS_0"][np.arange(len(p)), slot].astype(np.int64)
    dom = np.clip(dom, 0, len(s.joints) - 1)
    mats = world[np.asarray(s.joints)] @ np.asarray(s.inverse_bind_matrices)
    m = mats[dom]
    return np.einsum("nij,nj->ni", m[:, :3, :3], p) + m[:, :3, 3], np.asarray(s.joints)[dom]


def neck_joints(asset: Asset) -> list[int]:
    """Nodes named as a neck joint (``neck``, ``Neck``, ``neck01``, VRoid ``J_Bip_C_Neck``)."""
    return [i for i, n in enumerate(asset.nodes) if n.name and _NECK_JOINT.search(n.name)]


def head_region_mask(asset: Asset, sm: SubMesh, world: np.ndarray | None = None) -> np.ndarray | None:
    """Per triangle: does it belong to the head as a viewer sees it?  None without a neck joint.

    Counted by the skeleton, not by part names, so that nothing escapes by being named
    otherwise (the eyes, a fringe merged into the body): a triangle is in the head when
    its centroid at rest lies above the lowest neck joint, or when at least two of its
    vertices follow the neck or a joint below it (head, jaw, eyes) most.
    """
    necks = neck_joints(asset)
    if not necks:
        return None
    world = asset.world_matrices() if world is None else world
    tris = asset.primitive(sm).triangles()
    pts, dom = _rest_points(asset, sm, world)
    if len(tris) == 0:
        return np.zeros(0, bool)
    inside = pts[tris].mean(axis=1)[:, 1] > min(world[i][1, 3] for i in necks)
    if dom is not None:
        inside |= np.isin(dom[tris], sorted(_subtree(asset, necks))).sum(axis=1) >= 2
    return inside


def _subtree(asset: Asset, roots: list[int]) -> set[int]:
    out, stack = set(), list(roots)
    while stack:
        n = stack.pop()
        if n not in out:
            out.add(n)
            stack.extend(asset.nodes[n].children or [])
    return out


def _shells(points: np.ndarray, tris: np.ndarray) -> np.ndarray:
    """Bounding-box extents of each connected shell of a triangle list."""
    from scipy.sparse import coo_matrix  # only parts whose names say nothing need it
    from scipy.sparse.csgraph import connected_components

    n = len(points)
    if len(tris) == 0:
        return np.zeros((0, 3))
    e = np.concatenate([tris[:, [0, 1]], tris[:, [1, 2]]])
    graph = coo_matrix((np.ones(len(e)), (e[:, 0], e[:, 1])), shape=(n, n))
    _, label = connected_components(graph, directed=False)
    used = np.unique(tris)
    lab, pts = label[used], points[used]
    order = np.argsort(lab, kind="stable")
    lab, pts = lab[order], pts[order]
    starts = np.flatnonzero(np.r_[True, lab[1:] != lab[:-1]])
    return np.maximum.reduceat(pts, starts) - np.minimum.reduceat(pts, starts)


def _part(asset: Asset, sm: SubMesh, world: np.ndarray, classify: bool) -> _Part:
    """A part's bounds; its shells and joint role too when ``classify`` (the figure needs
    only the bounds of the parts already named)."""
    pts, dom = _rest_points(asset, sm, world)
    tris = asset.primitive(sm).triangles()
    used = pts[np.unique(tris)] if len(tris) else pts
    if len(used) == 0:
        used = np.zeros((1, 3))
    joint_role = None
    if classify and dom is not None and len(dom):
        node = np.bincount(dom).argmax()
        hit = role_of_name(asset.nodes[node].name or "")
        joint_role = hit[0] if hit else None
    shells = _shells(pts, tris) if classify else np.zeros((0, 3))
    return _Part(sm, used.min(0), used.max(0), shells, joint_role)


@dataclass
class _Figure:
    """Where the head is: its floor (the neck joint), crown, eye height and eye size."""

    bottom: float
    top: float
    floor: float
    eye_y: float
    eye_r: float

    @property
    def height(self) -> float:
        return max(self.top - self.bottom, 1e-6)

    @property
    def head(self) -> float:
        return max(self.top - self.floor, 1e-6)


def _joint_y(asset: Asset, world: np.ndarray, pattern: re.Pattern, pick) -> float | None:
    ys = [world[i][1, 3] for i, n in enumerate(asset.nodes) if n.name and pattern.search(n.name)]
    return float(pick(ys)) if ys else None


def _figure(asset: Asset, world: np.ndarray, parts: list[_Part]) -> _Figure:
    """Head landmarks from the neck, head and eye joints, else from adult proportions."""
    bottom = min(float(p.lo[1]) for p in parts)
    top = max(float(p.hi[1]) for p in parts)
    h = max(top - bottom, 1e-6)
    neck = _joint_y(asset, world, _NECK_JOINT, min)
    head = _joint_y(asset, world, _HEAD_JOINT, min)
    floor = neck if neck is not None else (head - 0.05 * h if head is not None else top - 0.16 * h)
    eyes = [i for i, n in enumerate(asset.nodes) if n.name and (LEFT_EYE_JOINT.match(n.name) or RIGHT_EYE_JOINT.match(n.name))]
    if len(eyes) >= 2:
        pos = np.array([world[i][:3, 3] for i in eyes])
        eye_y, eye_r = float(pos[:, 1].mean()), float(np.ptp(pos[:, 0])) / 4
    else:
        eye_y, eye_r = floor + 0.6 * (top - floor), 0.016 * h / 1.7
    return _Figure(bottom, top, floor, eye_y, max(eye_r, 1e-6))


def _head_role(p: _Part, fig: _Figure) -> tuple[str, str]:
    """Role of a part that lies in the head, by its shells and where it sits against the eyes."""
    cy, ext = float(p.lo[1] + p.hi[1]) / 2, p.hi - p.lo
    size = p.shells.max(axis=1) if len(p.shells) else np.zeros(1)
    small = float(np.median(size)) < 0.06 * fig.head
    if len(p.shells) >= 8 and small and cy < fig.eye_y - 0.1 * fig.head:
        return "teeth", f"{len(p.shells)} small shells below the eyes"
    if 2 <= len(p.shells) <= 6:
        big = p.shells[np.argsort(size)[-2:]]
        if (big.min(axis=1) > 0.6 * big.max(axis=1)).all() and abs(cy - fig.eye_y) < 2 * fig.eye_r:
            return "eyes", "a pair of round shells at eye height"
    if ext[1] < 0.1 * fig.head and abs(cy - fig.eye_y) < 0.1 * fig.head:
        if cy - fig.eye_y > 0.5 * fig.eye_r:
            return "eyebrows", "a thin strip above the eyes"
        return "eyelashes", "a thin strip along the eyes"
    if len(p.shells) == 1 and cy < fig.eye_y - 0.1 * fig.head and ext[0] < 0.3 * fig.head:
        return "tongue", "one small shell in the mouth"
    if p.hi[1] >= fig.top - 0.02 * fig.height:
        if len(p.shells) >= 4:
            return "hair", f"{len(p.shells)} shells over the crown"
        return "head", "one surface up to the crown"
    return "accessory", "a part of the head that is nothing else"


def _in_head(p: _Part, fig: _Figure) -> bool:
    return float(p.hi[1] - fig.floor) >= 0.6 * max(float(p.hi[1] - p.lo[1]), 1e-9)


def _by_geometry(asset: Asset, subs: list[SubMesh]) -> dict[tuple[int, int, int], Role]:
    """Roles of unnamed parts from their place on the figure and the shape of their shells."""
    world = asset.world_matrices()
    wanted = {sm.key for sm in subs}
    parts = [_part(asset, sm, world, sm.key in wanted) for sm in asset.submeshes()]
    fig = _figure(asset, world, parts)
    tall = [p for p in parts if p.hi[1] - p.lo[1] >= 0.4 * fig.height]
    body = max(tall, key=lambda p: float(p.hi[1]), default=None)
    out = {}
    for p in parts:
        if p.sm.key not in wanted:
            continue
        if p.joint_role in ("eyes", "tongue"):
            role, why = p.joint_role, f"follows the {p.joint_role} joints"
        elif _in_head(p, fig):
            role, why = _head_role(p, fig)
        else:
            role, why = _body_role(p, body, tall)
        out[p.sm.key] = Role(role, f"geometry: {why}")
    return out


def _body_role(p: _Part, body: _Part | None, tall: list[_Part]) -> tuple[str, str]:
    """Role of a part below the head: the tallest-reaching tall part is the body."""
    if body is not None and p is body:
        return "body", "the tall part that reaches the neck"
    if p.joint_role == "body":
        return "body", "follows the hand, arm or leg joints"
    if tall:
        lo = np.min([t.lo for t in tall], axis=0)
        hi = np.max([t.hi for t in tall], axis=0)
        if (p.lo[:2] <= hi[:2]).all() and (p.hi[:2] >= lo[:2]).all():
            return "clothing", "wraps the body"
    return "accessory", "away from the body"
