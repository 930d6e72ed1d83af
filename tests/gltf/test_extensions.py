"""The extension registry: each extension's declared behaviour is the one the reader, prune and atlas apply."""

import json
import math

import numpy as np
import pytest

from pipeline.errors import InputError
from pipeline.gltf import extensions
from pipeline.gltf import io as gltf_io
from pipeline.gltf.asset import Image, Texture, TextureRef
from pipeline.gltf.extensions import khr_materials, khr_texture_transform
from pipeline.gltf.writer import to_document
from pipeline.mesh.prune import prune
from pipeline.texture.images import encode_png
from tests.builders import box_asset, draco_parts, glb_bytes, glb_parts, meshopt_parts, skinned_strip


def test_every_module_registers_one_extension_and_names_are_unique():
    exts = extensions.registry()
    assert len(exts) == len(extensions.EXTENSION_MODULES)
    names = [n for e in exts for n in e.names]
    assert len(names) == len(set(names))
    assert all(e.read in ("decoded", "refused") or e.read.startswith("carried") for e in exts)
    assert all(e.refused_as for e in exts if e.read == "refused")


def test_lookup_exact_prefix_and_unknown():
    assert extensions.lookup("KHR_materials_clearcoat") is extensions.lookup("KHR_materials_sheen") is not None
    assert extensions.lookup("KHR_texture_basisu").read.startswith("carried")
    assert extensions.lookup("VENDOR_thing") is None
    assert extensions.refused(["KHR_texture_transform", "KHR_texture_basisu"]) is None  # KTX2 is transcoded now
    assert [e.image_mime for e in extensions.image_extensions()] == ["image/webp", "image/ktx2"]
    assert extensions.lookup("KHR_draco_mesh_compression").read == "decoded"
    assert extensions.lookup("EXT_meshopt_compression").read == extensions.lookup("KHR_meshopt_compression").read == "decoded"
    assert extensions.refused(["KHR_texture_transform", "VENDOR_thing"]) is None


@pytest.mark.parametrize("name", ["EXT_meshopt_compression", "KHR_meshopt_compression"])
def test_meshopt_views_decode_to_the_uncompressed_arrays_and_leave_the_output(tmp_path, name):
    a = skinned_strip()
    plain = gltf_io.load(_saved(tmp_path / "plain.glb", *to_document(a)))
    doc, blob = meshopt_parts(a, name)
    assert len(blob) < len(to_document(a)[1])
    b = gltf_io.load(_saved(tmp_path / "m.glb", doc, blob))
    pa, pb = plain.meshes[0].primitives[0], b.meshes[0].primitives[0]
    for k in pa.attributes:
        np.testing.assert_array_equal(pa.attributes[k], pb.attributes[k])
    np.testing.assert_array_equal(_rotated(pa.triangles()), _rotated(pb.triangles()))  # the codec may rotate triangles
    np.testing.assert_array_equal(pa.targets[0]["POSITION"], pb.targets[0]["POSITION"])
    np.testing.assert_array_equal(plain.skins[0].inverse_bind_matrices, b.skins[0].inverse_bind_matrices)
    assert name not in b.extensions_used + b.extensions_required
    out, _ = glb_parts(gltf_io.to_glb_bytes(b))
    assert name not in json.dumps(out)


def test_corrupt_meshopt_stream_is_a_located_error(tmp_path):
    doc, blob = meshopt_parts(skinned_strip())
    ext = doc["bufferViews"][0]["extensions"]["EXT_meshopt_compression"]
    bad = bytearray(blob)
    bad[ext["byteOffset"] : ext["byteOffset"] + ext["byteLength"]] = b"\xff" * ext["byteLength"]
    with pytest.raises(InputError, match=r"bufferViews\[0\].*AVATAR_MESHOPT_DATA_INVALID"):
        gltf_io.load(_saved(tmp_path / "bad.glb", doc, bytes(bad)))


def test_fallback_buffer_read_without_decoding_is_refused(tmp_path):
    doc, blob = meshopt_parts(skinned_strip())
    del doc["bufferViews"][0]["extensions"]
    with pytest.raises(InputError, match="AVATAR_MESHOPT_FALLBACK_READ"):
        gltf_io.load(_saved(tmp_path / "fb.glb", doc, blob))


def _rotated(tris: np.ndarray) -> np.ndarray:
    """Each triangle rotated to start at its smallest index (same winding)."""
    k = tris.argmin(axis=1)[:, None]
    return np.take_along_axis(tris, (k + np.arange(3)) % 3, axis=1)


def _saved(path, doc, blob):
    path.write_bytes(glb_bytes(doc, blob))
    return path


def test_draco_primitive_decodes_to_the_mesh_and_saves_uncompressed(tmp_path):
    a = skinned_strip()
    doc, blob = draco_parts(a)
    pos = np.asarray(doc["accessors"][doc["meshes"][0]["primitives"][0]["attributes"]["POSITION"]]["min"])
    b = gltf_io.load(_saved(tmp_path / "d.glb", doc, blob))
    pa, pb = a.meshes[0].primitives[0], b.meshes[0].primitives[0]
    np.testing.assert_allclose(pb.attributes["POSITION"], pa.attributes["POSITION"], atol=1e-3)  # 11-bit quantized: min/max no longer exact
    np.testing.assert_allclose(pb.attributes["TEXCOORD_0"], pa.attributes["TEXCOORD_0"], atol=1e-3)
    np.testing.assert_array_equal(pb.attributes["JOINTS_0"], pa.attributes["JOINTS_0"])
    np.testing.assert_allclose(pb.attributes["WEIGHTS_0"], pa.attributes["WEIGHTS_0"], atol=1e-6)
    np.testing.assert_array_equal(_rotated(pb.triangles()), _rotated(pa.triangles()))
    assert pb.targets and not pb.extensions and pos.shape == (3,)
    out, _ = glb_parts(gltf_io.to_glb_bytes(b))
    assert "KHR_draco_mesh_compression" not in json.dumps(out)


def test_corrupt_draco_stream_is_a_located_error(tmp_path):
    doc, blob = draco_parts(skinned_strip())
    view = doc["bufferViews"][-1]
    bad = bytearray(blob)
    bad[view["byteOffset"] + 8 : view["byteOffset"] + view["byteLength"]] = b"\x5a" * (view["byteLength"] - 8)
    with pytest.raises(InputError, match=r"meshes\[0\]\.primitives\[0\]\.extensions.*AVATAR_DRACO"):
        gltf_io.load(_saved(tmp_path / "bad.glb", doc, bytes(bad)))


def test_khr_materials_texture_infos_are_carried_and_remapped_by_prune(tmp_path):
    a = box_asset(n_boxes=2)
    px = encode_png(np.ones((2, 2, 4), np.float32))
    a.images = [Image(px), Image(px)]
    a.textures = [Texture(source=0), Texture(source=1)]
    a.materials[0].base_color_texture = TextureRef(index=0)
    a.materials[1].extensions = {"KHR_materials_clearcoat": {"clearcoatFactor": 1.0, "clearcoatTexture": {"index": 1, "texCoord": 0}}}
    assert [ti["index"] for ti in khr_materials.texture_infos(a.materials[1].extensions)] == [1]
    a.nodes[0].mesh = None  # drop Box0: texture 0 goes, the clearcoat texture becomes 0
    removed = prune(a)
    assert removed["textures"] == 1
    assert a.materials[0].extensions["KHR_materials_clearcoat"]["clearcoatTexture"]["index"] == 0
    gltf_io.save(a, tmp_path / "c.gltf")
    back = json.loads((tmp_path / "c.gltf").read_text())
    assert back["materials"][0]["extensions"]["KHR_materials_clearcoat"]["clearcoatTexture"] == {"index": 0, "texCoord": 0}


def test_texture_transform_matrix_and_tex_coord_override():
    ref = TextureRef(index=0, tex_coord=0, extensions={"KHR_texture_transform": {"offset": [0.5, 0.25], "rotation": math.pi / 2, "scale": [2.0, 3.0], "texCoord": 1}})
    m = khr_texture_transform.matrix(ref)
    uv = m @ np.array([1.0, 0.0, 1.0])  # scale -> (2, 0); rotate by +90 deg (glTF's clockwise UV rotation) -> (0, -2); offset
    np.testing.assert_allclose(uv[:2], [0.5, -1.75], atol=1e-12)
    assert khr_texture_transform.tex_coord(ref) == 1
    assert khr_texture_transform.tex_coord(TextureRef(index=0, tex_coord=1)) == 1
    np.testing.assert_array_equal(khr_texture_transform.matrix(None), np.eye(3))
