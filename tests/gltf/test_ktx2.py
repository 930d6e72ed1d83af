"""KHR_texture_basisu: the KTX2 image is the texture (decoded pixels, stats, renders, atlases, pruning, output lists)."""

from __future__ import annotations

import struct

import numpy as np
import pytest

from pipeline.cli import main
from pipeline.errors import InputError
from pipeline.gltf import io as gltf_io
from pipeline.gltf.asset import TextureRef
from pipeline.gltf.extensions import texture_image
from pipeline.gltf.stats import measure
from pipeline.mesh.prune import prune
from pipeline.texture.images import decode_image, decode_rgba
from tests.builders import add_texture, glb_parts, ktx2_asset, pattern, quantised, skinned_strip

UASTC_MEAN_ERROR = 3 / 255
"""Mean |decoded - source| of UASTC at quality 100 on ``pattern(64, 64, 2)``: measured 2.14/255."""
UASTC_MAX_ERROR = 24 / 255
"""Largest texel error there: measured 18/255 (4x4 blocks on the pattern's steepest gradients)."""


@pytest.fixture(scope="module")
def source():
    return quantised(pattern(64, 64, 2))


def _saved(asset, tmp_path, name="k.glb"):
    path = tmp_path / name
    gltf_io.save(asset, path)
    return path


def test_ktx2_texture_loads_counts_and_decodes_within_the_codec_error(source, tmp_path):
    a = gltf_io.load(_saved(ktx2_asset(source), tmp_path))
    assert a.images[0].mime_type == "image/ktx2" and texture_image(a.textures[0]) == 0
    assert measure(a)["totals"]["texture_bytes"] > 64 * 64 * 4  # from the KTX2 header (was 0)
    err = np.abs(decode_image(a, 0) - source)
    assert err.mean() <= UASTC_MEAN_ERROR and err.max() <= UASTC_MAX_ERROR, (err.mean() * 255, err.max() * 255)


@pytest.mark.parametrize("codec, bound", [("uastc", 0.03), ("etc1s", 0.13)])  # measured 0.017, 0.090
def test_odd_sized_ktx2_decodes_at_its_own_size(codec, bound):
    """The transcoder pads to whole 4x4 blocks (64x32 here); the image is cut back to the header's size."""
    tex = quantised(pattern(61, 30, 1))
    px = decode_image(ktx2_asset(tex, codec=codec), 0)
    assert px.shape == (30, 61, 4) and np.abs(px - tex)[..., :3].mean() < bound


def test_ktx2_texture_renders(source):
    from pipeline.render import render_asset

    a = ktx2_asset(source)
    plain = ktx2_asset(source)
    plain.materials[0].base_color_texture = None
    assert np.abs(render_asset(a, "full", size=64).astype(int) - render_asset(plain, "full", size=64).astype(int)).max() > 40


def test_ktx2_textures_merge_into_the_atlas_with_their_pixels(source, tmp_path):
    """A KTX2 base colour bakes into the PNG atlas as its decoded pixels would in a PNG texture."""
    from pipeline.ops import merge
    from pipeline.ops.base import OpContext

    a = ktx2_asset(source)
    png = skinned_strip()
    png.materials[0].base_color_texture = TextureRef(add_texture(png, decode_image(a, 0)))
    for x in (a, png):
        x.meshes[0].primitives.append(x.meshes[0].primitives[0].copy())  # two parts: one alone is not merged
        assert merge.run(x, x.submeshes(), merge.Options(op="merge"), OpContext())["merged"] == 2
    b = gltf_io.load(_saved(a, tmp_path))
    assert "KHR_texture_basisu" not in b.extensions_used + b.extensions_required  # the atlas is PNG

    def atlas(x):
        return decode_rgba(x.images[x.textures[x.materials[0].base_color_texture.index].source].data)

    assert np.array_equal(atlas(b), atlas(png)) and atlas(png)[..., :3].std() > 0.05


def test_prune_keeps_and_remaps_the_ktx2_image(source):
    a = ktx2_asset(source, unused_first=True)
    keep = a.images[1].data
    assert prune(a)["images"] == 1 and a.images[0].data == keep
    assert a.textures[0].extensions["KHR_texture_basisu"]["source"] == 0


def test_output_declares_basisu_exactly_while_it_holds_ktx2_images(source):
    a = ktx2_asset(source)
    doc, _ = glb_parts(gltf_io.to_glb_bytes(a))
    assert doc["extensionsUsed"] == doc["extensionsRequired"] == ["KHR_texture_basisu"]
    a.materials[0].base_color_texture = None
    prune(a)
    doc, _ = glb_parts(gltf_io.to_glb_bytes(a))
    assert "extensionsUsed" not in doc and "extensionsRequired" not in doc


def _level0(data: bytes) -> tuple[int, int]:
    off, length, _ = struct.unpack_from("<3Q", data, 80)
    return off, length


@pytest.mark.parametrize(
    "corrupt, needle",
    [
        (lambda k: k[: sum(_level0(k)) - 1], "level 0"),  # cut inside the pixel data
        (lambda k: k[:20] + struct.pack("<I", 1 << 20) + k[24:], "size"),  # a flipped bit in the width
        (lambda k: k[:40] + struct.pack("<I", 9) + k[44:], "mip levels"),
    ],
    ids=["truncated", "width", "levels"],
)
def test_a_corrupt_ktx2_container_is_exit_2_naming_the_image(source, tmp_path, capsys, corrupt, needle):
    a = ktx2_asset(source)
    a.images[0].data = corrupt(a.images[0].data)
    path = _saved(a, tmp_path)
    assert main(["inspect", str(path), "--json"]) == 2
    err = capsys.readouterr().err
    assert str(path) in err and "images[0]" in err and "IMAGE_DATA_INVALID" in err and needle in err, err


def test_ktx2_data_the_transcoder_rejects_is_a_located_error_not_a_blank_texture(source, tmp_path, capsys):
    """The container is sound but the BasisLZ codebooks are not: loading passes, decoding names images[i]."""
    a = ktx2_asset(source, unused_first=True, codec="etc1s")
    k = bytearray(a.images[1].data)
    sgd_off, sgd_len = struct.unpack_from("<2Q", k, 64)
    k[sgd_off : sgd_off + sgd_len] = b"\xff" * sgd_len
    a.images[1].data = bytes(k)
    path = _saved(a, tmp_path)
    b = gltf_io.load(path)
    with pytest.raises(InputError, match=r"images\[1\].*IMAGE_DATA_INVALID.*Basis Universal"):
        decode_image(b, 1)
    assert main(["render", str(path), "--view", "full", "--out", str(tmp_path / "r")]) == 2
    assert "images[1]" in capsys.readouterr().err


def test_ktx2_output_is_valid(source, tmp_path):
    from pipeline.gltf.validator import ValidatorUnavailable, ensure_validator, validate

    try:
        ensure_validator()
    except ValidatorUnavailable as e:
        pytest.skip(f"Khronos glTF validator unavailable: {e}")
    rep = validate(_saved(ktx2_asset(source), tmp_path))
    assert rep["numErrors"] == 0, [m for m in rep["messages"] if m["severity"] == 0]


@pytest.mark.parametrize("codec", ["uastc", "etc1s"])
def test_alpha_is_read_from_the_descriptor_without_the_transcoder(codec):
    """Platform texture memory needs alpha; the transcoder fails on corrupt payloads, the descriptor does not."""
    from pipeline.gltf.images import has_alpha
    from tests.builders import ktx2

    rgba = np.full((16, 16, 4), 0.5, np.float32)
    opaque = ktx2(np.concatenate([rgba[..., :3], np.ones((16, 16, 1), np.float32)], axis=2), codec)
    assert not has_alpha(opaque) and has_alpha(ktx2(rgba, codec))
    broken = bytearray(opaque)
    broken[-64:] = bytes(64)  # payload gone, header and descriptor intact
    assert has_alpha(bytes(broken)) is False
