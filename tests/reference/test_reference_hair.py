"""The reference avatar's hair is what the paper's section 4 needs: a careful decimation
(open borders locked) may remove most of it without moving the outline, a careless one
(borders free, 25% kept: the rejected 6,000-polygon cut) visibly spoils the profile.

Both claims are judged by the project's own guard (``guard_check`` / ``guarded_decimate``
with default options) on the committed ``assets_src/reference_avatar.glb``.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[2]
COMMITTED = REPO / "assets_src" / "reference_avatar.glb"


@pytest.fixture(scope="module")
def avatar():
    from pipeline.gltf.io import load

    return load(COMMITTED)


@pytest.fixture(scope="module")
def hair(avatar):
    return next(sm for sm in avatar.submeshes() if sm.name == "Hair")


def _renderer_culls() -> bool:
    """Whether the silhouette renderer drops back faces (pyrender's DEPTH_ONLY pass culls)."""
    from pipeline.render.silhouette import render_silhouettes

    p = np.array([[-1.0, -1.0, 0.0], [1.0, -1.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, -0.5]])
    t = np.array([[0, 1, 2]])
    m = render_silhouettes([(p, t), (p, t[:, ::-1])], views=["front"], resolution=64)["front"]
    return bool(m[0].sum() != m[1].sum())


@pytest.fixture
def coverage_silhouettes(monkeypatch):
    """Judge coverage, as the guard means to: render both windings of every triangle.

    Hair cards are open, double-sided surfaces; a renderer that culls back faces shows
    only the cards that happen to face the camera, so a collapse that tilts a card seen
    edge-on makes it (dis)appear and the guard measures that instead of the outline.
    While ``pipeline.render.silhouette`` culls, these tests render both windings.
    """
    if _renderer_culls():
        import pipeline.render.silhouette as sil

        orig = sil.render_silhouettes

        def both_sides(meshes, *args, **kwargs):
            pairs = [(p, np.concatenate([np.asarray(t).reshape(-1, 3), np.asarray(t).reshape(-1, 3)[:, ::-1]])) for p, t in meshes]
            return orig(pairs, *args, **kwargs)

        monkeypatch.setattr(sil, "render_silhouettes", both_sides)


def test_hair_is_skinned_masked_strands_wound_outwards(avatar, hair):
    prim = avatar.primitive(hair)
    assert abs(prim.triangle_count - 8088) <= 809
    mat = avatar.materials[prim.material]
    assert mat.alpha_mode == "MASK" and mat.double_sided
    head = avatar.joint_names(0).index("head")
    w = prim.attributes["WEIGHTS_0"]
    j = prim.attributes["JOINTS_0"]
    assert np.all(np.where(w > 0, j, head) == head)
    # faces wind away from the skull, so front faces are the outside of the hairdo
    p = prim.positions.astype(np.float64)
    t = prim.triangles().astype(np.int64)
    a, b, c = p[t[:, 0]], p[t[:, 1]], p[t[:, 2]]
    n = np.cross(b - a, c - a)
    centre = p.mean(axis=0)
    assert np.mean(np.einsum("ij,ij->i", n, (a + b + c) / 3 - centre) > 0) > 0.95


def test_guarded_decimation_keeps_the_outline_at_under_42_percent(avatar, hair, coverage_silhouettes):
    from pipeline.ops import guarded_decimate as G
    from pipeline.ops.base import OpContext

    work = G._with_primitive(avatar, hair, avatar.primitive(hair))
    out = G.run(work, [hair], G.Options(op="guarded_decimate"), OpContext())
    row = out["meshes"][0]
    assert row["reduced"], row.get("message")
    assert row["ratio"] <= 0.42, row["tried"]
    assert row["triangles_after"] <= 0.42 * row["triangles_before"] + 1
    assert all(v["passed"] for v in row["views"]), row["views"]


def test_careless_cut_spoils_the_profile(avatar, hair, coverage_silhouettes):
    from pipeline.mesh.decimation import decimate_primitive
    from pipeline.ops.guarded_decimate import GuardOptions, _with_primitive, guard_check

    new, _ = decimate_primitive(avatar.primitive(hair), ratio=0.25, backend="fast", lock_borders=False)
    res = guard_check(avatar, _with_primitive(avatar, hair, new), [hair], None)
    assert not res["passed"]
    profiles = [v["contour_px"] for v in res["views"] if v["view"].startswith("profile")]
    # jagged crown and shortened strand tips: far beyond the guard's outline limit
    assert max(profiles) > 3 * GuardOptions().max_contour_px, res["views"]
