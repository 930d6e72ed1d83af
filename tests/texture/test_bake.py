"""The card baker: texel -> card mapping, colour/texture lookup, coverage, dilation,
and the skin-weight blend."""

from __future__ import annotations

import numpy as np

from pipeline.mesh.cardfit import Card, card_mesh, pack_atlas
from pipeline.texture import bake as bk
from pipeline.texture.images import encode_png


def _plane_grid(w=0.02, h=0.01, z=0.0, rows=2, cols=4, bow=0.0):
    xs = np.linspace(-w / 2, w / 2, cols + 1)
    ys = np.linspace(-h / 2, h / 2, rows + 1)
    X, Y = np.meshgrid(xs, ys)
    Z = z + bow * (X / (w / 2)) ** 2
    return np.stack([X, Y, Z], -1)


def _quad(w, h, z, x0=None):
    x0 = -w / 2 if x0 is None else x0
    P = np.array([[x0, -h / 2, z], [x0 + w, -h / 2, z], [x0 + w, h / 2, z], [x0, h / 2, z]], float)
    T = np.array([[0, 1, 2], [0, 2, 3]])
    uv = np.array([[0, 1], [1, 1], [1, 0], [0, 0]], float)  # glTF: v=0 at the image top
    return P, T, uv


def _packed(card, size=64):
    pack_atlas([card], size, gutter=2)
    return card


def test_samples_lie_on_the_card_mesh():
    import trimesh

    card = _packed(Card("c", _plane_grid(bow=0.004), np.zeros(0, int), 0.01))
    texel, pos, nrm = bk.card_samples(card, 64, 2)
    m = card_mesh([card], 64)
    mesh = trimesh.Trimesh(m["POSITION"], m["triangles"], process=False)
    _, d, _ = trimesh.proximity.closest_point(mesh, pos[::7])
    assert d.max() < 1e-9
    assert np.allclose(np.linalg.norm(nrm, axis=1), 1.0)
    x0, y0, w, h = card.rect
    assert len(np.unique(texel)) == w * h and len(texel) == 4 * w * h


def test_uv_of_samples_matches_mesh_uv():
    """A sample's texel is where the mesh's own UVs put that 3-D point."""
    import trimesh

    card = _packed(Card("c", _plane_grid(bow=0.003), np.zeros(0, int), 0.01), 128)
    texel, pos, _ = bk.card_samples(card, 128, 1)
    m = card_mesh([card], 128)
    mesh = trimesh.Trimesh(m["POSITION"], m["triangles"], process=False)
    closest, _, tri = trimesh.proximity.closest_point(mesh, pos)
    bary = trimesh.triangles.points_to_barycentric(m["POSITION"][m["triangles"][tri]], closest)
    uv = np.einsum("nk,nkj->nj", bary, m["TEXCOORD_0"][m["triangles"][tri]])
    col = np.floor(uv[:, 0] * 128).astype(int)
    row = np.floor(uv[:, 1] * 128).astype(int)
    assert np.mean(row * 128 + col == texel) > 0.97  # off-by-one only on cell borders


def test_texture_is_transferred_with_orientation():
    # source: a quad textured with a 2x2 image (red, green / blue, white), card 1 mm in front
    tex = np.array([[[1, 0, 0, 1], [0, 1, 0, 1]], [[0, 0, 1, 1], [1, 1, 1, 1]]], float)
    P, T, uv = _quad(0.02, 0.01, 0.0)
    src = bk.BakeSource(P, T, uv=uv, texture=np.repeat(np.repeat(tex, 8, 0), 8, 1))
    g = _plane_grid(0.016, 0.008, z=0.001)
    card = _packed(Card("c", g, np.zeros(0, int), 0.005), 64)
    res = bk.bake([card], src, 64, supersample=2)
    x0, y0, w, h = card.rect
    tile = res.rgba[y0 : y0 + h, x0 : x0 + w]
    assert np.allclose(tile[..., 3], 1.0)
    # card u runs along +x, v along +y (grid rows); the source's v=0 (image top) is at +y
    q = lambda fy, fx: tile[int(fy * (h - 1)), int(fx * (w - 1)), :3]
    top_left, top_right = q(0.9, 0.1), q(0.9, 0.9)  # +y rows -> red / green
    bottom_left, bottom_right = q(0.1, 0.1), q(0.1, 0.9)
    assert np.allclose(top_left, [1, 0, 0], atol=0.05) and np.allclose(top_right, [0, 1, 0], atol=0.05)
    assert np.allclose(bottom_left, [0, 0, 1], atol=0.05) and np.allclose(bottom_right, [1, 1, 1], atol=0.05)


def test_coverage_is_the_covered_fraction_and_dilation_fills_colour():
    P, T, _ = _quad(0.008, 0.02, 0.0, x0=-0.008)  # covers the left half of the card
    src = bk.BakeSource(P, T, factor=(0.2, 0.4, 0.6, 1.0))
    card = _packed(Card("c", _plane_grid(0.016, 0.008, z=-0.001), np.zeros(0, int), 0.004), 64)
    res = bk.bake([card], src, 64, supersample=3)
    x0, y0, w, h = card.rect
    a = res.rgba[y0 : y0 + h, x0 : x0 + w, 3]
    assert abs(a.mean() - 0.5) < 0.03
    assert abs(res.coverage["c"] - 0.008 * 0.008) / (0.008 * 0.008) < 0.06
    expect = bk.linear_to_srgb(np.array([0.2, 0.4, 0.6]))
    assert np.allclose(res.rgba[..., :3].reshape(-1, 3), expect, atol=0.01)  # everywhere, after dilation
    assert (res.rgba[:y0, :, 3] == 0).all()  # gutter stays transparent


def test_rays_beyond_ray_distance_do_not_count():
    P, T, _ = _quad(0.02, 0.02, 0.0)
    src = bk.BakeSource(P, T)
    card = _packed(Card("c", _plane_grid(0.01, 0.01, z=0.003), np.zeros(0, int), 0.002), 32)
    assert bk.bake([card], src, 32, 1).rgba[..., 3].max() == 0
    card.ray_distance = 0.004
    assert bk.bake([card], src, 32, 1).rgba[..., 3].max() == 1


def test_mask_source_alpha_and_shading():
    P, T, uv = _quad(0.02, 0.02, 0.0)
    tex = np.ones((4, 4, 4))
    tex[:, :2, 3] = 0.2  # left half below the cutoff
    src = bk.BakeSource(P, T, uv=uv, texture=tex, alpha_mode="MASK", alpha_cutoff=0.5)
    card = _packed(Card("c", _plane_grid(0.02, 0.02, z=0.001), np.zeros(0, int), 0.003), 32)
    a = bk.bake([card], src, 32, 2).rgba
    x0, y0, w, h = card.rect
    assert abs(a[y0 : y0 + h, x0 : x0 + w, 3].mean() - 0.5) < 0.08
    # shading: a face seen head-on keeps its colour
    s = bk.bake([card], bk.BakeSource(P, T, factor=(0.5, 0.5, 0.5, 1)), 32, 1, shading=1.0).rgba
    assert np.allclose(s[y0 + h // 2, x0 + w // 2, :3], bk.linear_to_srgb(np.array([0.5] * 3)), atol=0.01)


def test_blend_weights_top4_normalised_deterministic():
    joints = np.array([[0, 1, 2, 3], [4, 5, 6, 7], [0, 4, 1, 5]], np.uint16)
    weights = np.array([[0.4, 0.3, 0.2, 0.1], [0.4, 0.3, 0.2, 0.1], [0.25, 0.25, 0.25, 0.25]])
    corners = np.array([[0, 1, 2]])
    bary = np.array([[0.5, 0.25, 0.25]])
    j, w = bk.blend_weights(joints, weights, corners, bary, 8)
    assert np.isclose(w.sum(), 1.0) and (np.diff(w[0]) <= 1e-7).all()
    assert j[0, 0] == 0  # joint 0: 0.5*0.4 + 0.25*0.25, the largest
    j2, w2 = bk.blend_weights(joints, weights, corners, bary, 8)
    assert np.array_equal(j, j2) and np.array_equal(w, w2)


def test_op_writes_png_with_openimageio(tmp_path):
    from pipeline.ops import cards
    from pipeline.ops.base import OpContext
    from pipeline.texture.images import read_rgba
    from tests.builders import lash_asset

    a = lash_asset(n_upper=10, n_lower=6)
    ctx = OpContext(out_dir=tmp_path)
    m = cards.run(a, a.submeshes(), cards.Options(op="cards", kind="eyelashes", texture_size=64, supersample=1), ctx)
    f = tmp_path / m["submeshes"][0]["texture_file"]
    assert f.is_file()
    img = read_rgba(f)
    assert img.shape == (64, 64, 4) and img[..., 3].max() > 0.5


def test_encode_png_of_bake_is_deterministic():
    P, T, _ = _quad(0.01, 0.01, 0.0)
    card = _packed(Card("c", _plane_grid(0.01, 0.01, z=0.001, bow=0.002), np.zeros(0, int), 0.004), 32)
    r1 = bk.bake([card], bk.BakeSource(P, T), 32, 2).rgba
    r2 = bk.bake([card], bk.BakeSource(P, T), 32, 2).rgba
    assert encode_png(r1) == encode_png(r2)
