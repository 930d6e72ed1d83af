"""``encode_textures``: KTX2 (ETC1S colour, UASTC normal maps) or WebP, with or without a fallback."""

import numpy as np
import pytest

from pipeline.gltf import io as gltf_io
from pipeline.gltf.asset import Material
from pipeline.gltf.images import has_alpha
from pipeline.gltf.stats import totals
from pipeline.gltf.validator import validate
from pipeline.gltf.writer import MeshEncoding
from pipeline.ops import encode_textures
from pipeline.ops.base import OpContext
from pipeline.recipe.schema import parse_recipe
from pipeline.texture.images import decode_image, encode_png
from tests.builders import pattern, quad


def _normal_map(w=64, h=64) -> np.ndarray:
    """A smooth bump's tangent-space normals, as a normal map stores them."""
    y, x = (np.mgrid[0:h, 0:w] + 0.5) / np.array([h, w])[:, None, None]
    n = np.stack([0.4 * np.sin(6 * x), 0.4 * np.cos(5 * y), np.ones_like(x)], axis=2)
    n /= np.linalg.norm(n, axis=2, keepdims=True)
    return np.concatenate([n * 0.5 + 0.5, np.ones((h, w, 1))], axis=2).astype(np.float32)


def _asset(alpha: bool = True):
    colour = pattern(64, 64, 1)
    if alpha:
        colour[..., 3] = np.linspace(0.2, 1.0, 64)[None, :]
    a = quad(Material(name="skin", alpha_mode="BLEND" if alpha else "OPAQUE"), image=encode_png(colour), normal_image=encode_png(_normal_map()))
    return a, colour


def _run(a, **kw):
    return encode_textures.run(a, a.submeshes(), encode_textures.Options(op="encode_textures", **kw), OpContext())


def test_ktx2_colour_etc1s_normals_uastc_no_fallback():
    import alktx2

    a, colour = _asset()
    before = totals(a)
    m = _run(a)
    assert [im.mime_type for im in a.images] == ["image/ktx2", "image/ktx2"]
    colour_tex, normal_tex = a.textures[a.materials[0].base_color_texture.index], a.textures[a.materials[0].normal_texture.index]
    assert colour_tex.source is None and normal_tex.source is None
    info = {k: alktx2.inspect_ktx2(a.images[t.extensions["KHR_texture_basisu"]["source"]].data) for k, t in (("colour", colour_tex), ("normal", normal_tex))}
    assert info["colour"]["is_etc1s"] and info["colour"]["is_srgb"] and info["colour"]["has_alpha"] and info["colour"]["levels"] == 7
    assert info["normal"]["is_uastc"] and not info["normal"]["is_srgb"] and not info["normal"]["has_alpha"]
    assert "KHR_texture_basisu" in a.extensions_required
    got = decode_image(a, colour_tex.extensions["KHR_texture_basisu"]["source"])
    assert np.abs(got - colour).mean() < 0.05, "ETC1S at quality 75 is close on a smooth pattern (alpha too)"
    nrm = decode_image(a, normal_tex.extensions["KHR_texture_basisu"]["source"])
    assert np.abs(nrm - _normal_map()).mean() < 0.005 and np.abs(nrm - _normal_map()).max() < 0.08, "UASTC keeps normal maps close"
    assert m["pruned"]["images"] == 2 and m["bytes_after"] == sum(len(im.data) for im in a.images)
    after = totals(a)
    for key in ("texture_bytes", "vrchat_pc_texture_mb", "vrchat_mobile_texture_mb", "max_texture_size"):
        assert after[key] == before[key], key


def test_opaque_rgba_png_is_counted_without_alpha_once_encoded():
    """Alpha is stored only where some texel needs it (the platforms count RGB cheaper)."""
    a, _ = _asset(alpha=False)
    assert has_alpha(a.images[0].data)  # the PNG carries an opaque alpha channel
    _run(a)
    assert not has_alpha(a.images[a.textures[0].extensions["KHR_texture_basisu"]["source"]].data)


def test_fallback_keeps_the_png_as_core_source():
    a, _ = _asset()
    _run(a, fallback=True)
    for tex in a.textures:
        assert a.images[tex.source].mime_type == "image/png"
        assert a.images[tex.extensions["KHR_texture_basisu"]["source"]].mime_type == "image/ktx2"
    assert "KHR_texture_basisu" in a.extensions_used and "KHR_texture_basisu" not in a.extensions_required


def test_webp_lossy_colour_lossless_normals():
    a, colour = _asset()
    m = _run(a, format="webp")
    assert {im.mime_type for im in a.images} == {"image/webp"}
    ntex = a.textures[a.materials[0].normal_texture.index]
    nrm = decode_image(a, ntex.extensions["EXT_texture_webp"]["source"])
    assert np.array_equal(np.rint(nrm * 255), np.rint(_normal_map() * 255)), "normal map bit-exact"
    ctex = a.textures[a.materials[0].base_color_texture.index]
    assert np.abs(decode_image(a, ctex.extensions["EXT_texture_webp"]["source"]) - colour).mean() < 0.02
    assert [r["codec"] for r in m["images"]] == ["lossy q90", "lossless"]


def test_encoded_images_are_left_and_the_same_input_gives_the_same_bytes():
    a, _ = _asset()
    b, _ = _asset()
    _run(a, threads=4)
    _run(b, threads=4)
    assert [im.data for im in a.images] == [im.data for im in b.images]
    again = _run(a)
    assert again["images"] == [] and len(again["already_encoded"]) == 2


def test_recipe_step_parses_and_bad_values_are_located():
    rec = parse_recipe({"input": "x.glb", "steps": [{"op": "encode_textures", "quality": 60}]})
    assert rec.steps[0].quality == 60 and rec.steps[0].format == "ktx2"
    from pipeline.errors import InputError

    with pytest.raises(InputError, match=r"steps\[0\] \(encode_textures\)\.quality"):
        parse_recipe({"input": "x.glb", "steps": [{"op": "encode_textures", "quality": 0}]})



@pytest.mark.parametrize("kw", [{}, {"fallback": True}, {"format": "webp"}], ids=["ktx2", "ktx2+fallback", "webp"])
def test_outputs_validate_and_reload(validator_ready, tmp_path, kw):
    a, _ = _asset()
    _run(a, **kw)
    p = tmp_path / "out.glb"
    gltf_io.save(a, p, encoding=MeshEncoding("meshopt"))
    rep = validate(p)
    assert rep["numErrors"] == 0, [m for m in rep["messages"] if m["severity"] == 0]
    b = gltf_io.load(p)
    assert [im.data for im in b.images] == [im.data for im in a.images]


def test_textures_only_material_extensions_use_are_left_with_a_warning():
    from pipeline.gltf.asset import Image, Texture

    a, _ = _asset(alpha=False)
    a.images.append(Image(encode_png(pattern(16, 16, 3))))
    a.textures.append(Texture(source=len(a.images) - 1))
    a.materials[0].extensions["KHR_materials_sheen"] = {"sheenColorTexture": {"index": len(a.textures) - 1}}
    m = _run(a)
    assert len(m["images"]) == 2 and len(m["warnings"]) == 1 and "only by material extensions" in m["warnings"][0]
    assert sorted(im.mime_type for im in a.images) == ["image/ktx2", "image/ktx2", "image/png"]
