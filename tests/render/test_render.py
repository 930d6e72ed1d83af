"""Renderer: materials (MASK, BLEND, double-sided, vertex colours), posing, views, rigs."""

from __future__ import annotations

import numpy as np
import pytest

from pipeline.gltf.asset import Asset, Image, Material, Mesh, Node, Primitive, Texture
from pipeline.render import VIEWS, avatar_frame, render_asset, render_views, time_rig, view_camera
from pipeline.render.rigs import RIGS, shadow_casters
from pipeline.texture.images import encode_png


def _quad(material: Material, *, colors=None, z=0.0, size=1.0, name="Quad", texture_rgba=None) -> Asset:
    """A unit quad facing +Z (optionally textured), as a one-node asset."""
    s = size / 2
    pos = np.array([[-s, -s, z], [s, -s, z], [s, s, z], [-s, s, z]], np.float32)
    uv = np.array([[0, 1], [1, 1], [1, 0], [0, 0]], np.float32)  # glTF: v=0 is the image top
    attrs = {"POSITION": pos, "NORMAL": np.tile(np.array([[0, 0, 1]], np.float32), (4, 1)), "TEXCOORD_0": uv}
    if colors is not None:
        attrs["COLOR_0"] = np.asarray(colors, np.float32)
    a = Asset()
    if texture_rgba is not None:
        a.images = [Image(encode_png(texture_rgba))]
        a.textures = [Texture(source=0)]
        from pipeline.gltf.asset import TextureRef

        material.base_color_texture = TextureRef(0)
    a.materials = [material]
    a.meshes = [Mesh(name, [Primitive(attrs, np.array([0, 1, 2, 0, 2, 3], np.uint32), material=0)])]
    a.nodes = [Node(name=name, mesh=0)]
    a.scenes = [{"nodes": [0]}]
    return a


def _background(img):
    return img[0, 0].astype(int)


def test_mask_is_an_alpha_test_and_opaque_ignores_alpha():
    tex = np.ones((8, 8, 4), np.float32)
    tex[..., :3] = (1.0, 0.1, 0.1)
    tex[:, :4, 3] = 0.3  # left half below the cutoff
    tex[:, 4:, 3] = 0.7
    masked = render_asset(_quad(Material(alpha_mode="MASK", alpha_cutoff=0.5), texture_rgba=tex), "full", size=64)
    opaque = render_asset(_quad(Material(alpha_mode="OPAQUE"), texture_rgba=tex), "full", size=64)
    bg = _background(masked)
    row = masked[32]
    left, right = row[14:26].astype(int), row[38:50].astype(int)
    assert np.abs(left - bg).max() <= 1, "texels under alphaCutoff must be cut out (background shows)"
    assert right[:, 0].min() > bg[0] + 40 and right[:, 0].min() > right[:, 1].max() + 40, "kept texels render red and opaque"
    # opaque: alpha ignored, both halves drawn the same red
    o = opaque[32].astype(int)
    assert o[14:26, 0].min() > o[14:26, 1].max() + 40, "OPAQUE ignores texture alpha: the left half is drawn"
    assert np.abs(o[38:50] - right).max() <= 2, "MASK keeps texels fully opaque (no blending)"


def test_blend_composites_and_masked_card_hides_nothing_behind_its_holes():
    # a green opaque quad behind a half-transparent red BLEND quad
    back = _quad(Material(base_color_factor=(0.1, 0.9, 0.1, 1.0)), z=-0.2, size=1.4, name="Back")
    front = _quad(Material(base_color_factor=(0.9, 0.1, 0.1, 0.5), alpha_mode="BLEND"), z=0.0, size=1.0, name="Front")
    a = _merge(back, front)
    img = render_asset(a, "full", size=64).astype(int)
    c = img[32, 32]
    assert c[0] > 60 and c[1] > 60, f"50% red over green must show both, got {c}"


def _merge(a: Asset, b: Asset) -> Asset:
    off_m, off_mesh, off_n = len(a.materials), len(a.meshes), len(a.nodes)
    off_img, off_tex = len(a.images), len(a.textures)
    for m in b.meshes:
        for p in m.primitives:
            p.material = None if p.material is None else p.material + off_m
    for t in b.textures:
        t.source = None if t.source is None else t.source + off_img
    for m in b.materials:
        if m.base_color_texture is not None:
            m.base_color_texture.index += off_tex
    for n in b.nodes:
        n.mesh = None if n.mesh is None else n.mesh + off_mesh
    a.materials += b.materials
    a.meshes += b.meshes
    a.images += b.images
    a.textures += b.textures
    a.nodes += b.nodes
    a.scenes[0]["nodes"] += [i + off_n for i in b.scenes[0]["nodes"]]
    return a


def test_double_sided_back_faces_are_lit_like_front_faces():
    q = _quad(Material(base_color_factor=(0.8, 0.8, 0.8, 1.0), double_sided=True))
    front = render_views(q, ["full", "back"], size=64)
    f, b = front["full"][32, 32].astype(int), front["back"][32, 32].astype(int)
    bg = _background(front["full"])
    assert f.mean() > bg.mean() + 30
    assert b.mean() > bg.mean() + 30, "back face of a double-sided card must be lit (normal flipped)"
    single = render_asset(_quad(Material(double_sided=False)), "back", size=64)
    assert np.abs(single[32, 32].astype(int) - _background(single)).max() <= 1, "single-sided back faces are culled"


def test_vertex_colours_multiply_base_colour():
    green = np.tile([[0.0, 1.0, 0.0, 1.0]], (4, 1))
    img = render_asset(_quad(Material(base_color_factor=(1, 1, 1, 1)), colors=green), "full", size=48)
    c = img[24, 24].astype(int)
    assert c[1] > 100 and c[0] < 30 and c[2] < 30


def _changed(a, b, tol=20) -> int:
    return int((np.abs(a.astype(int) - b.astype(int)).max(axis=2) > tol).sum())


def test_same_input_same_pixels_and_pose_and_morph_change_the_picture(skinned_asset):
    base = render_asset(skinned_asset, "three_quarter", size=64)
    again = render_asset(skinned_asset, "three_quarter", size=64)
    assert np.array_equal(base, again), "renders must be deterministic"
    frame = avatar_frame(skinned_asset)  # fixed cameras so only the change shows
    bulged = render_asset(skinned_asset, "three_quarter", size=64, morphs={"bulge": 1.0}, frame=frame)
    rest = render_asset(skinned_asset, "three_quarter", size=64, frame=frame)
    assert _changed(bulged, rest) > 30, "the morph target must move pixels"
    rot = np.eye(4)
    c, s = np.cos(np.pi / 3), np.sin(np.pi / 3)
    rot[:3, :3] = [[1, 0, 0], [0, c, -s], [0, s, c]]
    rot[1, 3] = 0.5  # child joint's rest translation
    bent = render_asset(skinned_asset, "three_quarter", size=64, local={2: rot}, frame=frame)
    world = skinned_asset.world_matrices({2: rot})
    bent_w = render_asset(skinned_asset, "three_quarter", size=64, world=world, frame=frame)
    assert np.array_equal(bent, bent_w), "local overrides and world matrices are the same pose"
    assert _changed(bent, rest) > 30, "the skinned pose must move pixels"


def test_supersampling_resolves_to_requested_size(skinned_asset):
    img = render_asset(skinned_asset, "full", size=40, supersample=3)
    assert img.shape == (40, 40, 3) and img.dtype == np.uint8


def test_rigs_light_counts_and_shadow_casters(skinned_asset):
    assert len(RIGS["three_point_fill"]) == 4
    assert shadow_casters("three_point_fill") == ["key"]
    kinds = {s.name: s.kind for s in RIGS["three_point_fill"]}
    assert kinds == {"key": "directional", "fill": "point", "accent": "point", "ambient": "point"}
    assert len(RIGS["six_point"]) == 6 and len(shadow_casters("six_point")) == 6
    from pipeline.render import _Stage

    frame = avatar_frame(skinned_asset)
    stage = _Stage(skinned_asset, skinned_asset.world_matrices(), None, frame)
    stage.set_view(view_camera(frame, "face"), "three_point_fill")
    assert len(stage.scene.directional_light_nodes) == 1 and len(stage.scene.point_light_nodes) == 3
    a = render_asset(skinned_asset, "upper_body", rig="three_point_fill", size=48)
    b = render_asset(skinned_asset, "upper_body", rig="six_point", size=48)
    assert not np.array_equal(a, b)
    t = time_rig(skinned_asset, "three_point_fill", size=32, frames=2)
    assert t["lights"] == 4 and t["shadow_casters"] == 1 and t["median_ms"] > 0


def test_unknown_view_and_rig_are_refused(skinned_asset):
    with pytest.raises(ValueError, match="unknown view"):
        render_asset(skinned_asset, "selfie")
    with pytest.raises(ValueError, match="unknown rig"):
        render_asset(skinned_asset, "face", rig="studio")


def test_makehuman_every_view_headless(makehuman_path):
    from pipeline.gltf.io import load

    a = load(makehuman_path)
    frame = avatar_frame(a)
    assert frame.source == "joints"
    assert 0.05 < frame.ipd < 0.075, "MakeHuman eyes are about 6 cm apart"
    assert frame.forward[2] == 1.0 and frame.left[0] == 1.0
    assert frame.mouth[1] < frame.eye_mid[1] - 0.04
    imgs = render_views(a, VIEWS, size=96)
    bg = imgs["face"][0, 0].astype(int)
    for v, im in imgs.items():
        fg = (np.abs(im.astype(int) - bg).max(axis=2) > 8).mean()
        assert 0.05 < fg < 0.98, f"{v}: avatar covers {fg:.0%} of the frame"
    face = imgs["face"]
    assert (np.abs(face.astype(int) - bg).max(axis=2) > 8).mean() > 0.45, "the face view is a close-up"


def test_reference_avatar_every_view_headless(reference_path):
    from pipeline.gltf.io import load

    a = load(reference_path)
    frame = avatar_frame(a)
    assert frame.source in ("joints", "submeshes")
    imgs = render_views(a, VIEWS, size=96)
    bg = imgs["face"][0, 0].astype(int)
    for v, im in imgs.items():
        fg = (np.abs(im.astype(int) - bg).max(axis=2) > 8).mean()
        assert 0.03 < fg < 0.99, f"{v}: avatar covers {fg:.0%} of the frame"


def test_render_cli_writes_one_png_per_view(skinned_asset, tmp_path, capsys):
    import json

    from pipeline.cli import main
    from pipeline.gltf import io as gltf_io
    from pipeline.texture.images import read_rgba

    glb = tmp_path / "strip.glb"
    gltf_io.save(skinned_asset, glb)
    out = tmp_path / "renders"
    assert main(["render", str(glb), "--view", "full,back", "--rig", "six_point", "--out", str(out), "--size", "40", "--supersample", "1", "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert set(doc["images"]) == {"full", "back"}
    for v in ("full", "back"):
        assert read_rgba(out / f"{v}.png").shape == (40, 40, 4)
    assert sorted(p.name for p in out.iterdir()) == ["back.png", "full.png"], "no temp files left"
    assert main(["render", str(glb), "--view", "selfie", "--out", str(out)]) == 2
    assert "unknown view 'selfie'" in capsys.readouterr().err
    assert main(["render", str(glb), "--rig", "studio", "--out", str(out)]) == 2


def test_blend_materials_always_draw_in_the_transparent_pass():
    """A BLEND card whose texture has no fully clear texel is still drawn after opaque meshes.

    pyrender would otherwise sort it among opaque meshes by centre distance, and skin drawn
    after it would vanish behind its translucent pixels (eyes darkened by lash cards).
    """
    from pipeline.render.scene import build_scene

    rgba = np.full((4, 4, 4), 0.5, np.float32)  # alpha 0.5 everywhere, no texel at 0
    a = _quad(Material(name="lash", alpha_mode="BLEND", double_sided=True), texture_rgba=rgba)
    scene, _ = build_scene(a)
    meshes = [n.mesh for n in scene.mesh_nodes]
    assert meshes and all(m.is_transparent for m in meshes)
    b = _quad(Material(name="skin"), texture_rgba=np.concatenate([rgba[..., :3], np.ones((4, 4, 1), np.float32)], axis=2))
    scene, _ = build_scene(b)
    assert not any(n.mesh.is_transparent for n in scene.mesh_nodes)


def test_texture_transform_is_applied_to_the_uvs_it_samples_with():
    """Quantized UVs (gltfpack) rely on KHR_texture_transform; ignoring it samples the wrong texels."""
    from tests.builders import pattern

    tex = pattern(8, 8, seed=3)
    plain = _quad(Material(), texture_rgba=tex)
    packed = _quad(Material(), texture_rgba=tex)
    prim = packed.meshes[0].primitives[0]
    prim.attributes["TEXCOORD_0"] = prim.attributes["TEXCOORD_0"] * 0.25 + 0.125
    packed.materials[0].base_color_texture.extensions = {"KHR_texture_transform": {"offset": [-0.5, -0.5], "scale": [4.0, 4.0]}}
    want, got = render_asset(plain, "full", size=48).astype(int), render_asset(packed, "full", size=48).astype(int)
    assert np.abs(want - got).max() <= 2
    packed.materials[0].base_color_texture.extensions = {}
    assert np.abs(want - render_asset(packed, "full", size=48).astype(int)).max() > 30  # the check can fail
