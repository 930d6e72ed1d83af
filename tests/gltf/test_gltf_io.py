"""Round trips of the Asset model through glTF, and faithful decoding."""

import base64
import json

import numpy as np
import pytest

from pipeline.gltf import io as gltf_io
from pipeline.gltf.stats import measure
from pipeline.gltf.writer import to_document
from tests.builders import glb_bytes, glb_parts, skinned_strip


def test_skinned_morph_roundtrip(tmp_path):
    a = skinned_strip()
    a.meshes[0].extras["custom"] = {"keep": 1}
    a.nodes[0].extensions["VENDOR_thing"] = {"x": 2}
    a.extensions_used = ["VENDOR_thing"]
    p = tmp_path / "strip.glb"
    gltf_io.save(a, p)
    b = gltf_io.load(p)
    pa, pb = a.meshes[0].primitives[0], b.meshes[0].primitives[0]
    for k in pa.attributes:
        np.testing.assert_allclose(pa.attributes[k], pb.attributes[k], atol=1e-7)
    np.testing.assert_array_equal(pa.indices, pb.indices)
    np.testing.assert_allclose(pa.targets[0]["POSITION"], pb.targets[0]["POSITION"])
    assert b.meshes[0].target_names == ["bulge"]
    assert b.meshes[0].extras == {"custom": {"keep": 1}}
    assert b.nodes[0].extensions == {"VENDOR_thing": {"x": 2}}
    assert b.extensions_used == ["VENDOR_thing"]
    np.testing.assert_allclose(b.skins[0].inverse_bind_matrices, a.skins[0].inverse_bind_matrices, atol=1e-7)
    assert b.skins[0].joints == [1, 2] and b.skins[0].skeleton == 1
    assert b.materials[0].base_color_factor == pytest.approx((0.8, 0.2, 0.2, 1.0))
    # saving is deterministic
    assert gltf_io.to_glb_bytes(b) == gltf_io.to_glb_bytes(gltf_io.load(p))


def test_gltf_with_external_and_data_uri_buffers(tmp_path):
    a = skinned_strip()
    doc, blob = to_document(a)
    (tmp_path / "strip.bin").write_bytes(blob)
    doc["buffers"] = [{"byteLength": len(blob), "uri": "strip.bin"}]
    (tmp_path / "ext.gltf").write_text(json.dumps(doc))
    ext = gltf_io.load(tmp_path / "ext.gltf")
    doc["buffers"] = [{"byteLength": len(blob), "uri": "data:application/octet-stream;base64," + base64.b64encode(blob).decode()}]
    (tmp_path / "embedded.gltf").write_text(json.dumps(doc))
    emb = gltf_io.load(tmp_path / "embedded.gltf")
    for x in (ext, emb):
        np.testing.assert_allclose(x.meshes[0].primitives[0].positions, a.meshes[0].primitives[0].positions)
    gltf_io.save(emb, tmp_path / "out.gltf")
    again = gltf_io.load(tmp_path / "out.gltf")
    assert again.meshes[0].primitives[0].triangle_count == a.meshes[0].primitives[0].triangle_count


def test_quantised_normalised_and_sparse_decoded(tmp_path):
    a = skinned_strip()
    data = gltf_io.to_glb_bytes(a)
    doc, blob = glb_parts(data)
    blob = bytearray(blob)
    blob += b"\0" * (-len(blob) % 4)  # accessors start 4-byte aligned (ACCESSOR_TOTAL_OFFSET_ALIGNMENT)
    prim = doc["meshes"][0]["primitives"][0]
    uv = a.meshes[0].primitives[0].attributes["TEXCOORD_0"]
    q = np.rint(uv * 65535).astype(np.uint16).tobytes()
    off = len(blob)
    blob += q
    doc["bufferViews"].append({"buffer": 0, "byteOffset": off, "byteLength": len(q)})
    doc["accessors"].append({"bufferView": len(doc["bufferViews"]) - 1, "componentType": 5123, "normalized": True, "count": len(uv), "type": "VEC2"})
    prim["attributes"]["TEXCOORD_0"] = len(doc["accessors"]) - 1
    # sparse morph target: two vertices moved, no base bufferView
    idx = np.array([1, 3], np.uint16).tobytes()
    vals = np.array([[0, 0, 1], [0, 2, 0]], np.float32).tobytes()
    o1 = len(blob)
    blob += idx
    o2 = len(blob)
    blob += vals
    doc["bufferViews"] += [{"buffer": 0, "byteOffset": o1, "byteLength": 4}, {"buffer": 0, "byteOffset": o2, "byteLength": len(vals)}]
    nv = len(doc["bufferViews"])
    doc["accessors"].append(
        {"componentType": 5126, "count": len(uv), "type": "VEC3", "min": [0, 0, 0], "max": [0, 2, 1], "sparse": {"count": 2, "indices": {"bufferView": nv - 2, "componentType": 5123}, "values": {"bufferView": nv - 1}}}
    )
    prim["targets"] = [{"POSITION": len(doc["accessors"]) - 1}]
    doc["buffers"][0]["byteLength"] = len(blob)
    p = tmp_path / "q.glb"
    p.write_bytes(glb_bytes(doc, bytes(blob)))
    b = gltf_io.load(p)
    pb = b.meshes[0].primitives[0]
    assert pb.attributes["TEXCOORD_0"].dtype == np.float32
    np.testing.assert_allclose(pb.attributes["TEXCOORD_0"], uv, atol=1 / 65535)
    t = pb.targets[0]["POSITION"]
    assert t[1].tolist() == [0, 0, 1] and t[3].tolist() == [0, 2, 0] and np.abs(np.delete(t, [1, 3], 0)).max() == 0


def test_makehuman_roundtrip(makehuman_path, tmp_path):
    a = gltf_io.load(makehuman_path)
    m = measure(a)
    assert len(m["meshes"]) == 10
    assert m["totals"]["triangles"] == 39668
    assert m["totals"]["bones"] == 163
    out = tmp_path / "mh.glb"
    gltf_io.save(a, out)
    b = gltf_io.load(out)
    mb = measure(b)
    assert mb["totals"] == m["totals"]
    assert [x["name"] for x in mb["meshes"]] == [x["name"] for x in m["meshes"]]
    assert b.joint_names() == a.joint_names()
    np.testing.assert_allclose(b.skins[0].inverse_bind_matrices, a.skins[0].inverse_bind_matrices, atol=1e-6)
    assert [(x.name, x.alpha_mode, x.base_color_factor) for x in b.materials] == [(x.name, x.alpha_mode, x.base_color_factor) for x in a.materials]
    assert b.images[0].data == a.images[0].data
    for sa, sb in zip(a.submeshes(), b.submeshes()):
        pa, pb = a.primitive(sa), b.primitive(sb)
        assert set(pa.attributes) == set(pb.attributes)
        np.testing.assert_array_equal(pa.attributes["JOINTS_0"], pb.attributes["JOINTS_0"])
        np.testing.assert_allclose(pa.attributes["WEIGHTS_0"], pb.attributes["WEIGHTS_0"], atol=1e-6)


def test_external_image_uri_loaded_and_embedded_on_save(tmp_path):
    from pipeline.gltf.asset import Image, Texture, TextureRef
    from pipeline.texture.images import decode_rgba, encode_png

    a = skinned_strip()
    png = encode_png(np.full((4, 8, 4), 0.5, np.float32))
    a.images = [Image(png, "image/png", "tex")]
    a.textures = [Texture(source=0)]
    a.materials[0].base_color_texture = TextureRef(index=0)
    doc, blob = to_document(a)
    (tmp_path / "tex dir").mkdir()
    (tmp_path / "tex dir" / "t.png").write_bytes(png)
    doc["images"] = [{"uri": "tex%20dir/t.png", "name": "tex"}]
    doc["buffers"] = [{"byteLength": len(blob), "uri": "b.bin"}]
    (tmp_path / "b.bin").write_bytes(blob)
    (tmp_path / "a.gltf").write_text(json.dumps(doc))
    b = gltf_io.load(tmp_path / "a.gltf")
    assert b.images[0].data == png and b.images[0].size() == (8, 4)
    assert decode_rgba(b.images[0].data).shape == (4, 8, 4)
    gltf_io.save(b, tmp_path / "out.glb")
    c = gltf_io.load(tmp_path / "out.glb")
    assert c.images[0].data == png and c.materials[0].base_color_texture.index == 0


def test_interleaved_vertex_buffer_with_accessor_offsets(tmp_path):
    """POSITION and NORMAL interleaved in one strided bufferView (as gltf-transform writes)."""
    a = skinned_strip()
    prim = a.meshes[0].primitives[0]
    pos, nrm = prim.attributes["POSITION"], prim.attributes["NORMAL"]
    inter = np.concatenate([pos, nrm], axis=1).astype(np.float32).tobytes()
    doc, blob = to_document(a)
    blob = bytearray(blob)
    off = len(blob)
    blob += inter
    doc["bufferViews"].append({"buffer": 0, "byteOffset": off, "byteLength": len(inter), "byteStride": 24})
    vi = len(doc["bufferViews"]) - 1
    attrs = doc["meshes"][0]["primitives"][0]["attributes"]
    doc["accessors"][attrs["POSITION"]].update(bufferView=vi, byteOffset=0)
    doc["accessors"][attrs["NORMAL"]].update(bufferView=vi, byteOffset=12)
    doc["buffers"][0]["byteLength"] = len(blob)
    p = tmp_path / "inter.glb"
    p.write_bytes(glb_bytes(doc, bytes(blob)))
    b = gltf_io.load(p)
    np.testing.assert_array_equal(b.meshes[0].primitives[0].attributes["POSITION"], pos)
    np.testing.assert_array_equal(b.meshes[0].primitives[0].attributes["NORMAL"], nrm)
