"""The stages of the ``merge`` op, each called on its own on small built assets."""

from __future__ import annotations

import numpy as np

from pipeline.gltf.asset import (
    Animation,
    AnimationChannel,
    AnimationSampler,
    Asset,
    Material,
    Mesh,
    Node,
    Primitive,
    Skin,
    TextureRef,
)
from pipeline.ops import merge
from tests.builders import add_texture, box_asset, grid, pattern, quantised, skinned_strip, strip_with_second_skin


def _grid_prim(material: int, normals: bool = True) -> Primitive:
    """A 2x2-quad card in the XY plane with UVs (and +Z normals)."""
    pos, uv, tris = grid(2, 2, size=(0.1, 0.1))
    attrs = {"POSITION": pos, "TEXCOORD_0": uv}
    if normals:
        attrs["NORMAL"] = np.tile(np.array([[0, 0, 1]], np.float32), (len(pos), 1))
    return Primitive(attrs, tris.reshape(-1), material=material)


def _rig() -> Asset:
    """Skinned strip (nodes 0-3) + Glasses (4) under the ``child`` joint + Prop (5) at the root, mirrored."""
    a = skinned_strip()
    a.materials += [Material("glass", base_color_factor=(0.1, 0.1, 0.1, 1.0)), Material("prop", base_color_factor=(0.1, 0.7, 0.1, 1.0))]
    a.meshes += [Mesh("Glasses", [_grid_prim(1, normals=False)]), Mesh("Prop", [_grid_prim(2)])]
    a.nodes.append(Node(name="Glasses", mesh=1, translation=(0.0, 0.2, 0.1)))
    a.nodes[2].children.append(4)
    a.nodes.append(Node(name="Prop", mesh=2, translation=(1.0, 0.0, 0.0), scale=(-1.0, 2.0, 1.0)))
    a.scenes[0]["nodes"].append(5)
    return a


def _two_skins() -> Asset:
    """Skinned strip + ``Second``, skinned by a second skin over ``child`` (bound 0.2 m shifted) and a new ``tip``."""
    a = strip_with_second_skin()
    prim = _grid_prim(0)
    n = prim.vertex_count
    prim.attributes["JOINTS_0"] = np.tile(np.array([[0, 1, 0, 0]], np.uint16), (n, 1))
    prim.attributes["WEIGHTS_0"] = np.tile(np.array([[0.5, 0.5, 0, 0]], np.float32), (n, 1))
    a.meshes.append(Mesh("Second", [prim]))
    a.nodes.append(Node(name="Second", mesh=1, skin=1))
    a.nodes[0].children.append(5)
    return a


def _baked(a, targets=None):
    """Parts and joint list after the classify, joint-list, rigid and bake stages."""
    parts, _ = merge.classify_parts(a, a.submeshes() if targets is None else targets, rigid_attach=True)
    jl = merge.merged_joints(a, parts)
    merge.attach_rigid_parts(a, parts, jl)
    merge.bake_parts(a, parts, jl)
    return parts, jl


def _by_name(parts):
    return {p.sm.name: p for p in parts}


def test_classify_parts_sorts_skinned_rigid_static_and_skips_what_cannot_merge():
    a = _rig()
    a.meshes.append(Mesh("Lines", [Primitive({"POSITION": np.zeros((2, 3), np.float32)}, np.array([0, 1], np.uint32), mode=1)]))
    a.nodes.append(Node(name="Lines", mesh=3))
    a.meshes.append(Mesh("Spinner", [_grid_prim(2)]))
    a.nodes.append(Node(name="Spinner", mesh=4))
    a.scenes[0]["nodes"] += [6, 7]
    rot = AnimationSampler(np.array([0.0, 1.0], np.float32), np.array([[0, 0, 0, 1], [0, 0, 0, 1]], np.float32))
    a.animations = [Animation("spin", [AnimationChannel(0, 7, "rotation"), AnimationChannel(1, 2, "rotation")], [rot, rot])]
    parts, skipped = merge.classify_parts(a, a.submeshes(), rigid_attach=True)
    by = _by_name(parts)
    assert {k: p.mode for k, p in by.items()} == {"Strip": "skin", "Glasses": "rigid", "Prop": "static"}
    assert by["Strip"].skin == 0 and by["Glasses"].joint == 2  # an animated joint above a rigid part is fine
    assert np.allclose(by["Prop"].matrix, a.world_matrices()[5])
    assert {s["part"] for s in skipped} == {"Lines", "Spinner"}
    assert "not triangles" in next(s["reason"] for s in skipped if s["part"] == "Lines")
    # without rigid attachment the glasses would be baked static, freezing the animated joint above them
    parts, skipped = merge.classify_parts(a, a.submeshes(), rigid_attach=False)
    assert "Glasses" not in _by_name(parts) and "Glasses" in {s["part"] for s in skipped}


def test_merged_joints_unions_skins_and_the_first_bind_wins():
    a = _two_skins()
    parts, _ = merge.classify_parts(a, a.submeshes(), rigid_attach=True)
    jl = merge.merged_joints(a, parts)
    assert jl.skins == [0, 1] and jl.joints == [1, 2, 4] and jl.index == {1: 0, 2: 1, 4: 2}
    assert np.allclose(jl.ibm[1], a.skins[0].inverse_bind_matrices[1])  # not the second skin's shifted bind
    assert np.allclose(jl.ibm[2], a.skins[1].inverse_bind_matrices[1])
    # rigid parts alone still get a skeleton: the first skin of their joint
    b = _rig()
    glasses = [s for s in b.submeshes() if s.name == "Glasses"]
    parts, _ = merge.classify_parts(b, glasses, rigid_attach=True)
    jl = merge.merged_joints(b, parts)
    assert jl.skins == [0] and jl.joints == [1, 2]


def test_attach_rigid_parts_puts_a_part_in_its_joint_bind_space_or_makes_it_static():
    a = _rig()
    a.nodes[2].rotation = (0.0, 0.0, 0.2588190, 0.9659258)  # the joint's rest pose is not its bind pose
    # a second skeleton no skinned part uses, with a cup under its only joint
    a.nodes += [Node(name="Stand", translation=(0.5, 0, 0), children=[7]), Node(name="Cup", mesh=2, translation=(0, 0.3, 0))]
    a.scenes[0]["nodes"].append(6)
    a.skins.append(Skin(joints=[6], inverse_bind_matrices=np.eye(4)[None], name="stand"))
    parts, _ = merge.classify_parts(a, a.submeshes(), rigid_attach=True)
    jl = merge.merged_joints(a, parts)
    notes = merge.attach_rigid_parts(a, parts, jl)
    world = a.world_matrices()
    by = _by_name(parts)
    g = by["Glasses"]
    assert g.mode == "rigid" and g.joint == 2
    assert np.allclose(world[2] @ jl.ibm[jl.index[2]] @ g.matrix, world[4])  # skinning at rest = its world placement
    cup = next(p for p in parts if p.sm.node == 7)
    assert cup.mode == "static" and cup.joint is None and np.allclose(cup.matrix, world[7])
    assert len(notes) == 1 and "not in the merged skin" in notes[0]


def test_bake_parts_remaps_joints_and_moves_a_part_into_the_kept_bind():
    a = _two_skins()
    src = a.meshes[1].primitives[0].attributes["POSITION"].copy()
    parts, _ = merge.classify_parts(a, a.submeshes(), rigid_attach=True)
    jl = merge.merged_joints(a, parts)
    notes = merge.bake_parts(a, parts, jl)
    assert notes == ["Second: moved into the merged skin's bind pose"]
    by = _by_name(parts)
    assert np.array_equal(by["Strip"].attrs["JOINTS_0"], a.meshes[0].primitives[0].attributes["JOINTS_0"])
    second = by["Second"].attrs
    assert (second["JOINTS_0"][:, 0] == jl.index[2]).all() and (second["JOINTS_0"][:, 1] == jl.index[4]).all()
    # half its weight on the joint bound 0.2 m apart: moved 0.1 m into the merged bind
    assert np.allclose(second["POSITION"][:, 2] - src[:, 2], 0.1, atol=1e-6)
    assert np.array_equal(a.meshes[1].primitives[0].attributes["POSITION"], src)  # the source is untouched


def test_bake_parts_bakes_rigid_and_static_transforms():
    a = _rig()
    src = a.meshes[2].primitives[0]
    parts, jl = _baked(a)
    by = _by_name(parts)
    g = by["Glasses"].attrs
    assert (g["JOINTS_0"][:, 0] == jl.index[2]).all() and np.array_equal(np.unique(g["WEIGHTS_0"], axis=0), [[1, 0, 0, 0]])
    assert np.allclose(np.linalg.norm(g["NORMAL"], axis=1), 1.0)  # made up: the source had none
    prop = by["Prop"]
    w = a.world_matrices()[5]
    assert np.allclose(prop.attrs["POSITION"], src.attributes["POSITION"] @ w[:3, :3].T + w[:3, 3], atol=1e-6)
    assert not any(k.startswith(("JOINTS_", "WEIGHTS_")) for k in prop.attrs)
    assert np.array_equal(prop.triangles, src.triangles()[:, [0, 2, 1]])  # the mirroring scale flips the winding back
    assert np.allclose(prop.attrs["NORMAL"], [0, 0, 1])


def _state_boxes():
    a = box_asset(n_boxes=4)
    a.materials[2] = Material(name="brow", alpha_mode="MASK", alpha_cutoff=0.5)
    a.materials[3] = Material(name="hair", alpha_mode="MASK", alpha_cutoff=0.5, double_sided=True)
    parts, _ = merge.classify_parts(a, a.submeshes(), rigid_attach=True)
    return parts


def test_group_parts_by_render_state():
    parts = _state_boxes()
    groups = merge.group_parts(parts, by_material=False, alpha_double_sided=True)
    assert groups == {("OPAQUE", None, False, False, ()): [0, 1], ("MASK", 0.5, True, False, ()): [2, 3]}
    assert list(merge.group_parts(parts, by_material=False, alpha_double_sided=False).values()) == [[0, 1], [2], [3]]
    assert list(merge.group_parts(parts, by_material=True, alpha_double_sided=True).values()) == [[0], [1], [2], [3]]


def test_build_primitives_offsets_indices_and_records_merged_from():
    a = box_asset(n_boxes=3)
    for m in a.meshes:
        m.primitives[0].material = 0  # one material: without an atlas, parts merge only if they share it
    a.meshes[2].primitives[0].extras["merged_from"] = [{"name": "A", "first_triangle": 0, "triangles": 4}, {"name": "B", "first_triangle": 4, "triangles": 8}]
    parts, _ = _baked(a)
    groups = merge.group_parts(parts, by_material=True, alpha_double_sided=True)
    ((key, prim, idxs),) = merge.build_primitives(a, parts, groups, {}, "Merged")
    assert idxs == [0, 1, 2] and prim.material == 0  # no atlas: the shared source material
    t0 = a.meshes[0].primitives[0].triangles()
    n0 = a.meshes[0].primitives[0].vertex_count
    tris = prim.triangles()

    def same(a, b):  # the same triangles, in vertex-cache order
        return np.array_equal(np.unique(a, axis=0), np.unique(b, axis=0)) and len(a) == len(b)

    assert same(tris[: len(t0)], t0) and same(tris[len(t0) : 2 * len(t0)], t0 + n0)
    t2 = a.meshes[2].primitives[0].triangles() + 2 * n0
    assert same(tris[24:28], t2[:4]) and same(tris[28:36], t2[4:12])  # a merged part's own parts stay whole
    assert np.allclose(prim.attributes["POSITION"][n0 : 2 * n0, 0] - a.meshes[1].primitives[0].attributes["POSITION"][:, 0], 2.0)
    src = [(s["name"], s["first_triangle"], s["triangles"]) for s in prim.extras["merged_from"]]
    assert src == [("Box0", 0, 12), ("Box1", 12, 12), ("A", 24, 4), ("B", 28, 8)]  # nested parts kept, offset


def _morph_rig():
    """Strip (``bulge``), Other (``smile``, ``bulge``; default smile 0.4) and Plain (no targets), one skin."""
    a = skinned_strip()
    base = a.meshes[0].primitives[0]
    n = base.vertex_count
    other = base.copy()
    other.targets = [{"POSITION": np.full((n, 3), 0.01, np.float32)}, {"POSITION": np.full((n, 3), 0.02, np.float32)}]
    plain = base.copy()
    plain.targets = []
    a.meshes += [Mesh("Other", [other], weights=[0.4, 0.0], target_names=["smile", "bulge"]), Mesh("Plain", [plain])]
    a.nodes += [Node(name="Other", mesh=1, skin=0), Node(name="Plain", mesh=2, skin=0)]
    a.nodes[0].children += [4, 5]
    return a


def _merged_mesh(a):
    parts, jl = _baked(a)
    groups = merge.group_parts(parts, by_material=False, alpha_double_sided=True)
    prims = merge.build_primitives(a, parts, groups, {}, "Merged")
    return parts, merge.add_merged_meshes(a, parts, prims, jl, "Merged")


def test_add_merged_meshes_aligns_morph_targets_by_name():
    a = _morph_rig()
    n = a.meshes[0].primitives[0].vertex_count
    bulge = a.meshes[0].primitives[0].targets[0]["POSITION"]
    parts, info = _merged_mesh(a)
    assert [p.sm.name for p in parts] == ["Strip", "Other", "Plain"]
    mesh = a.meshes[-1]
    assert mesh.name == "Merged" and mesh.target_names == ["bulge", "smile"] and mesh.weights == [0.0, 0.4]
    (prim,) = mesh.primitives
    assert np.array_equal(prim.targets[0]["POSITION"][:n], bulge)
    assert np.allclose(prim.targets[0]["POSITION"][n : 2 * n], 0.02) and not prim.targets[0]["POSITION"][2 * n :].any()
    assert not prim.targets[1]["POSITION"][:n].any() and np.allclose(prim.targets[1]["POSITION"][n : 2 * n], 0.01)
    node = len(a.nodes) - 1
    assert a.nodes[node].mesh == len(a.meshes) - 1 and a.nodes[node].skin == 0 and node in a.scenes[0]["nodes"]
    assert info == [
        {"render_state": {"alpha_mode": "OPAQUE", "alpha_cutoff": None, "double_sided": False, "skinned": True}, "parts": ["Strip", "Other", "Plain"], "triangles": 3 * 64, "vertices": 3 * n}
    ]


def test_add_merged_meshes_moves_weight_animations_by_target_name():
    a = _morph_rig()
    t = np.array([0.0, 1.0], np.float32)
    a.animations = [Animation("talk", [AnimationChannel(0, 4, "weights")], [AnimationSampler(t, np.array([0.0, 0.0, 1.0, 0.5], np.float32))])]
    _merged_mesh(a)
    (ch,) = a.animations[0].channels
    assert ch.node == len(a.nodes) - 1 and ch.path == "weights"
    vals = a.animations[0].samplers[ch.sampler].output.reshape(2, 2)
    assert np.allclose(vals, [[0.0, 0.0], [0.5, 1.0]])  # columns follow the merged names (bulge, smile)


def test_build_atlases_one_atlas_per_alpha_mode_with_remapped_uvs():
    a = _rig()
    a.materials[1].base_color_texture = TextureRef(add_texture(a, quantised(pattern(32, 32, 1))))
    a.materials[2].alpha_mode = "MASK"
    n_textures = len(a.textures)
    parts, _ = _baked(a)
    groups = merge.group_parts(parts, by_material=False, alpha_double_sided=True)
    assert merge.build_atlases(a, parts, groups, merge.Options(op="merge", atlas=False)) == ({}, {}) and len(a.textures) == n_textures
    atlases, _ = merge.build_atlases(a, parts, groups, merge.Options(op="merge"))
    assert set(atlases) == {("OPAQUE", None), ("MASK", 0.5)}
    atlas, tex = atlases[("OPAQUE", None)]
    assert tex["baseColorTexture"] >= n_textures and a.textures[tex["baseColorTexture"]].name == "Merged_basecolor"
    glasses = _by_name(parts)["Glasses"]
    uv = glasses.attrs["TEXCOORD_0"]
    assert uv.shape == (len(glasses.attrs["POSITION"]), 2) and (uv >= 0).all() and (uv <= 1).all()
    src_uv = a.meshes[1].primitives[0].attributes["TEXCOORD_0"]
    assert uv.shape != src_uv.shape or not np.allclose(uv, src_uv)  # now in the atlas, not the source image
    assert {r["part"]: r["method"] for r in atlas.report}["Glasses"] == "box"


def test_retire_merged_nodes_keeps_joints_and_unselected_primitives():
    a = skinned_strip()
    second = a.meshes[0].primitives[0].copy()
    second.material = 1
    a.materials.append(Material("second"))
    a.meshes[0].primitives.append(second)
    prop = box_asset()
    a.meshes.append(prop.meshes[0])
    a.nodes.append(Node(name="Prop", mesh=1))
    a.scenes[0]["nodes"].append(4)
    a.meshes.append(Mesh("Ring", [_grid_prim(0)]))
    a.nodes[2].mesh = 2  # a mesh on a leaf joint: the joint must stay
    selected = [s for s in a.submeshes() if s.name in ("Strip#0", "Box", "Ring")]
    parts, _ = merge.classify_parts(a, selected, rigid_attach=True)
    assert len(parts) == 3
    assert merge.retire_merged_nodes(a, parts) == 1
    assert [n.name for n in a.nodes] == ["Armature", "root", "child", "Strip"] and a.scenes[0]["nodes"] == [0]
    assert a.nodes[2].mesh is None
    strip = a.nodes[3]
    kept = a.meshes[strip.mesh].primitives
    assert strip.skin == 0 and len(kept) == 1 and kept[0] is second
    assert a.skins[0].joints == [1, 2]
