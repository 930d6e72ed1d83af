"""1:4 midpoint subdivision: counts, geometry unchanged, attributes, skin and morphs carried."""

from __future__ import annotations

import numpy as np
import pytest

from pipeline.gltf.asset import Primitive
from pipeline.mesh.subdivide import SubdivisionError, subdivide_primitive


def _grid(n: int = 4, seam: bool = True) -> Primitive:
    """An n x n quad grid in the z=0 plane, split along x = n/2 into two UV charts (a seam)."""
    xs = np.arange(n + 1, dtype=np.float64)
    gx, gy = np.meshgrid(xs, xs, indexing="ij")
    pos = np.stack([gx.ravel(), gy.ravel(), np.zeros(gx.size)], axis=1)
    vid = np.arange((n + 1) ** 2).reshape(n + 1, n + 1)
    quads = np.stack([vid[:-1, :-1], vid[1:, :-1], vid[1:, 1:], vid[:-1, 1:]], axis=-1).reshape(-1, 4)
    tris = np.concatenate([quads[:, [0, 1, 2]], quads[:, [0, 2, 3]]])
    uv = pos[:, :2] / n
    if seam:
        # duplicate the vertices on x == n/2 for the triangles right of the seam
        right = pos[tris].mean(axis=1)[:, 0] > n / 2
        on_seam = np.where(pos[:, 0] == n / 2)[0]
        dup = {int(v): len(pos) + i for i, v in enumerate(on_seam)}
        pos = np.concatenate([pos, pos[on_seam]])
        uv = np.concatenate([uv, uv[on_seam] + [0.5, 0.0]])
        t = tris[right]
        tris[right] = np.vectorize(lambda v: dup.get(int(v), int(v)))(t)
    nv = len(pos)
    rng = np.random.default_rng(0)
    joints = rng.integers(0, 6, size=(nv, 4)).astype(np.uint16)
    weights = rng.random((nv, 4))
    weights /= weights.sum(axis=1, keepdims=True)
    normals = np.tile([0.0, 0.0, 1.0], (nv, 1)) + 0.3 * rng.standard_normal((nv, 3))
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    deltas = rng.standard_normal((nv, 3))
    return Primitive(
        attributes={
            "POSITION": pos.astype(np.float32),
            "NORMAL": normals.astype(np.float32),
            "TEXCOORD_0": uv.astype(np.float32),
            "JOINTS_0": joints,
            "WEIGHTS_0": weights.astype(np.float32),
        },
        indices=tris.reshape(-1).astype(np.uint32),
        material=3,
        targets=[{"POSITION": deltas.astype(np.float32)}],
    )


def _area(pos: np.ndarray, tris: np.ndarray) -> np.ndarray:
    """Signed z of the face normal times twice the area (the grid is planar in z=0)."""
    a, b, c = (pos[tris[:, k]].astype(np.float64) for k in range(3))
    return np.cross(b - a, c - a)[:, 2]


def _edge_count(tris: np.ndarray) -> int:
    e = np.sort(np.concatenate([tris[:, [0, 1]], tris[:, [1, 2]], tris[:, [2, 0]]]), axis=1)
    return len(np.unique(e, axis=0))


@pytest.mark.parametrize("levels", [0, 1, 2])
def test_counts_area_and_winding(levels):
    prim = _grid()
    out = subdivide_primitive(prim, levels)
    t0, t1 = prim.triangles(), out.triangles()
    assert len(t1) == len(t0) * 4**levels
    assert out.indices.dtype == np.uint32 and out.material == prim.material
    a0, a1 = _area(prim.positions, t0), _area(out.positions, t1)
    assert np.isclose(a1.sum(), a0.sum())  # same surface
    assert (np.sign(a1) == np.sign(a0[0])).all() and (np.abs(a1) > 0).all()  # winding kept, no slivers
    # the input vertices come first, unchanged
    np.testing.assert_array_equal(out.positions[: prim.vertex_count], prim.positions)
    if levels == 1:
        assert out.vertex_count == prim.vertex_count + _edge_count(t0.astype(np.int64))


def test_midpoints_interpolate_attributes_and_morphs():
    prim = _grid()
    out = subdivide_primitive(prim, 1)
    t0, t1 = prim.triangles().astype(np.int64), out.triangles().astype(np.int64)
    n = prim.vertex_count
    # first child of triangle i is (a, mid(a,b), mid(c,a)): check mid(a,b) against a and b
    a, b = t0[:, 0], t0[:, 1]
    mab = t1[0::4, 1]
    assert (mab >= n).all()
    for name in ("POSITION", "TEXCOORD_0"):
        arr = prim.attributes[name].astype(np.float64)
        np.testing.assert_allclose(out.attributes[name][mab], 0.5 * (arr[a] + arr[b]), atol=1e-6)
    d = prim.targets[0]["POSITION"].astype(np.float64)
    np.testing.assert_allclose(out.targets[0]["POSITION"][mab], 0.5 * (d[a] + d[b]), atol=1e-6)
    nrm = out.attributes["NORMAL"][mab].astype(np.float64)
    np.testing.assert_allclose(np.linalg.norm(nrm, axis=1), 1.0, atol=1e-5)
    ref = prim.attributes["NORMAL"][a] + prim.attributes["NORMAL"][b]
    cos = (nrm * ref).sum(axis=1) / np.linalg.norm(ref, axis=1)
    np.testing.assert_allclose(cos, 1.0, atol=1e-5)


def test_skin_influences_are_merged_top4_and_normalised():
    prim = _grid()
    out = subdivide_primitive(prim, 1)
    t0, t1 = prim.triangles().astype(np.int64), out.triangles().astype(np.int64)
    a, b, mab = t0[:, 0], t0[:, 1], t1[0::4, 1]
    j, w = prim.attributes["JOINTS_0"].astype(np.int64), prim.attributes["WEIGHTS_0"].astype(np.float64)
    oj, ow = out.attributes["JOINTS_0"][mab].astype(np.int64), out.attributes["WEIGHTS_0"][mab].astype(np.float64)
    np.testing.assert_allclose(ow.sum(axis=1), 1.0, atol=1e-5)
    for r in range(len(mab)):  # small test mesh: a readable reference, not the kernel's method
        full = np.zeros(8)
        np.add.at(full, j[a[r]], 0.5 * w[a[r]])
        np.add.at(full, j[b[r]], 0.5 * w[b[r]])
        top = np.sort(full)[::-1][:4]
        expect = {int(k): full[k] / top.sum() for k in np.argsort(-full, kind="stable")[:4] if full[k] > 0}
        got = {int(k): float(v) for k, v in zip(oj[r], ow[r]) if v > 0}
        assert set(got) == set(expect), (r, got, expect)
        for k in got:
            assert got[k] == pytest.approx(expect[k], abs=1e-5)


def test_seam_stays_closed():
    """Both sides of a UV seam get midpoints at the same positions (no crack)."""
    prim = _grid(4, seam=True)
    out = subdivide_primitive(prim, 2)
    p = out.positions
    on_seam = np.where(np.isclose(p[:, 0], 2.0))[0]
    left_uv = out.attributes["TEXCOORD_0"][on_seam, 0] < 0.75
    left = {tuple(np.round(q, 6)) for q in p[on_seam[left_uv]]}
    right = {tuple(np.round(q, 6)) for q in p[on_seam[~left_uv]]}
    assert left == right and len(left) == 4 * 4 + 1  # 4 edges along the seam, split twice


def test_non_indexed_and_errors():
    prim = _grid(2, seam=False)
    flat = Primitive(attributes={k: v[prim.triangles().reshape(-1)] for k, v in prim.attributes.items()})
    out = subdivide_primitive(flat, 1)
    assert out.triangle_count == 4 * flat.triangle_count
    with pytest.raises(SubdivisionError, match="^subdivide: "):
        subdivide_primitive(flat, -1)
    with pytest.raises(SubdivisionError, match="mode 1"):
        subdivide_primitive(Primitive(attributes={"POSITION": np.zeros((4, 3), np.float32)}, mode=1), 1)


def test_makehuman_hair_children_lie_in_their_parent(makehuman_path):
    """Every level-2 child vertex is a convex combination of its parent triangle's corners."""
    from pipeline.gltf import io as gltf_io

    asset = gltf_io.load(makehuman_path)
    sm = next(s for s in asset.submeshes() if s.name.startswith("Hair"))
    prim = asset.primitive(sm)
    out = subdivide_primitive(prim, 2)
    assert out.triangle_count == 16 * prim.triangle_count
    p0, t0 = prim.positions.astype(np.float64), prim.triangles().astype(np.int64)
    kids = out.positions.astype(np.float64)[out.triangles().astype(np.int64)].reshape(len(t0), 16 * 3, 3)
    a, b, c = (p0[t0[:, k]][:, None, :] for k in range(3))
    # solve kid = a + s (b - a) + t (c - a) per parent (pseudo-inverse, batched)
    m = np.stack([b[:, 0] - a[:, 0], c[:, 0] - a[:, 0]], axis=-1)  # (t, 3, 2)
    st = np.linalg.pinv(m) @ np.swapaxes(kids - a, 1, 2)  # (t, 2, 48)
    recon = a + np.swapaxes(m @ st, 1, 2)
    assert np.abs(recon - kids).max() < 1e-5  # in the parent's plane
    bary = np.concatenate([1 - st.sum(axis=1, keepdims=True), st], axis=1)
    ok = np.linalg.norm(np.cross(m[..., 0], m[..., 1]), axis=1) > 1e-10  # skip degenerate parents
    assert bary[ok].min() > -1e-3 and bary[ok].max() < 1 + 1e-3  # inside it
    w = out.attributes["WEIGHTS_0"].astype(np.float64)
    np.testing.assert_allclose(w.sum(axis=1), 1.0, atol=1e-3)
    assert len(out.targets) == len(prim.targets)
