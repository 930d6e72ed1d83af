"""EXT_texture_webp: the WebP image is the texture (stats, renders, pruning, output extension lists)."""

from __future__ import annotations

import numpy as np

from pipeline.gltf import io as gltf_io
from pipeline.gltf.extensions import texture_image
from pipeline.gltf.stats import measure
from pipeline.mesh.prune import prune
from tests.builders import glb_parts, pattern, quantised, webp_asset


def test_webp_texture_loads_counts_and_renders(tmp_path):
    from pipeline.render import render_asset

    tex = quantised(pattern(16, 8, 2))
    path = tmp_path / "w.glb"
    gltf_io.save(webp_asset(tex), path)
    a = gltf_io.load(path)
    assert a.images[0].mime_type == "image/webp" and texture_image(a.textures[0]) == 0
    assert measure(a)["totals"]["texture_bytes"] > 16 * 8 * 4  # counted from the WebP header (was 0)
    plain = gltf_io.load(path)
    plain.materials[0].base_color_texture = None
    assert np.abs(render_asset(a, "full", size=64).astype(int) - render_asset(plain, "full", size=64).astype(int)).max() > 40


def test_prune_keeps_and_remaps_the_webp_image():
    tex = quantised(pattern(8, 8, 4))
    a = webp_asset(tex, unused_first=True)
    keep = a.images[1].data
    removed = prune(a)
    assert removed["images"] == 1 and a.images[0].data == keep
    assert a.textures[0].extensions["EXT_texture_webp"]["source"] == 0


def test_output_declares_only_the_extensions_it_holds():
    a = webp_asset(quantised(pattern(8, 8, 5)))
    doc, _ = glb_parts(gltf_io.to_glb_bytes(a))
    assert doc["extensionsRequired"] == ["EXT_texture_webp"]
    a.materials[0].base_color_texture = None
    prune(a)
    doc, _ = glb_parts(gltf_io.to_glb_bytes(a))
    assert "extensionsUsed" not in doc and "extensionsRequired" not in doc


def test_a_webp_image_keeps_its_extension_declared_without_a_texture_using_it():
    """The output must not hold an image/webp image with EXT_texture_webp undeclared (IMAGE_NON_ENABLED_MIME_TYPE)."""
    a = webp_asset(quantised(pattern(8, 8, 6)))
    a.textures[0].extensions = {}
    doc, _ = glb_parts(gltf_io.to_glb_bytes(a))
    assert "EXT_texture_webp" in doc["extensionsUsed"]


def test_a_webp_image_without_its_extension_declared_is_refused(tmp_path):
    """IMAGE_NON_ENABLED_MIME_TYPE, as the Khronos validator: a viewer without EXT_texture_webp cannot show it."""
    import pytest

    from pipeline.errors import InputError
    from tests.builders import glb_bytes

    doc, blob = glb_parts(gltf_io.to_glb_bytes(webp_asset(quantised(pattern(8, 8, 7)))))
    del doc["extensionsUsed"], doc["extensionsRequired"]
    doc["textures"] = [{"sampler": 0}] if "samplers" in doc else [{}]
    path = tmp_path / "undeclared.glb"
    path.write_bytes(glb_bytes(doc, blob))
    with pytest.raises(InputError, match=r"images\[0\].*IMAGE_NON_ENABLED_MIME_TYPE: image/webp images need EXT_texture_webp"):
        gltf_io.load(path)
