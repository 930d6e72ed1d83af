"""Avatars as gltfpack delivers them (meshopt + quantization + filters) load, render and save right.

gltfpack (npm) is installed by ``.ci/run`` into the tool cache; without it these tests skip.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

from pipeline.gltf import io as gltf_io
from pipeline.gltf.stats import measure
from tests.builders import glb_parts, skinned_strip

CACHE = Path(os.environ.get("AVATAR_PIPELINE_CACHE", Path.home() / ".cache" / "avatar-pipeline"))


@pytest.fixture(scope="module")
def gltfpack():
    exe = shutil.which("gltfpack") or CACHE / "gltfpack" / "node_modules" / ".bin" / "gltfpack"
    if not Path(exe).is_file():
        pytest.skip("gltfpack not installed (.ci/run installs it from npm)")
    return str(exe)


def _pack(gltfpack, src: Path, out: Path, *flags) -> Path:
    r = subprocess.run([gltfpack, "-i", str(src), "-o", str(out), *flags], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    return out


def _world_points(asset) -> np.ndarray:
    w = asset.world_matrices()
    return np.concatenate([asset.primitive(sm).positions @ w[sm.node][:3, :3].T + w[sm.node][:3, 3] for sm in asset.submeshes()])


def test_packed_strip_decodes_to_the_same_mesh(gltfpack, tmp_path):
    src = tmp_path / "strip.glb"
    gltf_io.save(skinned_strip(), src)
    packed = _pack(gltfpack, src, tmp_path / "packed.glb", "-cc")
    doc, _ = glb_parts(packed.read_bytes())
    assert {"EXT_meshopt_compression", "KHR_mesh_quantization"} <= set(doc["extensionsRequired"])
    a, b = gltf_io.load(src), gltf_io.load(packed)
    assert measure(b)["totals"]["triangles"] == measure(a)["totals"]["triangles"]
    np.testing.assert_allclose(np.sort(_world_points(b), axis=0), np.sort(_world_points(a), axis=0), atol=2e-4)
    out, _ = glb_parts(gltf_io.to_glb_bytes(b))
    assert not {"EXT_meshopt_compression", "KHR_mesh_quantization"} & set(json.dumps(out).split('"'))


def test_packed_makehuman_renders_like_the_source_and_saves_valid(gltfpack, makehuman_path, tmp_path):
    """Quantized UVs come with KHR_texture_transform: the renderer must apply it (the irises went blank)."""
    from pipeline.gltf.validator import ValidatorUnavailable, validate
    from pipeline.render import avatar_frame, render_views
    from pipeline.render.imgdiff import as_float_rgb, flip_map

    a = gltf_io.load(makehuman_path)
    b = gltf_io.load(_pack(gltfpack, makehuman_path, tmp_path / "mh.glb", "-cc"))
    ta, tb = measure(a)["totals"], measure(b)["totals"]
    assert [tb[k] for k in ("triangles", "draw_calls", "materials", "bones")] == [ta[k] for k in ("triangles", "draw_calls", "materials", "bones")]
    frame = avatar_frame(a, a.world_matrices())
    ra, rb = render_views(a, ("face",), size=256, frame=frame), render_views(b, ("face",), size=256, frame=frame)
    assert float(flip_map(as_float_rgb(ra["face"]), as_float_rgb(rb["face"])).mean()) < 0.008  # measured 0.0063; 0.0095 with the transform ignored
    out = tmp_path / "out.glb"
    gltf_io.save(b, out)
    try:
        assert validate(out)["numErrors"] == 0
    except ValidatorUnavailable:
        pass
