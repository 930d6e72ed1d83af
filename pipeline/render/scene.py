"""Asset -> pyrender scene, posed on the CPU.

pyrender does no skinning and no morphing, so every primitive is posed here (linear
blend skinning of positions *and* normals, morph deltas of both) and uploaded in world
space.  Materials are translated so that the picture matches glTF semantics as far as a
forward renderer can:

* ``OPAQUE``: texture and factor alpha are dropped, because pyrender would otherwise
  sort an opaque mesh with a transparent texture into its blended pass.
* ``MASK``: factor, texture and vertex-colour alpha go to the patched shader
  (:mod:`pipeline.render.backend`), which discards where their product, as sampled, is
  below ``alphaCutoff`` and draws the rest opaque, as glTF specifies.  (Thresholding the
  texels before sampling moved a cut-out edge by up to half a texel and ignored vertex
  alpha: a vertex-faded MASK card rendered whole; the Cycles cross-check,
  :mod:`pipeline.render.cycles`, showed both.)  A factor alpha below the cutoff drops
  the primitive.
* ``BLEND``: passed to pyrender's blended pass; meshes are sorted back to front by their
  centroid (each primitive is uploaded around its own centroid for that reason).
* ``doubleSided``: culling off; the patched shader flips normals on back faces.
* Vertex colours (``COLOR_0``) multiply the base colour, as glTF specifies.
* UVs are flipped to OpenGL's convention (glTF's v=0 is the image's top row).
* Normal maps get tangents: the primitive's ``TANGENT`` posed with it, else tangents
  generated from the sampled UVs (glTF requires them; the patched shader uses them).
* ``MASK`` and ``BLEND`` primitives cast no shadows (pyrender's depth pass cannot
  alpha-test; a card's full quad shadow would be a worse lie than none).
"""

from __future__ import annotations

import numpy as np

from pipeline.anim.skinning import apply_morphs, joint_matrices, morph_weights_by_name
from pipeline.gltf.asset import Asset, Material, SubMesh
from pipeline.gltf.extensions import khr_texture_transform, texture_image
from pipeline.mesh.tangents import vertex_tangents
from pipeline.render.backend import pyrender_module
from pipeline.texture.images import decode_image

BACKGROUND = (0.32, 0.33, 0.35)
"""Linear-ish mid grey: dark hair and light skin both stand out against it."""


def _skin_blend(asset: Asset, sm: SubMesh, world: np.ndarray) -> np.ndarray | None:
    """Per-vertex blended skin matrices ``(n, 4, 4)``, or ``None`` for a primitive that is not skinned."""
    prim = asset.primitive(sm)
    node = asset.nodes[sm.node]
    if node.skin is None or "JOINTS_0" not in prim.attributes or "WEIGHTS_0" not in prim.attributes:
        return None
    mats = joint_matrices(asset, node.skin, world)
    wt = prim.attributes["WEIGHTS_0"].astype(np.float64)
    s = wt.sum(axis=1, keepdims=True)
    wt = np.where(s > 0, wt / np.where(s > 0, s, 1), wt)
    blended = np.einsum("nk,nkij->nij", wt, mats[prim.attributes["JOINTS_0"].astype(np.int64)])
    # vertices with no weights fall back to the node transform (all-zero blend otherwise)
    none = s[:, 0] <= 0
    if none.any():
        blended[none] = world[sm.node]
    return blended


def _unit(v: np.ndarray) -> np.ndarray:
    ln = np.linalg.norm(v, axis=1, keepdims=True)
    return v / np.where(ln > 1e-12, ln, 1.0)


def posed_vertices(asset: Asset, sm: SubMesh, world: np.ndarray, morphs: dict[str, float] | None):
    """World-space positions and unit normals (or ``None``) of a sub-mesh for a pose.

    Same maths as :func:`pipeline.anim.skinning.posed_positions`, but the blended skin
    matrices are applied to the normals too, which the renderer needs.
    """
    prim = asset.primitive(sm)
    w = morph_weights_by_name(asset, sm.mesh, morphs)
    pts = apply_morphs(prim, w)
    nrm = apply_morphs(prim, w, "NORMAL") if "NORMAL" in prim.attributes else None
    blended = _skin_blend(asset, sm, world)
    if blended is not None:
        p = np.einsum("nij,nj->ni", blended[:, :3, :3], pts) + blended[:, :3, 3]
        n = None if nrm is None else np.einsum("nij,nj->ni", blended[:, :3, :3], nrm)
    else:
        m = world[sm.node]
        p = pts @ m[:3, :3].T + m[:3, 3]
        n = None
        if nrm is not None:
            nm = np.linalg.inv(m[:3, :3]).T
            n = nrm @ nm.T
    return p, None if n is None else _unit(n)


def posed_tangents(asset: Asset, sm: SubMesh, world: np.ndarray, morphs: dict[str, float] | None, nrm: np.ndarray) -> np.ndarray:
    """The primitive's own ``TANGENT`` posed like its positions (morph deltas, skin or node matrix).

    xyz is re-orthogonalised against the posed normal ``nrm``; a mirroring node matrix
    flips ``w``, since it flips ``cross(normal, tangent)`` but not the bitangent.
    """
    prim = asset.primitive(sm)
    base = prim.attributes["TANGENT"].astype(np.float64)
    weights = morph_weights_by_name(asset, sm.mesh, morphs) or []
    xyz = base[:, :3] + sum((wi * t["TANGENT"][:, :3] for wi, t in zip(weights, prim.targets) if wi and "TANGENT" in t), np.zeros(3))
    blended = _skin_blend(asset, sm, world)
    if blended is not None:
        xyz, flip = np.einsum("nij,nj->ni", blended[:, :3, :3], xyz), np.sign(np.linalg.det(blended[:, :3, :3]))
    else:
        m = world[sm.node][:3, :3]
        xyz, flip = xyz @ m.T, np.sign(np.linalg.det(m))
    xyz = _unit(xyz - nrm * (nrm * xyz).sum(1, keepdims=True))
    w = np.where(base[:, 3] * flip < 0, -1.0, 1.0) if base.shape[1] > 3 else np.ones(len(base))
    return np.concatenate([xyz, w[:, None]], axis=1)


def _smooth_normals(pos: np.ndarray, tris: np.ndarray) -> np.ndarray:
    """Area-weighted vertex normals for primitives that ship none."""
    v = pos[tris]
    fn = np.cross(v[:, 1] - v[:, 0], v[:, 2] - v[:, 0])
    n = np.zeros_like(pos)
    for k in range(3):
        np.add.at(n, tris[:, k], fn)
    ln = np.linalg.norm(n, axis=1, keepdims=True)
    return n / np.where(ln > 1e-12, ln, 1.0)


class _MaterialCache:
    """pyrender materials per glTF material index (textures decoded once per scene)."""

    def __init__(self, asset: Asset):
        self.asset = asset
        self.cache: dict = {}
        self.pyrender = pyrender_module()

    def _texture(self, ref, channels: str, metallic_roughness: bool = False):
        a = self.asset
        if ref is None or ref.index >= len(a.textures):
            return None
        tex = a.textures[ref.index]
        src = texture_image(tex)
        if src is None:
            return None
        rgba = decode_image(a, src)
        px = np.clip(np.rint(rgba * 255.0), 0, 255).astype(np.uint8)
        if metallic_roughness:
            # glTF stores roughness in G and metallic in B; pyrender's shader reads them
            # from R and G, so a glTF map would render shiny and metallic unswizzled.
            px = np.ascontiguousarray(px[..., [1, 2, 0, 3]])
        if channels == "RGB":
            # uploaded as opaque RGBA: GL reads rows 4-byte aligned (GL_UNPACK_ALIGNMENT), so
            # 3-byte texels in rows whose length is not a multiple of 4 (a 2x2 RGB skin
            # texture) would be read skewed and render in the wrong colours
            px[..., 3] = 255
            channels = "RGBA"
        kw = {}
        if tex.sampler is not None and tex.sampler < len(a.samplers):
            s = a.samplers[tex.sampler]
            kw = {"wrapS": s.wrap_s, "wrapT": s.wrap_t}
            if s.mag_filter is not None:
                kw["magFilter"] = s.mag_filter
            if s.min_filter is not None:
                kw["minFilter"] = s.min_filter
        sampler = self.pyrender.Sampler(**kw)
        return self.pyrender.Texture(source=px, source_channels=channels, sampler=sampler)

    def get(self, index: int | None):
        """(pyrender material or None when the primitive is fully masked out, alpha mode)."""
        if index in self.cache:
            return self.cache[index]
        m = self.asset.materials[index] if index is not None and index < len(self.asset.materials) else Material()
        mode = (m.alpha_mode or "OPAQUE").upper()
        factor = list(m.base_color_factor)
        kw = {}
        if mode == "MASK" and factor[3] < m.alpha_cutoff:
            # texture and vertex alpha are at most 1: nothing of the primitive survives the cutoff
            self.cache[index] = (None, mode)
            return self.cache[index]
        if mode in ("MASK", "BLEND"):
            kw["baseColorTexture"] = self._texture(m.base_color_texture, "RGBA")
        else:
            kw["baseColorTexture"] = self._texture(m.base_color_texture, "RGB")
            factor[3] = 1.0
        kw["metallicRoughnessTexture"] = self._texture(m.metallic_roughness_texture, "RGB", metallic_roughness=True)
        kw["normalTexture"] = self._texture(m.normal_texture, "RGB")
        kw["occlusionTexture"] = self._texture(m.occlusion_texture, "RGB")
        kw["emissiveTexture"] = self._texture(m.emissive_texture, "RGB")
        kw = {k: v for k, v in kw.items() if v is not None}
        mat = self.pyrender.MetallicRoughnessMaterial(
            name=m.name,
            baseColorFactor=factor,
            metallicFactor=float(m.metallic_factor),
            roughnessFactor=float(m.roughness_factor),
            emissiveFactor=list(m.emissive_factor),
            alphaMode=mode,
            alphaCutoff=float(m.alpha_cutoff),
            doubleSided=bool(m.double_sided),
            **kw,
        )
        if mode == "BLEND":
            # pyrender calls a material transparent only when its texture has a texel with
            # alpha exactly 0; otherwise a BLEND card is drawn among the opaque meshes, in
            # centre-distance order, and skin drawn after it fails the depth test behind it.
            # glTF draws BLEND after opaque, so force the transparent pass.
            mat._compute_transparency = lambda: True
        self.cache[index] = (mat, mode)
        return self.cache[index]


def _sampled_uv(prim, material) -> np.ndarray | None:
    """The UV set the base colour samples, its KHR_texture_transform applied (glTF convention).

    pyrender samples every map with one UV set and knows no texture transform, so the base
    colour's set and transform stand for all maps (gltfpack's quantized UVs rely on the
    transform: without it the irises of a packed avatar sample the wrong texels).
    """
    ref = material.base_color_texture if material is not None else None
    if ref is None:
        ref = next(iter(material.texture_refs().values()), None) if material is not None else None
    name = f"TEXCOORD_{khr_texture_transform.tex_coord(ref) if ref is not None else 0}"
    if name not in prim.attributes:
        return None
    uv = prim.attributes[name].astype(np.float64)
    m = khr_texture_transform.matrix(ref)
    return uv @ m[:2, :2].T + m[:2, 2]


def _gl_texcoords(uv: np.ndarray | None) -> dict[str, np.ndarray]:
    """pyrender's ``texcoord_0``: v flipped to OpenGL's convention (glTF's v=0 is the image's top row)."""
    if uv is None:
        return {}
    gl = uv.copy()
    gl[:, 1] = 1.0 - gl[:, 1]
    return {"texcoord_0": gl.astype(np.float32)}


def _tangents(asset: Asset, sm: SubMesh, world, morphs, pos, nrm, uv, tris) -> dict[str, np.ndarray]:
    """pyrender's ``tangents`` for a normal-mapped primitive: its own ``TANGENT``, else generated.

    Without tangents pyrender builds the frame from screen-space UV derivatives and always
    right-handed, so a normal map on mirrored UVs would shade with its green channel upside
    down; glTF asks for generated tangents instead (:mod:`pipeline.mesh.tangents`), made
    from the UVs the maps are sampled with.
    """
    if "TANGENT" in asset.primitive(sm).attributes:
        t = posed_tangents(asset, sm, world, morphs, nrm)
    elif uv is not None:
        t = vertex_tangents(pos, nrm, uv, tris)
    else:
        return {}
    return {"tangents": t.astype(np.float32)}


def build_scene(
    asset: Asset,
    world: np.ndarray | None = None,
    morphs: dict[str, float] | None = None,
    background=BACKGROUND,
):
    """A pyrender ``Scene`` of the asset posed by ``world`` (rest pose when ``None``).

    Returns ``(scene, mesh_nodes)`` where ``mesh_nodes`` maps each drawn sub-mesh name to
    its pyrender node; lights and the camera are added by the caller.
    """
    pyrender = pyrender_module()
    if world is None:
        world = asset.world_matrices()
    scene = pyrender.Scene(bg_color=[*background, 1.0], ambient_light=[0.0, 0.0, 0.0])
    mats = _MaterialCache(asset)
    nodes = {}
    for sm in asset.submeshes():
        prim = asset.primitive(sm)
        tris = prim.triangles()
        if len(tris) == 0:
            continue
        mat, mode = mats.get(prim.material)
        if mat is None:
            continue
        pos, nrm = posed_vertices(asset, sm, world, morphs)
        if nrm is None:
            nrm = _smooth_normals(pos, tris)
        centre = pos.mean(axis=0)
        uv = _sampled_uv(prim, asset.material_of(prim))
        kw = _gl_texcoords(uv)
        if mat.normalTexture is not None:
            kw.update(_tangents(asset, sm, world, morphs, pos, nrm, uv, tris))
        if "COLOR_0" in prim.attributes:
            col = prim.attributes["COLOR_0"].astype(np.float32).copy()
            if col.shape[1] == 3:
                col = np.concatenate([col, np.ones((len(col), 1), np.float32)], axis=1)
            if mode == "OPAQUE":
                col[:, 3] = 1.0
            kw["color_0"] = col
        p = pyrender.Primitive(
            positions=(pos - centre).astype(np.float32),
            normals=nrm.astype(np.float32),
            indices=tris.astype(np.uint32),
            material=mat,
            mode=4,
            **kw,
        )
        pose = np.eye(4)
        pose[:3, 3] = centre
        nodes[f"{sm.node_path}|{sm.name}"] = scene.add(pyrender.Mesh([p], name=sm.name), pose=pose)
    return scene, nodes
