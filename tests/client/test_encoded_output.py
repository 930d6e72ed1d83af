"""The main job's output as KTX2 + meshopt in the real client (issue 15 item 3's done-when).

three.js r187's GLTFLoader with KTX2Loader and MeshoptDecoder must load it with no error or
warning, draw what the float/PNG output draws (same triangles and calls, same textures'
sizes) and show the same picture: a wrong dequantization (a grid not folded into the
skin, a flipped texture) would move or recolour the avatar.  Skips as tests/client does.
"""

from __future__ import annotations

import numpy as np
import pytest
from PIL import Image

from pipeline.client.browser import Browser, ClientUnavailable
from pipeline.gltf import io as gltf_io
from pipeline.gltf.writer import MeshEncoding
from pipeline.ops import encode_textures
from pipeline.ops.base import OpContext

OUTPUT = "reference_realtime.glb"


@pytest.fixture(scope="module")
def browser():
    try:
        b = Browser()
    except ClientUnavailable as e:
        pytest.skip(f"real client unavailable: {e}")
    yield b
    b.close()


@pytest.fixture(scope="module")
def drawn(browser, main_job, tmp_path_factory):
    """``{"plain" | "packed": (load info, screenshot pixels)}``: the output as written and as KTX2 + meshopt."""
    _, _, out_dir = main_job
    work = tmp_path_factory.mktemp("encoded")
    asset = gltf_io.load(out_dir / OUTPUT)
    encode_textures.run(asset, asset.submeshes(), encode_textures.Options(op="encode_textures"), OpContext())
    gltf_io.save(asset, work / "packed.glb", encoding=MeshEncoding("meshopt"))
    browser.open_harness(384, 384)
    out = {}
    for name, path in (("plain", out_dir / OUTPUT), ("packed", work / "packed.glb")):
        info = browser.call("load", name=name, url=browser.serve(path))
        browser.call("render", name=name)
        out[name] = (info, np.asarray(Image.open(browser.screenshot(work / f"{name}.png")).convert("RGB")).astype(int))
    return out


@pytest.mark.client
def test_ktx2_meshopt_output_loads_without_errors_or_warnings(drawn, browser):
    info, _ = drawn["packed"]
    assert info["triangles"] > 0
    assert browser.problems() == []


@pytest.mark.client
def test_ktx2_meshopt_output_draws_what_the_plain_output_draws(drawn):
    (plain, a), (packed, b) = drawn["plain"], drawn["packed"]
    assert (packed["triangles"], packed["calls"], packed["bones"], packed["max_morph_targets"]) == (plain["triangles"], plain["calls"], plain["bones"], plain["max_morph_targets"])
    assert sorted((t["width"], t["height"]) for t in packed["textures"]) == sorted((t["width"], t["height"]) for t in plain["textures"])
    diff = np.abs(a - b).sum(axis=2)
    assert diff.mean() < 3.0 and (diff > 60).mean() < 0.01, (diff.mean(), (diff > 60).mean())
