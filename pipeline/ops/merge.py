"""``merge``: one draw call per render state, with texture atlases.

Real-time renderers are fastest when big batches go to the GPU at once; an offline
avatar has a draw call per sub-mesh (eyes, lashes, teeth, hair, clothes ...).  This op
merges the selected sub-meshes into one primitive per *render state*: alpha mode (and
cutoff for MASK), double-sidedness, skinned or not (and the set of material extension
names, since e.g. an unlit material cannot share a shader with a lit one).  Different
materials are reconciled by a texture atlas (:mod:`pipeline.texture.atlas`).

What has to stay right:

* **Skinning.**  Joints are remapped to one joint list (one skin).  Skinned vertices
  stay in bind space (glTF ignores a skinned mesh node's transform); where two skins
  bind a shared joint differently, vertices are moved into the kept bind.
* **Rigid parts.**  A non-skinned part under a joint node (glasses under ``head``)
  is weighted fully to its nearest ancestor joint, its vertices put in that joint's
  bind space, so it follows the skeleton in the merged skinned draw.
* **Static parts.**  Their node's world matrix is baked into positions, normals
  (inverse transpose) and tangents; a mirroring matrix flips the winding back.
* **Morph targets** merge by name (``mesh.target_names``): a part lacking a target
  gets zero deltas; POSITION, NORMAL and TANGENT deltas all carry over; default and
  animated weights are remapped to the merged mesh.
* **Scene.**  Skinned primitives go on one node with the skin, static ones on one
  node at the scene root; emptied mesh nodes are removed, joints always kept.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass, field
from typing import Literal

import numpy as np
from pydantic import Field

from pipeline.gltf.asset import Asset, Image, Material, Mesh, Node, Primitive, Sampler, Skin, SubMesh, Texture, TextureRef
from pipeline.ops.base import OpContext, OpError, StepOptions
from pipeline.texture import atlas as atl

NAME = "merge"
TRANSFORM_PATHS = ("translation", "rotation", "scale", "matrix")


class Options(StepOptions):
    """Options of ``merge``."""

    op: Literal["merge"] = Field(description="Merge sub-meshes into one draw call per render state (alpha mode, double-sided, skinned).")
    atlas: bool = Field(True, description="Build a texture atlas so different materials merge. If false, only parts sharing a material merge. Default true.")
    max_atlas_size: int = Field(2048, ge=16, le=16384, description="Largest atlas side in texels (power of two chosen up to this). Default 2048.")
    padding: int = Field(16, ge=0, le=256, description="Gutter in texels around each chart, filled with the chart's own content; 16 keeps mip level 3 free of bleeding. Default 16.")
    min_density: float = Field(
        1.0, gt=0, le=1, description="Smallest texel density ratio (atlas/source, linear) accepted for a smaller atlas; below it the largest size is used. Default 1.0."
    )
    square_atlas: bool = Field(False, description="Force a square atlas (Ready Player Me wants square power-of-two textures). Default false (2:1 allowed).")
    box_max_tiles: float = Field(
        4.0, gt=0, description="UV area in tiles above which a repeating (wrapping) source is unwrapped with xatlas and its pattern baked, instead of boxed. Default 4."
    )
    repeat_priority: bool = Field(
        True,
        description="When the atlas is full, parts that fit in one texture tile (face, eyes, hands) keep their texel density and baked-out repeating "
        "patterns (knit unwrapped over hundreds of tiles) take the space left, at a lower density (see the texel-density report). If false, one "
        "uniform scale for all. Default true.",
    )
    mip_padding: int = Field(
        64,
        ge=0,
        le=512,
        description="Widest gutter (texels) tried for boxed charts, halving down to `padding`, taken where it costs no density: a small texture "
        "seen at deep mips (eye, teeth) then averages only itself, as in the source. Default 64.",
    )
    mip_align: int = Field(
        64,
        ge=0,
        le=1024,
        description="Boxes stored at a whole mip level (density 1, 1/2, ...) are texel copies placed so the source's texel grid is aligned to "
        "this many atlas texels: the atlas's mips then average the same texels as the source's. 0 disables. Default 64.",
    )
    overdense: float = Field(
        2.0,
        ge=0,
        description="Boxed parts with more than this many times the texels per metre of the densest large part (the head's skin) are stored at "
        "the power-of-two density that brings them under it (eyelashes, eyes: seen only at deep mips, which otherwise reach past their gutter). "
        "0 disables. Default 2.",
    )
    rigid_attach: bool = Field(True, description="Weight non-skinned parts under a joint (glasses, hats) rigidly to that joint and merge them with the skinned parts. Default true.")
    alpha_double_sided: bool = Field(
        True,
        description="Merge MASK and BLEND parts as double-sided: alpha parts are thin cards or shells (brows, lashes, hair) whose back faces are hidden "
        "or wanted, so one draw call per alpha mode instead of two. Opaque parts keep their culling. Default true.",
    )
    mesh_name: str = Field("Merged", description="Name of the merged mesh and node (the static one gets `_static`). Default `Merged`.")


@dataclass
class _Part:
    sm: SubMesh
    prim: Primitive
    material: Material
    material_index: int | None
    mode: str  # skin | rigid | static
    skin: int | None = None
    joint: int | None = None  # node index of the rigid joint
    matrix: np.ndarray | None = None
    names: list[str] = field(default_factory=list)
    attrs: dict[str, np.ndarray] = field(default_factory=dict)
    targets: list[dict[str, np.ndarray]] = field(default_factory=list)
    triangles: np.ndarray | None = None


def _animated_nodes(asset: Asset) -> set[int]:
    return {c.node for a in asset.animations for c in a.channels if c.node is not None and c.path in TRANSFORM_PATHS}


def _ancestors(parents: np.ndarray, i: int) -> list[int]:
    out = []
    i = int(parents[i])
    while i >= 0:
        out.append(i)
        i = int(parents[i])
    return out


def _target_names(asset: Asset, sm: SubMesh, prim: Primitive) -> list[str]:
    mesh = asset.meshes[sm.mesh]
    names = list(mesh.target_names or [])
    label = mesh.name or f"mesh{sm.mesh}"
    return [names[k] if k < len(names) and names[k] else f"{label}:target{k}" for k in range(len(prim.targets))]


def _default_weights(asset: Asset, sm: SubMesh, n: int) -> list[float]:
    node = asset.nodes[sm.node]
    w = node.weights if node.weights is not None else asset.meshes[sm.mesh].weights
    w = list(w or [])
    return [float(w[k]) if k < len(w) else 0.0 for k in range(n)]


def _vertex_normals(pos: np.ndarray, tris: np.ndarray) -> np.ndarray:
    """Area-weighted vertex normals, for parts that come without NORMAL."""
    n = np.zeros_like(pos, dtype=np.float64)
    fn = np.cross(pos[tris[:, 1]] - pos[tris[:, 0]], pos[tris[:, 2]] - pos[tris[:, 0]])
    for k in range(3):
        np.add.at(n, tris[:, k], fn)
    ln = np.linalg.norm(n, axis=1, keepdims=True)
    return np.where(ln > 0, n / np.where(ln > 0, ln, 1), [0.0, 0.0, 1.0]).astype(np.float32)


def _tangents(pos: np.ndarray, nrm: np.ndarray, uv: np.ndarray, tris: np.ndarray) -> np.ndarray:
    """Per-vertex tangents from the part's own UVs, so its normal map keeps its frame after remapping."""
    p = pos.astype(np.float64)
    t = uv.astype(np.float64)
    e1, e2 = p[tris[:, 1]] - p[tris[:, 0]], p[tris[:, 2]] - p[tris[:, 0]]
    d1, d2 = t[tris[:, 1]] - t[tris[:, 0]], t[tris[:, 2]] - t[tris[:, 0]]
    r = d1[:, 0] * d2[:, 1] - d2[:, 0] * d1[:, 1]
    r = np.where(np.abs(r) > 1e-20, 1.0 / np.where(np.abs(r) > 1e-20, r, 1), 0.0)[:, None]
    sdir = (e1 * d2[:, 1:2] - e2 * d1[:, 1:2]) * r
    tdir = (e2 * d1[:, 0:1] - e1 * d2[:, 0:1]) * r
    tan = np.zeros_like(p)
    bit = np.zeros_like(p)
    for k in range(3):
        np.add.at(tan, tris[:, k], sdir)
        np.add.at(bit, tris[:, k], tdir)
    n = nrm.astype(np.float64)
    tan = tan - n * (n * tan).sum(1, keepdims=True)
    ln = np.linalg.norm(tan, axis=1, keepdims=True)
    fallback = np.cross(n, [[0.0, 1.0, 0.0]])
    tan = np.where(ln > 1e-12, tan / np.where(ln > 1e-12, ln, 1), fallback)
    w = np.where((np.cross(n, tan) * bit).sum(1) < 0, -1.0, 1.0)
    return np.concatenate([tan, w[:, None]], axis=1).astype(np.float32)


def _bake_matrix(attrs: dict, targets: list[dict], tris: np.ndarray, m: np.ndarray) -> np.ndarray:
    """Apply a 4x4 to a part's positions, normals, tangents and deltas; returns triangles."""
    m3 = m[:3, :3]
    nm = np.linalg.inv(m3).T
    det = np.linalg.det(m3)
    p = attrs["POSITION"].astype(np.float64)
    attrs["POSITION"] = (p @ m3.T + m[:3, 3]).astype(np.float32)
    if "NORMAL" in attrs:
        n = attrs["NORMAL"].astype(np.float64) @ nm.T
        ln = np.linalg.norm(n, axis=1, keepdims=True)
        attrs["NORMAL"] = np.where(ln > 0, n / np.where(ln > 0, ln, 1), n).astype(np.float32)
    if "TANGENT" in attrs:
        t = attrs["TANGENT"].astype(np.float64)
        x = t[:, :3] @ m3.T
        ln = np.linalg.norm(x, axis=1, keepdims=True)
        x = np.where(ln > 0, x / np.where(ln > 0, ln, 1), x)
        w = t[:, 3:4] * (1.0 if det >= 0 else -1.0) if t.shape[1] > 3 else np.ones((len(t), 1))
        attrs["TANGENT"] = np.concatenate([x, w], axis=1).astype(np.float32)
    for tg in targets:
        for k in list(tg):
            d = tg[k].astype(np.float64)
            if k == "NORMAL":
                tg[k] = (d @ nm.T).astype(np.float32)
            elif k in ("POSITION", "TANGENT"):
                tg[k] = (d[:, :3] @ m3.T).astype(np.float32)
    if det < 0:
        tris = tris[:, [0, 2, 1]]
    return tris


def _blend_correction(attrs: dict, targets: list[dict], corr: np.ndarray) -> None:
    """Move skinned vertices from their skin's bind into the merged skin's bind."""
    js = [k for k in attrs if k.startswith("JOINTS_")]
    n = len(attrs["POSITION"])
    mats = np.zeros((n, 4, 4))
    for jk in js:
        wk = attrs["WEIGHTS_" + jk.split("_")[1]].astype(np.float64)
        mats += np.einsum("nk,nkij->nij", wk, corr[attrs[jk].astype(np.int64)])
    s = np.trace(mats[:, :3, :3], axis1=1, axis2=2)
    mats[s == 0] = np.eye(4)
    mats /= np.where(mats[:, 3:4, 3:4] != 0, mats[:, 3:4, 3:4], 1.0)
    p = np.concatenate([attrs["POSITION"].astype(np.float64), np.ones((n, 1))], axis=1)
    attrs["POSITION"] = np.einsum("nij,nj->ni", mats, p)[:, :3].astype(np.float32)
    for k in ("NORMAL",):
        if k in attrs:
            v = np.einsum("nij,nj->ni", mats[:, :3, :3], attrs[k].astype(np.float64))
            attrs[k] = (v / np.maximum(np.linalg.norm(v, axis=1, keepdims=True), 1e-12)).astype(np.float32)
    for tg in targets:
        for k in list(tg):
            tg[k] = np.einsum("nij,nj->ni", mats[:, :3, :3], tg[k][:, :3].astype(np.float64)).astype(np.float32)


def _state_key(part: _Part, skinned: bool, by_material: bool, alpha_double_sided: bool = False) -> tuple:
    m = part.material
    ds = bool(m.double_sided) or (alpha_double_sided and m.alpha_mode in ("MASK", "BLEND"))
    key = (m.alpha_mode, round(float(m.alpha_cutoff), 4) if m.alpha_mode == "MASK" else None, ds, skinned, tuple(sorted(m.extensions)))
    return key + ((part.material_index,) if by_material else ())


def _atlas_key(state: tuple) -> tuple:
    """Render states that may share an atlas: every opaque one; masked/blended by mode and cutoff."""
    return ("OPAQUE", None) if state[0] == "OPAQUE" else (state[0], state[1])


def _remove_nodes(asset: Asset, remove: set[int]) -> None:
    """Delete leaf nodes and remap every node index (children, scenes, skins, animations)."""
    if not remove:
        return
    keep = [i for i in range(len(asset.nodes)) if i not in remove]
    remap = {old: new for new, old in enumerate(keep)}
    asset.nodes = [asset.nodes[i] for i in keep]
    for n in asset.nodes:
        n.children = [remap[c] for c in n.children if c in remap]
    for s in asset.scenes:
        s["nodes"] = [remap[c] for c in s.get("nodes", []) if c in remap]
    for sk in asset.skins:
        sk.joints = [remap[j] for j in sk.joints]
        sk.skeleton = remap.get(sk.skeleton) if sk.skeleton is not None else None
    for a in asset.animations:
        a.channels = [c for c in a.channels if c.node is None or c.node in remap]
        for c in a.channels:
            if c.node is not None:
                c.node = remap[c.node]
        used = sorted({c.sampler for c in a.channels})
        smap = {old: new for new, old in enumerate(used)}
        a.samplers = [a.samplers[i] for i in used]
        for c in a.channels:
            c.sampler = smap[c.sampler]
    asset.animations = [a for a in asset.animations if a.channels]


def _prune_skins(asset: Asset) -> None:
    used = sorted({n.skin for n in asset.nodes if n.skin is not None})
    remap = {old: new for new, old in enumerate(used)}
    asset.skins = [asset.skins[i] for i in used]
    for n in asset.nodes:
        if n.skin is not None:
            n.skin = remap[n.skin]


def _remap_weight_animations(asset: Asset, node_names: dict[int, list[str]], new_node: int, merged_names: list[str]) -> int:
    """Move morph-weight channels of merged nodes onto the merged node (by target name).

    Several channels in one animation are resampled onto the union of their key times
    (linear interpolation; cubic-spline tangents are dropped), since a node has one
    weights channel.
    """
    moved = 0
    col = {n: i for i, n in enumerate(merged_names)}
    for a in asset.animations:
        chans = [c for c in a.channels if c.path == "weights" and c.node in node_names]
        if not chans:
            continue
        times = np.unique(np.concatenate([a.samplers[c.sampler].input.reshape(-1) for c in chans]))
        out = np.zeros((len(times), len(merged_names)), np.float32)
        interp = "LINEAR"
        for c in chans:
            smp = a.samplers[c.sampler]
            names = node_names[c.node]
            k = len(names)
            t = smp.input.reshape(-1)
            vals = smp.output.reshape(-1)
            if smp.interpolation == "CUBICSPLINE":
                vals = vals.reshape(len(t), 3, k)[:, 1, :]
            else:
                vals = vals.reshape(len(t), k)
            if smp.interpolation == "STEP":
                interp = "STEP"
            for j, nm in enumerate(names):
                if smp.interpolation == "STEP":
                    idx = np.clip(np.searchsorted(t, times, side="right") - 1, 0, len(t) - 1)
                    out[:, col[nm]] = vals[idx, j]
                else:
                    out[:, col[nm]] = np.interp(times, t, vals[:, j])
            moved += 1
        from pipeline.gltf.asset import AnimationChannel, AnimationSampler

        a.channels = [c for c in a.channels if c not in chans]
        a.samplers.append(AnimationSampler(times.astype(np.float32), out.reshape(-1), interp))
        a.channels.append(AnimationChannel(len(a.samplers) - 1, new_node, "weights"))
    return moved


def run(asset: Asset, targets: list[SubMesh], options: Options, ctx: OpContext) -> dict:
    from pipeline.gltf.stats import totals

    before = totals(asset)
    world = asset.world_matrices()
    parents = asset.parents()
    animated = _animated_nodes(asset)
    joint_skins: dict[int, list[int]] = {}
    for si, sk in enumerate(asset.skins):
        for j in sk.joints:
            joint_skins.setdefault(j, []).append(si)
    skipped: list[dict] = []
    notes: list[str] = []

    # ---------------------------------------------------------------- classify parts
    parts: list[_Part] = []
    for sm in targets:
        prim = asset.primitive(sm)
        node = asset.nodes[sm.node]
        if prim.mode != 4:
            skipped.append({"part": sm.name, "reason": f"primitive mode {prim.mode} is not triangles"})
            continue
        mat = asset.materials[prim.material] if prim.material is not None else Material(name="default")
        if node.skin is not None and "JOINTS_0" in prim.attributes and "WEIGHTS_0" in prim.attributes:
            parts.append(_Part(sm, prim, mat, prim.material, "skin", skin=node.skin))
            continue
        anc = _ancestors(parents, sm.node)
        joint = next((a for a in anc if a in joint_skins), None) if options.rigid_attach else None
        chain = [sm.node] + (anc[: anc.index(joint)] if joint is not None else anc)
        if any(c in animated for c in chain):
            skipped.append({"part": sm.name, "reason": "its node (or a non-joint parent) is animated; baking its transform would freeze it"})
            continue
        if joint is not None:
            parts.append(_Part(sm, prim, mat, prim.material, "rigid", joint=joint))
        else:
            parts.append(_Part(sm, prim, mat, prim.material, "static", matrix=world[sm.node]))
    if not parts:
        return {"merged": 0, "skipped": skipped, "draw_calls_before": before["draw_calls"], "draw_calls_after": before["draw_calls"]}

    # ---------------------------------------------------------------- one joint list
    used_skins = sorted({p.skin for p in parts if p.mode == "skin"})
    if not used_skins:
        rigid_skins = sorted({joint_skins[p.joint][0] for p in parts if p.mode == "rigid"})
        used_skins = rigid_skins[:1]
    joints: list[int] = []
    ibm: list[np.ndarray] = []
    jindex: dict[int, int] = {}
    for si in used_skins:
        sk = asset.skins[si]
        for k, j in enumerate(sk.joints):
            if j not in jindex:
                jindex[j] = len(joints)
                joints.append(j)
                ibm.append(np.asarray(sk.inverse_bind_matrices[k], dtype=np.float64))
    ibm_arr = np.array(ibm) if ibm else np.zeros((0, 4, 4))
    for p in parts:
        if p.mode == "rigid":
            anc = _ancestors(parents, p.sm.node)
            j = next((a for a in anc if a in jindex), None)
            if j is None:
                p.mode, p.matrix, p.joint = "static", world[p.sm.node], None
                notes.append(f"{p.sm.name}: its parent joint is not in the merged skin; merged as static")
            else:
                p.joint = j
                p.matrix = np.linalg.inv(world[j] @ ibm_arr[jindex[j]]) @ world[p.sm.node]

    # ---------------------------------------------------------------- bake geometry
    for p in parts:
        p.attrs = {k: v.copy() for k, v in p.prim.attributes.items()}
        p.targets = [{k: v.copy() for k, v in t.items()} for t in p.prim.targets]
        p.names = _target_names(asset, p.sm, p.prim)
        p.triangles = p.prim.triangles().astype(np.int64)
        if "NORMAL" not in p.attrs:
            p.attrs["NORMAL"] = _vertex_normals(p.attrs["POSITION"].astype(np.float64), p.triangles)
        if p.mode == "skin":
            sk = asset.skins[p.skin]
            lut = np.array([jindex[j] for j in sk.joints], dtype=np.int64)
            corr = np.array([np.linalg.inv(ibm_arr[jindex[j]]) @ np.asarray(sk.inverse_bind_matrices[k]) for k, j in enumerate(sk.joints)])
            if not np.allclose(corr, np.eye(4), atol=1e-6):
                _blend_correction(p.attrs, p.targets, corr)
                notes.append(f"{p.sm.name}: moved into the merged skin's bind pose")
            for k in [k for k in p.attrs if k.startswith("JOINTS_")]:
                p.attrs[k] = lut[np.minimum(p.attrs[k].astype(np.int64), len(lut) - 1)].astype(np.uint16)
        else:
            p.triangles = _bake_matrix(p.attrs, p.targets, p.triangles, p.matrix)
            for k in [k for k in p.attrs if k.startswith(("JOINTS_", "WEIGHTS_"))]:
                del p.attrs[k]
            if p.mode == "rigid":
                n = len(p.attrs["POSITION"])
                jt = np.zeros((n, 4), np.uint16)
                jt[:, 0] = jindex[p.joint]
                wt = np.zeros((n, 4), np.float32)
                wt[:, 0] = 1.0
                p.attrs["JOINTS_0"], p.attrs["WEIGHTS_0"] = jt, wt

    # ---------------------------------------------------------------- groups
    groups: dict[tuple, list[int]] = {}
    for i, p in enumerate(parts):
        groups.setdefault(_state_key(p, p.mode != "static", not options.atlas, options.alpha_double_sided), []).append(i)

    # ---------------------------------------------------------------- atlases
    # one atlas per alpha mode: at deep mips a chart's texels average with its
    # neighbours', and an opaque neighbour's alpha would make a blended cornea opaque
    atlases: dict[tuple, tuple[atl.Atlas, list[int], dict[str, int]]] = {}
    if options.atlas:
        opt = atl.AtlasOptions(
            options.max_atlas_size,
            options.padding,
            options.min_density,
            options.square_atlas,
            options.box_max_tiles,
            repeat_priority=options.repeat_priority,
            mip_padding=options.mip_padding,
            mip_align=options.mip_align,
            overdense=options.overdense,
        )
        by_alpha: dict[tuple, list[int]] = {}
        for key, idxs in groups.items():
            by_alpha.setdefault(_atlas_key(key), []).extend(idxs)
        for akey, idxs in by_alpha.items():
            idxs = sorted(idxs)
            aparts = []
            for i in idxs:
                p = parts[i]
                uvs = {int(k.split("_")[1]): p.attrs[k] for k in p.attrs if k.startswith("TEXCOORD_")}
                aparts.append(atl.AtlasPart(p.sm.name, p.material, p.material_index, p.triangles, p.attrs["POSITION"], uvs))
            try:
                atlas = atl.build_atlas(asset, aparts, opt)
            except atl.AtlasError as e:
                raise OpError(f"merge: {e}") from None
            needs_tangent = "normalTexture" in atlas.images
            for i, lay in zip(idxs, atlas.layouts):
                p = parts[i]
                if needs_tangent and "TANGENT" not in p.attrs and "normalTexture" in p.material.texture_refs():
                    # tangents from the part's own UVs: its normal map's frame survives the remap
                    uvk = f"TEXCOORD_{atl.ref_tex_coord(p.material.normal_texture)}"
                    if uvk in p.attrs:
                        p.attrs["TANGENT"] = _tangents(p.attrs["POSITION"], p.attrs["NORMAL"], p.attrs[uvk], p.triangles)
                vm = lay.vmap
                if lay.method == "unwrap" or len(vm) != len(p.attrs["POSITION"]):  # re-charted or seam-split
                    p.attrs = {k: v[vm] for k, v in p.attrs.items()}
                    p.targets = [{k: v[vm] for k, v in t.items()} for t in p.targets]
                    p.triangles = lay.triangles
                for k in [k for k in p.attrs if k.startswith("TEXCOORD_")]:
                    del p.attrs[k]
                if lay.method != "factors":
                    p.attrs["TEXCOORD_0"] = lay.uv
            label = options.mesh_name if akey[0] == "OPAQUE" else f"{options.mesh_name}_{akey[0].lower()}"
            tex = _add_atlas_textures(asset, atlas, opaque_only=akey[0] == "OPAQUE", name=label)
            atlases[akey] = (atlas, idxs, tex)

    # ---------------------------------------------------------------- build primitives
    new_materials: dict[tuple, int] = {}
    skinned_prims: list[tuple[tuple, Primitive, list[int]]] = []
    static_prims: list[tuple[tuple, Primitive, list[int]]] = []
    for key, idxs in groups.items():
        gparts = [parts[i] for i in idxs]
        prim = _concat(gparts)
        if atlases:
            atlas, _, tex = atlases[_atlas_key(key)]
            prim.material = _group_material(asset, key, gparts, atlas, tex, new_materials, options.mesh_name)
        else:
            prim.material = gparts[0].material_index
        (skinned_prims if key[3] else static_prims).append((key, prim, idxs))

    new_nodes: list[int] = []
    merged_info = []
    node_names_of_mesh: dict[int, list[str]] = {}
    for prims, skinned in ((skinned_prims, True), (static_prims, False)):
        if not prims:
            continue
        names: list[str] = []
        for _, _, idxs in prims:
            for i in idxs:
                for nm in parts[i].names:
                    if nm not in names:
                        names.append(nm)
        weights = [0.0] * len(names)
        for _, _, idxs in prims:
            for i in idxs:
                for nm, w in zip(parts[i].names, _default_weights(asset, parts[i].sm, len(parts[i].names))):
                    if w != 0.0:
                        weights[names.index(nm)] = w
        out_prims = []
        for key, prim, idxs in prims:
            prim.targets = _merge_targets([parts[i] for i in idxs], names)
            out_prims.append(prim)
            merged_info.append(
                {
                    "render_state": {"alpha_mode": key[0], "alpha_cutoff": key[1], "double_sided": key[2], "skinned": key[3]},
                    "parts": [parts[i].sm.name for i in idxs],
                    "triangles": prim.triangle_count,
                    "vertices": prim.vertex_count,
                }
            )
        mesh_name = options.mesh_name if skinned else f"{options.mesh_name}_static"
        asset.meshes.append(Mesh(mesh_name, out_prims, weights=weights if names else None, target_names=names or None))
        node = Node(name=mesh_name, mesh=len(asset.meshes) - 1)
        if skinned:
            node.skin = _merged_skin(asset, used_skins, joints, ibm_arr)
        asset.nodes.append(node)
        ni = len(asset.nodes) - 1
        new_nodes.append(ni)
        if asset.scenes:
            asset.scenes[asset.scene or 0].setdefault("nodes", []).append(ni)
        node_names = {}
        for _, _, idxs in prims:
            for i in idxs:
                node_names[parts[i].sm.node] = _target_names(asset, parts[i].sm, parts[i].prim)
        node_names_of_mesh[ni] = names
        if names:
            _remap_weight_animations(asset, {n: v for n, v in node_names.items() if v}, ni, names)

    # ---------------------------------------------------------------- old nodes
    merged_keys = {p.sm.key for p in parts}
    touched = sorted({p.sm.node for p in parts})
    skeleton_nodes = {sk.skeleton for sk in asset.skins if sk.skeleton is not None}
    channel_nodes = {c.node for a in asset.animations for c in a.channels}
    remove = set()
    for ni in touched:
        node = asset.nodes[ni]
        mesh = asset.meshes[node.mesh]
        keep = [pr for k, pr in enumerate(mesh.primitives) if (ni, node.mesh, k) not in merged_keys]
        if keep:
            asset.meshes.append(Mesh(mesh.name, keep, list(mesh.weights) if mesh.weights else None, mesh.target_names, dict(mesh.extras), dict(mesh.extensions)))
            node.mesh = len(asset.meshes) - 1
            continue
        node.mesh, node.skin, node.weights = None, None, None
        if not node.children and ni not in joint_skins and ni not in skeleton_nodes and node.camera is None and ni not in channel_nodes:
            remove.add(ni)
    from pipeline.mesh.prune import prune

    _remove_nodes(asset, remove)
    _prune_skins(asset)
    prune(asset)
    after = totals(asset)
    metrics = {
        "merged": len(parts),
        "draw_calls_before": before["draw_calls"],
        "draw_calls_after": after["draw_calls"],
        "materials_before": before["materials"],
        "materials_after": after["materials"],
        "texture_bytes_before": before["texture_bytes"],
        "texture_bytes_after": after["texture_bytes"],
        "groups": merged_info,
        "skipped": skipped,
        "notes": notes,
        "nodes_removed": len(remove),
    }
    if atlases:
        metrics["atlases"] = [
            {"alpha_mode": k[0], "width": at.width, "height": at.height, "density_scale": round(float(at.scale), 4), "repeat_density_scale": None if at.repeat_scale is None else round(float(at.repeat_scale), 4), "slots": sorted(at.images), "slot_sizes": {k2: list(v) for k2, v in sorted(at.sizes.items())}} for k, (at, _, _) in atlases.items()
        ]
        metrics["texel_density"] = [r for at, _, _ in atlases.values() for r in at.report]
    return metrics


def _merged_skin(asset: Asset, used_skins: list[int], joints: list[int], ibm: np.ndarray) -> int:
    if len(used_skins) == 1 and asset.skins[used_skins[0]].joints == joints:
        return used_skins[0]
    skels = {asset.skins[s].skeleton for s in used_skins}
    asset.skins.append(Skin(joints=list(joints), inverse_bind_matrices=ibm.copy(), skeleton=skels.pop() if len(skels) == 1 else None, name="merged"))
    return len(asset.skins) - 1


def _concat(gparts: list[_Part]) -> Primitive:
    """One primitive from parts' baked attributes; attributes some parts lack are filled."""
    names = set().union(*[p.attrs for p in gparts])
    attrs: dict[str, np.ndarray] = {}
    for k in sorted(names):
        have = [p for p in gparts if k in p.attrs]
        if len(have) < len(gparts) and not (k.startswith(("JOINTS_", "WEIGHTS_", "COLOR_", "TANGENT"))):
            continue  # a custom attribute only some parts have cannot be made up
        width = max(p.attrs[k].shape[1] if p.attrs[k].ndim > 1 else 1 for p in have)
        cols = []
        for p in gparts:
            n = len(p.attrs["POSITION"])
            if k in p.attrs:
                a = p.attrs[k].reshape(n, -1)
                if a.shape[1] < width:  # RGB colour next to RGBA
                    a = np.concatenate([a, np.ones((n, width - a.shape[1]), a.dtype)], axis=1)
                cols.append(a)
            elif k.startswith("COLOR_"):
                cols.append(np.ones((n, width), np.float32))
            elif k == "TANGENT":
                cols.append(np.tile(np.array([[1, 0, 0, 1]], np.float32)[:, :width], (n, 1)))
            else:
                cols.append(np.zeros((n, width), have[0].attrs[k].dtype))
        attrs[k] = np.ascontiguousarray(np.concatenate(cols, axis=0))
    tris = []
    off = 0
    sources = []
    first = 0
    for p in gparts:
        tris.append(p.triangles + off)
        off += len(p.attrs["POSITION"])
        # what was merged, so part budgets (e.g. the head region) still measure afterwards
        nested = p.prim.extras.get("merged_from") if p.prim is not None else None
        if nested:  # merging an already merged primitive: keep its original parts
            for src in nested:
                sources.append({**src, "first_triangle": int(first + src.get("first_triangle", 0))})
            first += len(p.triangles)
            continue
        sources.append({"name": p.sm.name, "node_path": p.sm.node_path, "first_triangle": int(first), "triangles": int(len(p.triangles))})
        first += len(p.triangles)
    prim = Primitive(attributes=attrs, indices=np.concatenate(tris).reshape(-1).astype(np.uint32))
    prim.extras["merged_from"] = sources
    return prim


def _merge_targets(gparts: list[_Part], names: list[str]) -> list[dict[str, np.ndarray]]:
    """Targets by name over the parts (zeros where a part lacks one)."""
    if not names:
        return []
    kinds = sorted({k for p in gparts for t in p.targets for k in t} & {"POSITION", "NORMAL", "TANGENT"}) or ["POSITION"]
    out = []
    for nm in names:
        tg = {}
        for k in kinds:
            cols = []
            for p in gparts:
                n = len(p.attrs["POSITION"])
                if nm in p.names and k in p.targets[p.names.index(nm)]:
                    cols.append(p.targets[p.names.index(nm)][k][:, :3].astype(np.float32))
                else:
                    cols.append(np.zeros((n, 3), np.float32))
            tg[k] = np.concatenate(cols, axis=0)
        out.append(tg)
    return out


def _add_atlas_textures(asset: Asset, atlas: atl.Atlas, opaque_only: bool, name: str) -> dict[str, int]:
    """Encode the atlas images once and return slot -> texture index (ORM shares one image)."""
    from pipeline.texture.images import encode_png

    images = dict(atlas.images)
    out: dict[str, int] = {}
    if not images:
        return out
    asset.samplers.append(Sampler(mag_filter=9729, min_filter=9987, wrap_s=atl.CLAMP, wrap_t=atl.CLAMP, name=f"{name}_atlas"))
    smp = len(asset.samplers) - 1
    if "occlusionTexture" in images and "metallicRoughnessTexture" in images and images["occlusionTexture"].shape == images["metallicRoughnessTexture"].shape:
        orm = images.pop("metallicRoughnessTexture").copy()
        orm[..., 0] = images.pop("occlusionTexture")[..., 0]
        images["orm"] = orm
    for slot in sorted(images):
        img = images[slot]
        keep_alpha = slot == "baseColorTexture" and not opaque_only
        data = encode_png(img if keep_alpha else img[..., :3])
        label = {"baseColorTexture": "basecolor", "metallicRoughnessTexture": "metallic_roughness", "normalTexture": "normal", "occlusionTexture": "occlusion", "emissiveTexture": "emissive", "orm": "orm"}[slot]
        asset.images.append(Image(data=data, mime_type="image/png", name=f"{name}_{label}"))
        asset.textures.append(Texture(source=len(asset.images) - 1, sampler=smp, name=f"{name}_{label}"))
        ti = len(asset.textures) - 1
        if slot == "orm":
            out["metallicRoughnessTexture"] = out["occlusionTexture"] = ti
        else:
            out[slot] = ti
    return out


def _group_material(asset: Asset, key: tuple, gparts: list[_Part], atlas: atl.Atlas, tex: dict[str, int], cache: dict, name: str) -> int:
    alpha, cutoff, ds = key[0], key[1], key[2]
    mkey = (alpha, cutoff, ds, key[4])
    if mkey in cache:
        return cache[mkey]
    f = atlas.factors
    ext = copy.deepcopy(gparts[0].material.extensions)
    m = Material(
        name=f"{name}_{alpha.lower()}{'' if cutoff is None else f'_{cutoff:g}'}{'_2s' if ds else ''}",
        base_color_factor=tuple(float(x) for x in f["base_color_factor"]),
        base_color_texture=TextureRef(tex["baseColorTexture"]) if "baseColorTexture" in tex else None,
        metallic_factor=float(f["metallic_factor"]),
        roughness_factor=float(f["roughness_factor"]),
        metallic_roughness_texture=TextureRef(tex["metallicRoughnessTexture"]) if "metallicRoughnessTexture" in tex else None,
        normal_texture=TextureRef(tex["normalTexture"]) if "normalTexture" in tex else None,
        occlusion_texture=TextureRef(tex["occlusionTexture"]) if "occlusionTexture" in tex else None,
        emissive_texture=TextureRef(tex["emissiveTexture"]) if "emissiveTexture" in tex else None,
        emissive_factor=tuple(float(x) for x in f["emissive_factor"]),
        alpha_mode=alpha,
        alpha_cutoff=float(cutoff) if cutoff is not None else 0.5,
        double_sided=ds,
        extensions=ext,
    )
    asset.materials.append(m)
    cache[mkey] = len(asset.materials) - 1
    return cache[mkey]
