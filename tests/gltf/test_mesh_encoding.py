"""Writing quantized (KHR_mesh_quantization) and meshopt-compressed (EXT_meshopt_compression) geometry.

The bounds asserted are the ones :mod:`pipeline.gltf.extensions.khr_mesh_quantization`
states; meshopt must give back exactly what was quantized (triangles may be rotated,
never rewound).  Both encodings reorder vertices, so vertices are matched by place.
"""

import json

import numpy as np
import pytest

from pipeline.anim.skinning import posed_positions
from pipeline.gltf import io as gltf_io
from pipeline.gltf.asset import Node
from pipeline.gltf.validator import validate
from pipeline.gltf.writer import MeshEncoding, to_document
from tests.builders import box_asset, glb_parts, skinned_strip

QUANT = MeshEncoding("quantize")
MESHOPT = MeshEncoding("meshopt")


def _roundtrip(asset, encoding, tmp_path, name="out.glb"):
    p = tmp_path / name
    gltf_io.save(asset, p, encoding=encoding)
    return gltf_io.load(p), p


def _step(asset, bits=14) -> float:
    pts = np.concatenate([p.positions for m in asset.meshes for p in m.primitives])
    return float(np.ptp(pts, axis=0).max()) / (2**bits - 1)


def _match(a, b) -> np.ndarray:
    """``order[k]``: the vertex of ``a``'s first draw that ``b``'s vertex ``k`` is (nearest at rest)."""
    from scipy.spatial import cKDTree

    pa, pb = posed_positions(a, a.submeshes()[0]), posed_positions(b, b.submeshes()[0])
    dist, order = cKDTree(pa).query(pb)
    assert dist.max() < 1e-3 and len(set(order)) == len(order)
    return order


def _rotations(tris: np.ndarray) -> np.ndarray:
    """Each triangle rotated to start at its smallest index (winding kept)."""
    k = tris.argmin(axis=1)[:, None]
    return np.take_along_axis(tris, (k + np.arange(3)) % 3, axis=1)


@pytest.mark.parametrize("encoding", [QUANT, MESHOPT], ids=["quantize", "meshopt"])
def test_skinned_morphed_positions_within_half_a_step(tmp_path, encoding):
    """The grid is folded into the inverse bind matrices: at rest a vertex moves at most
    half a step per axis (a whole one with a morph on: two roundings); posed by a rotated
    joint, the same error vector turns, so its length (sqrt(3)/2 steps) bounds it (the
    weights are put on the 1/255 grid first: their own rounding moves bent vertices more)."""
    a = skinned_strip()
    w = a.meshes[0].primitives[0].attributes["WEIGHTS_0"]
    w[:, 1] = np.rint(w[:, 1] * 255) / 255
    w[:, 0] = 1 - w[:, 1]
    b, _ = _roundtrip(a, encoding, tmp_path)
    step = _step(a)
    c, s = np.cos(0.6), np.sin(0.6)
    bent = {2: a.nodes[2].local_matrix() @ np.array([[1, 0, 0, 0], [0, c, -s, 0], [0, s, c, 0], [0, 0, 0, 1.0]])}
    sm_a, sm_b = a.submeshes()[0], b.submeshes()[0]
    order = _match(a, b)
    for morphs, bound in [(None, 0.5), ({"bulge": 1.0}, 1.0)]:
        err = np.abs(posed_positions(a, sm_a, None, morphs)[order] - posed_positions(b, sm_b, None, morphs)).max()
        assert err <= bound * step * 1.01, (morphs, err / step)
    err = np.linalg.norm(posed_positions(a, sm_a, a.world_matrices(bent))[order] - posed_positions(b, sm_b, b.world_matrices(bent)), axis=1).max()
    assert err <= np.sqrt(3) / 2 * step * 1.01, err / step
    assert not np.allclose(b.meshes[0].primitives[0].positions, a.meshes[0].primitives[0].positions, atol=1e-3), "positions were not quantized"


def test_attribute_bounds_and_unit_weights(tmp_path):
    a = skinned_strip()
    p = a.meshes[0].primitives[0]
    rng = np.random.default_rng(0)
    n = rng.normal(size=(p.vertex_count, 3))
    p.attributes["NORMAL"] = (n / np.linalg.norm(n, axis=1, keepdims=True)).astype(np.float32)
    w = np.zeros((p.vertex_count, 4), np.float32)
    w[:, :2] = rng.random((p.vertex_count, 2))
    p.attributes["WEIGHTS_0"] = w / w.sum(axis=1, keepdims=True)
    p.attributes["JOINTS_0"] = np.tile(np.array([[0, 1, 0, 0]], np.uint16), (p.vertex_count, 1))
    b, path = _roundtrip(a, QUANT, tmp_path)
    q = b.meshes[0].primitives[0]
    order = _match(a, b)
    assert np.abs(q.attributes["NORMAL"] - p.attributes["NORMAL"][order]).max() <= 0.5 / 127 + 1e-6
    assert np.abs(q.attributes["TEXCOORD_0"] - p.attributes["TEXCOORD_0"][order]).max() <= 0.5 / 65535 + 1e-7
    assert np.abs(q.attributes["WEIGHTS_0"] - p.attributes["WEIGHTS_0"][order]).max() <= 2.5 / 255 + 1e-6
    assert np.array_equal(q.attributes["JOINTS_0"], p.attributes["JOINTS_0"][order])
    assert np.array_equal(np.sort(_rotations(order[q.triangles()]), axis=0), np.sort(_rotations(p.triangles()), axis=0)), "same triangles, same winding"
    doc, blob = glb_parts(path.read_bytes())
    acc = doc["accessors"][doc["meshes"][0]["primitives"][0]["attributes"]["WEIGHTS_0"]]
    view = doc["bufferViews"][acc["bufferView"]]
    raw = np.frombuffer(blob, np.uint8, count=acc["count"] * 4, offset=view.get("byteOffset", 0)).reshape(-1, 4)
    assert (raw.astype(int).sum(axis=1) == 255).all(), "every vertex's weights sum to exactly 1"
    assert (acc["componentType"], acc["normalized"]) == (5121, True)


def test_meshopt_decodes_to_what_was_quantized(tmp_path):
    a = skinned_strip()
    q, _ = _roundtrip(a, QUANT, tmp_path, "q.glb")
    m, path = _roundtrip(a, MESHOPT, tmp_path, "m.glb")
    pq, pm = q.meshes[0].primitives[0], m.meshes[0].primitives[0]
    for k in pq.attributes:
        assert np.array_equal(pq.attributes[k], pm.attributes[k]), k
    assert np.array_equal(pq.targets[0]["POSITION"], pm.targets[0]["POSITION"])
    assert np.array_equal(_rotations(pq.triangles()), _rotations(pm.triangles()))
    assert np.array_equal(q.skins[0].inverse_bind_matrices, m.skins[0].inverse_bind_matrices)
    doc, _ = glb_parts(path.read_bytes())
    assert {"EXT_meshopt_compression", "KHR_mesh_quantization"} <= set(doc["extensionsRequired"])
    assert doc["buffers"][1]["extensions"]["EXT_meshopt_compression"] == {"fallback": True} and "uri" not in doc["buffers"][1]
    assert all("EXT_meshopt_compression" in doc["bufferViews"][acc["bufferView"]].get("extensions", {}) for acc in doc["accessors"])


def test_unskinned_grid_goes_into_the_node_unless_it_has_children(tmp_path):
    a = box_asset(n_boxes=2)
    a.nodes.append(Node(name="child", translation=(0, 1, 0)))
    a.nodes[1].children = [2]
    b, path = _roundtrip(a, QUANT, tmp_path)
    wa, wb = a.world_matrices(), b.world_matrices()
    for sa, sb in zip(a.submeshes(), b.submeshes()):
        pa, pb = posed_positions(a, sa, wa), posed_positions(b, sb, wb)
        near = np.abs(pa[:, None, :] - pb[None, :, :]).max(axis=2).min(axis=0)
        assert near.max() <= 0.5 * _step(a) * 1.01
    assert np.allclose(wb[2], wa[2]), "the child of a mesh node keeps its place"
    doc, _ = glb_parts(path.read_bytes())
    types = [doc["accessors"][m["primitives"][0]["attributes"]["POSITION"]]["componentType"] for m in doc["meshes"]]
    assert types == [5123, 5126], "box 0 on the grid; box 1 (it has a child) keeps floats"


def test_skin_shared_with_an_unskinned_instance_keeps_float_positions(tmp_path):
    """The skin's matrices cannot carry a grid for a mesh also drawn without it."""
    a = skinned_strip()
    a.nodes.append(Node(name="static copy", mesh=0))
    a.nodes[0].children.append(4)
    b, path = _roundtrip(a, QUANT, tmp_path)
    doc, _ = glb_parts(path.read_bytes())
    assert doc["accessors"][doc["meshes"][0]["primitives"][0]["attributes"]["POSITION"]]["componentType"] == 5126
    assert np.allclose(b.skins[0].inverse_bind_matrices, a.skins[0].inverse_bind_matrices)


def test_same_asset_same_bytes_and_gltf_json_too(tmp_path):
    a = skinned_strip()
    assert gltf_io.to_glb_bytes(a, MESHOPT) == gltf_io.to_glb_bytes(skinned_strip(), MESHOPT)
    b, path = _roundtrip(a, MESHOPT, tmp_path, "out.gltf")
    doc = json.loads(path.read_text())
    assert doc["buffers"][0]["uri"].startswith("data:") and "uri" not in doc["buffers"][1]
    assert np.array_equal(b.meshes[0].primitives[0].attributes["JOINTS_0"], a.meshes[0].primitives[0].attributes["JOINTS_0"][_match(a, b)])


def test_reordering_keeps_merged_parts_and_blend_draw_order(tmp_path):
    """Triangles move only inside each merged part; a BLEND primitive keeps its draw order."""
    a = skinned_strip()
    p = a.meshes[0].primitives[0]
    half = p.triangle_count // 2
    p.indices = p.triangles()[np.random.default_rng(1).permutation(p.triangle_count)].reshape(-1)
    p.extras["merged_from"] = [{"name": "x", "first_triangle": 0, "triangles": half}, {"name": "y", "first_triangle": half, "triangles": p.triangle_count - half}]
    kept = p.indices.copy()
    for blend in (False, True):
        a.materials[0].alpha_mode = "BLEND" if blend else "OPAQUE"
        b, _ = _roundtrip(a, MESHOPT, tmp_path, f"{blend}.glb")
        assert np.array_equal(p.indices, kept), "writing leaves the asset as it was"
        got = _rotations(_match(a, b)[b.meshes[0].primitives[0].triangles()])
        want = _rotations(p.triangles())
        if blend:
            assert np.array_equal(got, want)
        else:
            assert not np.array_equal(got, want), "opaque triangles were reordered for the vertex cache"
            for lo, hi in ((0, half), (half, p.triangle_count)):
                assert np.array_equal(np.sort(got[lo:hi], axis=0), np.sort(want[lo:hi], axis=0))


def test_default_writes_floats_and_no_extension():
    doc, _ = to_document(skinned_strip())
    assert "extensionsUsed" not in doc
    assert all(acc["componentType"] in (5126, 5121, 5123, 5125) and not acc.get("normalized") for acc in doc["accessors"])



def _every_attribute():
    """Boxes with tangents, colours, UVs in [0, 1] and a set beyond it (kept float)."""
    a = box_asset(n_boxes=2)
    rng = np.random.default_rng(2)
    for m in a.meshes:
        p = m.primitives[0]
        n = p.vertex_count
        t = np.cross(p.attributes["NORMAL"], [0.0, 0.0, 1.0]) + np.cross(p.attributes["NORMAL"], [0.0, 1.0, 0.0])
        p.attributes["TANGENT"] = np.concatenate([t / np.linalg.norm(t, axis=1, keepdims=True), np.ones((n, 1))], axis=1).astype(np.float32)
        p.attributes["COLOR_0"] = rng.random((n, 4)).astype(np.float32)
        p.attributes["TEXCOORD_0"] = rng.random((n, 2)).astype(np.float32)
        p.attributes["TEXCOORD_1"] = (rng.random((n, 2)) * 3 - 1).astype(np.float32)
    return a


def test_every_attribute_kind_round_trips(tmp_path):
    a = _every_attribute()
    b, path = _roundtrip(a, MESHOPT, tmp_path)
    doc, _ = glb_parts(path.read_bytes())
    fmt = {k: (doc["accessors"][i]["componentType"], doc["accessors"][i].get("normalized", False)) for k, i in doc["meshes"][0]["primitives"][0]["attributes"].items()}
    assert fmt == {"POSITION": (5123, False), "NORMAL": (5120, True), "TANGENT": (5120, True), "TEXCOORD_0": (5123, True), "TEXCOORD_1": (5126, False), "COLOR_0": (5123, True)}
    for pa, pb in zip(a.meshes[0].primitives, b.meshes[0].primitives):
        d = np.abs(pa.positions[:, None, :] - (pb.positions * _step(a) + pa.positions.min(axis=0))[None]).max(axis=2)
        order = d.argmin(axis=0)
        assert np.abs(pb.attributes["TANGENT"] - pa.attributes["TANGENT"][order]).max() <= 0.5 / 127 + 1e-6
        assert np.abs(pb.attributes["COLOR_0"] - pa.attributes["COLOR_0"][order]).max() <= 0.5 / 65535 + 1e-7
        assert np.array_equal(pb.attributes["TEXCOORD_1"], pa.attributes["TEXCOORD_1"][order])


@pytest.mark.parametrize("encoding", [QUANT, MESHOPT], ids=["quantize", "meshopt"])
def test_validator_finds_no_errors(validator_ready, tmp_path, encoding):
    """No errors, and no warning the float output does not have (the strip's own are kept)."""
    for name, asset in {"strip": skinned_strip(), "boxes": _every_attribute()}.items():
        reports = {}
        for enc in (MeshEncoding(), encoding):
            p = tmp_path / f"{name}_{enc.mode}.glb"
            gltf_io.save(asset, p, encoding=enc)
            reports[enc.mode] = validate(p)
        rep = reports[encoding.mode]
        assert rep["numErrors"] == 0, [m for m in rep["messages"] if m["severity"] == 0]
        warned = {mode: {(m["code"], m.get("pointer")) for m in r["messages"] if m["severity"] == 1} for mode, r in reports.items()}
        assert warned[encoding.mode] <= warned["none"], "(the validator cannot read meshopt data, so it checks less there)"


def test_makehuman_meshopt_is_valid_and_smaller(validator_ready, makehuman_path, tmp_path):
    a = gltf_io.load(makehuman_path)
    plain, packed = tmp_path / "plain.glb", tmp_path / "packed.glb"
    gltf_io.save(a, plain)
    gltf_io.save(a, packed, encoding=MESHOPT)
    rep = validate(packed)
    assert rep["numErrors"] == 0, [m for m in rep["messages"] if m["severity"] == 0]
    image_bytes = sum(len(im.data) for im in a.images)
    assert packed.stat().st_size - image_bytes < 0.4 * (plain.stat().st_size - image_bytes)
    b = gltf_io.load(packed)
    assert [len(p.targets) for m in b.meshes for p in m.primitives] == [len(p.targets) for m in a.meshes for p in m.primitives]


def test_default_factors_left_out_read_back_as_floats(tmp_path):
    """The writer leaves default factors out; they must come back as floats (pyrender reads an
    integer colour as 0..255, which drew BLEND/MASK parts black after a round trip)."""
    a = box_asset()
    a.materials[0].alpha_mode = "BLEND"
    b, path = _roundtrip(a, MeshEncoding(), tmp_path)
    doc, _ = glb_parts(path.read_bytes())
    assert "pbrMetallicRoughness" not in doc["materials"][0]
    m = b.materials[0]
    assert all(isinstance(x, float) for x in (*m.base_color_factor, *m.emissive_factor))
