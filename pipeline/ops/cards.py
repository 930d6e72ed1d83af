"""``cards``: replace eyelashes, teeth or other thin structures with baked curved cards.

Section 4.1 of the paper: 17,356 polygons of lash tubes became four curved surfaces
(660 polygons) with an opacity map, and 8,000+ polygons of teeth became one curved
surface with colour and opacity maps made from renders of the original (440).  This
op does that automatically: :mod:`pipeline.mesh.cardfit` finds the groups and fits one
curved grid per group, :mod:`pipeline.texture.bake` bakes colour and coverage from the
original geometry by ray casting and carries skin weights and morph deltas, so the
cards stay on the same node and skin and follow the head, the jaw and the
blink/brow morphs (the mesh's morph targets keep their names and order).

Each selected sub-mesh becomes one primitive of cards with a new material (double
sided, ``MASK`` or ``BLEND``), texture and image appended to the asset; materials,
textures and images that nothing uses any more are pruned.
"""

from __future__ import annotations

import copy
import re
from typing import Literal

import numpy as np
from pydantic import Field, field_validator

from pipeline.anim.skinning import joint_matrices, posed_positions
from pipeline.files import safe_stem
from pipeline.gltf.asset import Asset, Material, Primitive, Sampler, SubMesh, Texture, TextureRef
from pipeline.gltf.asset import Image as AssetImage
from pipeline.gltf.extensions import texture_image
from pipeline.gltf.roles import ROLES
from pipeline.mesh import cardfit
from pipeline.mesh.prune import prune
from pipeline.ops.base import OpContext, OpError, StepOptions
from pipeline.texture import bake as bakemod
from pipeline.texture.images import decode_image, encode_png, write_rgba

NAME = "cards"

_DEFAULTS = {  # kind -> (columns, rows, alpha mode, groups, baked shading)
    "eyelashes": (16, 5, "BLEND", "lids", 0.0),
    "teeth": (22, 4, "MASK", "arches", 1.0),  # lower card: 4 labial + 2 wrap rows
    "strip": (16, 4, "MASK", "single", 0.0),
}


class Options(StepOptions):
    """Options of ``cards``; ``None`` means the per-kind default named in each field."""

    op: Literal["cards"] = Field(description="Replace the selected thin structures with curved cards baked from them.")
    kind: Literal["eyelashes", "teeth", "strip"] = Field(
        description="What the selection is: `eyelashes` (cards per lid), `teeth` (an upper and a lower arch) or `strip` (general swept cards). Required."
    )
    columns: int | None = Field(None, ge=1, le=256, description="Grid columns per card (along the lid / arch / strip). Default: eyelashes 16, teeth 22, strip 16.")
    rows: int | None = Field(None, ge=1, le=64, description="Grid rows per card (root to tip / gum to edge / across). Default: eyelashes 5, teeth 4 (the lower card adds `wrap_rows`), strip 4.")
    groups: Literal["auto", "lids", "eyes", "arches", "single", "components"] = Field(
        "auto",
        description="Grouping: `lids` (upper and lower of each eye, up to four cards), `eyes` (one per eye), `arches` (teeth: upper and lower), `single` (one card), `components` (one per connected piece). Default `auto` = lids / arches / single by kind.",
    )
    eyes: list[list[float]] | None = Field(None, description="Eyeball centres [[x, y, z] left, [x, y, z] right] in world metres, overriding detection. Default: detected.")
    eye_joints: list[str] | None = Field(
        None, description="Names of the [left, right] eye joints. Default: VRM leftEye/rightEye, else nodes named like leftEye or eye.L/eye.R."
    )
    eye_meshes: list[str] = Field(
        default_factory=lambda: ["eyes*", "*/eyes*", "*eyeball*"],
        description="Case-insensitive globs of eye sub-meshes used when no eye joints exist. Default ['eyes*', '*/eyes*', '*eyeball*'].",
    )
    jaw_joint: str | None = Field(None, description="Jaw joint name; its influence splits lower from upper teeth. Default: VRM jaw, else a joint named like 'jaw'.")
    up: tuple[float, float, float] = Field((0.0, 1.0, 0.0), description="World up direction of the head. Default [0, 1, 0] (glTF +Y).")
    texture_size: int = Field(512, description="Width and height in pixels of the baked RGBA atlas (power of two, 16..8192). Default 512.")
    supersample: int = Field(3, ge=1, le=8, description="Rays per texel per axis (supersample**2 per texel, each cast both ways). Default 3.")
    alpha_mode: Literal["MASK", "BLEND"] | None = Field(None, description="Material alphaMode of the cards. Default: eyelashes BLEND, teeth and strip MASK.")
    alpha_cutoff: float = Field(0.5, gt=0, lt=1, description="alphaCutoff for MASK. Default 0.5.")
    double_sided: bool | None = Field(
        None,
        description="Material doubleSided. Default: MASK cards double-sided, BLEND cards single-sided (clients such as three.js draw a "
        "double-sided blended material in two passes, back faces first; lash cards face out, so their back faces show only edge-on).",
    )
    margin: float = Field(0.08, ge=0, le=0.5, description="Extra card extent on each side, as a fraction of the fitted extent, so no lash tip falls off. Default 0.08.")
    ray_distance: float | None = Field(None, gt=0, description="How far bake rays travel each way from a card, in metres. Default: from the spread of the source about each card.")
    offset: float = Field(
        0.0, ge=0, description="Teeth: distance in metres the arch card sits in front of the teeth's outer envelope (more can poke through the lips). Default 0."
    )
    wrap_rows: int = Field(
        2,
        ge=0,
        le=16,
        description="Teeth: extra rows that bend an arch card over the biting edge and inwards over the crowns, so an opened jaw shows baked crown tops. 0 = labial face only. Default 2.",
    )
    wrap: Literal["lower", "both", "none"] = Field("lower", description="Teeth: which arch cards get the `wrap_rows` (the lower crowns' tops face the camera when the jaw opens). Default lower.")
    never_increase: bool = Field(True, description="Use fewer columns (and rows) when the cards would have as many triangles as the source. Default true.")
    min_saving: float = Field(
        0.25,
        ge=0,
        lt=1,
        description="Keep a part as it is when the cards would save less than this fraction of its triangles: lashes that are already cards (MakeHuman) would only lose their look. Default 0.25.",
    )
    shading: float | None = Field(
        None, ge=0, le=1, description="Baked relief shading in [0, 1]: colour x (1 - k + k |cos|) of ray and hit face, so gaps between teeth stay dark on a smooth card. Default: teeth 1, others 0."
    )
    write_textures: bool = Field(True, description="Also write each baked atlas as PNG (OpenImageIO) into the run's output folder. Default true.")

    @field_validator("texture_size")
    @classmethod
    def _pow2(cls, v: int) -> int:
        if v < 16 or v > 8192 or v & (v - 1):
            raise ValueError("texture_size must be a power of two between 16 and 8192")
        return v

    @field_validator("eyes")
    @classmethod
    def _eyes(cls, v):
        if v is not None and (len(v) != 2 or any(len(p) != 3 for p in v)):
            raise ValueError("eyes must be two [x, y, z] points: [left, right]")
        return v

    def resolved(self) -> tuple[int, int, str, str, float]:
        """(columns, rows, alpha mode, groups, shading) with the per-kind defaults filled in."""
        c, r, a, g, sh = _DEFAULTS[self.kind]
        return (self.columns or c, self.rows or r, self.alpha_mode or a, g if self.groups == "auto" else self.groups, sh if self.shading is None else self.shading)


# --------------------------------------------------------------------------- helpers
def _eye_centres(asset: Asset, options: Options, world: np.ndarray, exclude: set) -> tuple[np.ndarray, str]:
    """(2, 3) eye centres [left, right] in world space and where they came from."""
    if options.eyes is not None:
        return np.asarray(options.eyes, dtype=np.float64), "option"
    try:
        j = cardfit.find_eye_joints(asset, options.eye_joints)
    except KeyError as e:
        raise OpError(f"cards: {e.args[0]}") from None
    if j is not None:
        return np.stack([world[j[0]][:3, 3], world[j[1]][:3, 3]]), f"joints {asset.nodes[j[0]].name}, {asset.nodes[j[1]].name}"
    sms = cardfit.find_eye_meshes(asset, options.eye_meshes, exclude)
    if sms:
        pts = np.concatenate([posed_positions(asset, sm, world) for sm in sms])
        try:
            e = cardfit.eye_centres_from_points(pts)
        except ValueError as err:
            raise OpError(f"cards: eye meshes {[s.name for s in sms]}: {err}") from None
        # [left, right]: left is +lateral of a frame facing the default forward; the
        # lash fit re-derives forward from the geometry, so only consistency matters
        if (e[0] - e[1])[0] < 0:
            e = e[::-1]
        return e, "meshes " + ", ".join(s.name for s in sms)
    raise OpError("cards: cannot find the eyes (no eye joints such as leftEye/eye.L and no eye sub-mesh matching eye_meshes); set `eyes` or `eye_joints`")


def _jaw_influence(asset: Asset, node_skin: int | None, prim: Primitive, options: Options) -> np.ndarray | None:
    """Per-vertex weight of the jaw joint and its descendants (None without a jaw)."""
    if node_skin is None or "JOINTS_0" not in prim.attributes or "WEIGHTS_0" not in prim.attributes:
        return None
    skin = asset.skins[node_skin]
    jaw = None
    if options.jaw_joint is not None:
        idx = [i for i, n in enumerate(asset.nodes) if n.name == options.jaw_joint]
        if not idx:
            raise OpError(f"cards: jaw_joint {options.jaw_joint!r} is not a node")
        jaw = idx[0]
    else:
        jaw = cardfit.vrm_bone_nodes(asset).get("jaw")
        if jaw is None:
            for j in skin.joints:
                if re.search(r"jaw", asset.nodes[j].name or "", re.I):
                    jaw = j
                    break
    if jaw is None:
        return None
    below = {jaw}
    stack = [jaw]
    while stack:
        for c in asset.nodes[stack.pop()].children:
            if c not in below:
                below.add(c)
                stack.append(c)
    is_jaw = np.array([j in below for j in skin.joints] + [False])
    J = prim.attributes["JOINTS_0"].astype(np.int64)
    J = np.where(J < len(skin.joints), J, len(skin.joints))
    return (prim.attributes["WEIGHTS_0"] * is_jaw[J]).sum(axis=1)


def _bake_source(asset: Asset, prim: Primitive, P: np.ndarray, tris: np.ndarray) -> bakemod.BakeSource:
    mat = asset.material_of(prim) or Material()
    tex = uv = None
    ref = mat.base_color_texture
    if ref is not None and 0 <= ref.index < len(asset.textures):
        src = texture_image(asset.textures[ref.index])
        if src is not None and 0 <= src < len(asset.images):
            tex = decode_image(asset, src)
            uv = prim.attributes.get(f"TEXCOORD_{ref.tex_coord}")
            if uv is None:
                tex = None
    return bakemod.BakeSource(
        positions=P,
        triangles=tris.astype(np.int64),
        uv=uv,
        colors=prim.attributes.get("COLOR_0"),
        factor=tuple(mat.base_color_factor),
        texture=tex,
        alpha_mode=mat.alpha_mode,
        alpha_cutoff=mat.alpha_cutoff,
    )


def _card_extras(prim: Primitive, kind: str) -> dict:
    """The source's extras, with its role kept as ``extras.role``: cards look nothing like the
    lashes or teeth they replace, so a later ``role:`` selector could not tell from geometry."""
    extras = dict(prim.extras)
    if kind in ROLES:
        extras["role"] = kind
    return extras


def _fit(kind: str, P, tris, cols, rows, groups, options: Options, eyes, frame, lower_w) -> list[cardfit.Card]:
    if kind == "eyelashes" and groups in ("lids", "eyes"):
        hint = P[np.unique(tris)].mean(axis=0) - eyes.mean(axis=0)
        fr = cardfit.make_frame(options.up, eyes[0] - eyes[1], hint)
        return cardfit.eyelash_cards(P, tris, eyes, fr, cols, rows, groups, options.margin, options.ray_distance)
    if kind == "teeth" and groups == "arches":
        return cardfit.teeth_cards(P, tris, frame, lower_w, cols, rows, options.offset, min(options.margin, 0.05), options.ray_distance, options.wrap_rows, options.wrap)
    mode = "components" if groups == "components" else "single"
    return cardfit.strip_cards(P, tris, cols, rows, mode, options.margin, options.ray_distance, facing=frame.forward)


def _to_local(asset: Asset, sm: SubMesh, world: np.ndarray, pos_w: np.ndarray, nrm_w: np.ndarray, attrs: dict) -> tuple[np.ndarray, np.ndarray]:
    """World rest-pose card vertices -> the primitive's own space.

    Skinned: invert each vertex's blended rest-pose skinning matrix (its carried
    weights), so skinning the cards in the rest pose puts them exactly where they
    were fitted.  Unskinned: invert the node's world matrix.
    """
    node = asset.nodes[sm.node]
    if node.skin is not None and "JOINTS_0" in attrs:
        mats = joint_matrices(asset, node.skin, world)
        w = attrs["WEIGHTS_0"].astype(np.float64)
        M = np.einsum("nk,nkij->nij", w, mats[attrs["JOINTS_0"].astype(np.int64)])
        ok = np.abs(np.linalg.det(M[:, :3, :3])) > 1e-12
        M[~ok] = world[sm.node]
    else:
        M = np.broadcast_to(world[sm.node], (len(pos_w), 4, 4))
    inv = np.linalg.inv(M)
    p = np.einsum("nij,nj->ni", inv[:, :3, :3], pos_w) + inv[:, :3, 3]
    n = np.einsum("nji,nj->ni", M[:, :3, :3], nrm_w)  # M^T n (inverse transpose of inv)
    n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-12)
    return p.astype(np.float32), n.astype(np.float32)


def _own_mesh(asset: Asset, sm: SubMesh) -> int:
    """Index of a mesh only this node uses (copying a shared one first)."""
    users = sum(1 for n in asset.nodes if n.mesh == sm.mesh)
    if users <= 1:
        return sm.mesh
    asset.meshes.append(copy.deepcopy(asset.meshes[sm.mesh]))
    asset.nodes[sm.node].mesh = len(asset.meshes) - 1
    return len(asset.meshes) - 1


# ------------------------------------------------------------------------------- op
def card_submesh(asset: Asset, sm: SubMesh, options: Options, world: np.ndarray | None = None, exclude: set | None = None) -> dict:
    """Replace one sub-mesh's primitive with baked cards; returns its metrics.

    Returns a dict with ``name, cards, labels, triangles_before, triangles_after,
    bake_seconds, rays, engine, coverage_m2, rgba`` (the baked float atlas, popped by
    :func:`run` before reporting).
    """
    world = asset.world_matrices() if world is None else world
    prim = asset.primitive(sm)
    tris = prim.triangles().astype(np.int64)
    if len(tris) == 0:
        raise OpError(f"cards: {sm.name} has no triangles")
    P = posed_positions(asset, sm, world)
    cols, rows, alpha_mode, groups, shading = options.resolved()
    kind = options.kind
    eyes = None
    if kind == "eyelashes" and groups in ("lids", "eyes"):
        eyes, _ = _eye_centres(asset, options, world, exclude or {sm.key})
    lateral = None
    if kind == "teeth":
        try:
            j = cardfit.find_eye_joints(asset, options.eye_joints)
        except KeyError:
            j = None
        if j is not None:
            lateral = world[j[0]][:3, 3] - world[j[1]][:3, 3]
    frame = cardfit.make_frame(options.up, lateral)
    lower_w = _jaw_influence(asset, asset.nodes[sm.node].skin, prim, options) if kind == "teeth" else None
    cards = _fit(kind, P, tris, cols, rows, groups, options, eyes, frame, lower_w)
    if not cards:
        raise OpError(f"cards: {sm.name}: no card could be fitted")
    n_src = len(tris)
    if options.never_increase and sum(c.triangle_count for c in cards) >= n_src:
        per = n_src // len(cards)  # triangles allowed per card (strictly fewer overall)
        r2 = max(1, min(rows, per // 6))
        c2 = max(1, (per - 1) // (2 * r2))
        cards = _fit(kind, P, tris, c2, r2, groups, options, eyes, frame, lower_w)
    n_cards = sum(c.triangle_count for c in cards)
    if n_src - n_cards < options.min_saving * n_src:
        note = f"kept: {n_cards} triangles of cards would save less than {options.min_saving:.0%} of its {n_src}"
        return {"name": sm.name, "cards": 0, "kept": note, "triangles_before": int(n_src), "triangles_after": int(n_src), "bake_seconds": 0.0, "rgba": None}
    size = options.texture_size
    cardfit.pack_atlas(cards, size, gutter=max(2, size // 128))
    mesh = cardfit.card_mesh(cards, size)
    src = _bake_source(asset, prim, P, tris)
    res = bakemod.bake(cards, src, size, options.supersample, shading)

    node = asset.nodes[sm.node]
    n_joints = len(asset.skins[node.skin].joints) if node.skin is not None else 0
    groups_v = [(np.nonzero(mesh["card"] == k)[0], c.faces) for k, c in enumerate(cards)]
    carried, targets = bakemod.carry_attributes(mesh["POSITION"], P, tris, prim.attributes if node.skin is not None else {}, prim.targets, n_joints, groups_v)
    pos_l, nrm_l = _to_local(asset, sm, world, mesh["POSITION"], mesh["NORMAL"], carried)
    attrs = {"POSITION": pos_l, "NORMAL": nrm_l, "TEXCOORD_0": mesh["TEXCOORD_0"].astype(np.float32)}
    attrs.update(carried)

    old = asset.material_of(prim) or Material()
    asset.images.append(AssetImage(data=encode_png(res.rgba), mime_type="image/png", name=f"{sm.name}_cards"))
    asset.samplers.append(Sampler(mag_filter=9729, min_filter=9987, wrap_s=33071, wrap_t=33071, name=f"{sm.name}_cards"))
    asset.textures.append(Texture(source=len(asset.images) - 1, sampler=len(asset.samplers) - 1, name=f"{sm.name}_cards"))
    asset.materials.append(
        Material(
            name=f"{old.name or sm.name}_cards",
            base_color_texture=TextureRef(len(asset.textures) - 1),
            metallic_factor=0.0,
            roughness_factor=float(old.roughness_factor),
            alpha_mode=alpha_mode,
            alpha_cutoff=options.alpha_cutoff,
            double_sided=alpha_mode != "BLEND" if options.double_sided is None else options.double_sided,
        )
    )
    new = Primitive(
        attributes=attrs,
        indices=mesh["triangles"].reshape(-1).astype(np.uint32),
        material=len(asset.materials) - 1,
        targets=targets,
        extras=_card_extras(prim, options.kind),
    )
    mi = _own_mesh(asset, sm)
    asset.meshes[mi].primitives[sm.primitive] = new
    return {
        "name": sm.name,
        "cards": len(cards),
        "labels": [c.label for c in cards],
        "grid": [[c.rows, c.cols] for c in cards],
        "triangles_before": int(n_src),
        "triangles_after": int(len(mesh["triangles"])),
        "bake_seconds": round(res.seconds, 3),
        "rays": int(res.rays),
        "engine": res.engine,
        "coverage_m2": {k: round(v, 9) for k, v in res.coverage.items()},
        "rgba": res.rgba,
    }


def run(asset: Asset, targets: list[SubMesh], options: Options, ctx: OpContext) -> dict:
    world = asset.world_matrices()
    exclude = {sm.key for sm in targets}
    per = []
    for k, sm in enumerate(targets):
        ctx.report_progress(k / max(1, len(targets)), f"cards: {sm.name}")
        m = card_submesh(asset, sm, options, world, exclude)
        rgba = m.pop("rgba")
        if rgba is not None and options.write_textures and ctx.out_dir is not None:
            name = f"cards_{safe_stem(sm.name, 'cards')}.png"
            ctx.out_dir.mkdir(parents=True, exist_ok=True)
            write_rgba(ctx.out_dir / name, rgba)
            m["texture_file"] = name
        per.append(m)
    pruned = prune(asset)
    return {
        "kind": options.kind,
        "cards": sum(m["cards"] for m in per),
        "triangles_before": sum(m["triangles_before"] for m in per),
        "triangles_after": sum(m["triangles_after"] for m in per),
        "bake_seconds": round(sum(m["bake_seconds"] for m in per), 3),
        "submeshes": per,
        "pruned": pruned,
    }
