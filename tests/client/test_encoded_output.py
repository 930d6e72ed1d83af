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

from pipeline.gltf import io as gltf_io
from pipeline.gltf.writer import MeshEncoding
from pipeline.ops import encode_textures
from pipeline.ops.base import OpContext

OUTPUT = "reference_realtime.glb"



@pytest.fixture(scope="module")
def drawn(browser, main_job, tmp_path_factory):
    """``{name: (load info, screenshot pixels)}``: the output as written ("plain") and as KTX2 +
    meshopt, with the op's defaults (ETC1S colour, "packed") and as recipes/realtime_ktx2.toml
    encodes it (UASTC quality 100, "uastc")."""
    _, _, out_dir = main_job
    work = tmp_path_factory.mktemp("encoded")
    paths = {"plain": out_dir / OUTPUT}
    for name, kw in (("packed", {}), ("uastc", {"color_codec": "uastc", "quality": 100})):
        asset = gltf_io.load(out_dir / OUTPUT)
        encode_textures.run(asset, asset.submeshes(), encode_textures.Options(op="encode_textures", **kw), OpContext())
        paths[name] = work / f"{name}.glb"
        gltf_io.save(asset, paths[name], encoding=MeshEncoding("meshopt"))
    browser.open_harness(384, 384)
    out = {}
    for name, path in paths.items():
        info = browser.call("load", name=name, url=browser.serve(path))
        browser.call("render", name=name)
        out[name] = (info, np.asarray(Image.open(browser.screenshot(work / f"{name}.png")).convert("RGB")).astype(int))
    return out


@pytest.mark.client
def test_ktx2_meshopt_output_loads_without_errors_or_warnings(drawn, browser):
    assert drawn["packed"][0]["triangles"] > 0 and drawn["uastc"][0]["triangles"] > 0
    assert browser.problems() == []


@pytest.mark.client
@pytest.mark.parametrize("name", ["packed", "uastc"])
def test_ktx2_meshopt_output_draws_what_the_plain_output_draws(drawn, name):
    (plain, a), (packed, b) = drawn["plain"], drawn[name]
    assert (packed["triangles"], packed["calls"], packed["bones"], packed["max_morph_targets"]) == (plain["triangles"], plain["calls"], plain["bones"], plain["max_morph_targets"])
    assert sorted((t["width"], t["height"]) for t in packed["textures"]) == sorted((t["width"], t["height"]) for t in plain["textures"])
    diff = np.abs(a - b).sum(axis=2)
    assert diff.mean() < 3.0 and (diff > 60).mean() < 0.01, (diff.mean(), (diff > 60).mean())
