"""weld: identical vertices merge, differing attributes stay apart."""

import numpy as np

from pipeline.ops import weld
from tests.builders import skinned_strip


def test_weld_merges_only_identical_vertices():
    a = skinned_strip()
    prim = a.meshes[0].primitives[0]
    n0, t0 = prim.vertex_count, prim.triangle_count
    tri = prim.triangles()
    # split every triangle into its own vertices (as per-face exporters do)
    flat = tri.reshape(-1)
    prim.attributes = {k: v[flat] for k, v in prim.attributes.items()}
    prim.targets = [{k: v[flat] for k, v in t.items()} for t in prim.targets]
    prim.indices = np.arange(len(flat), dtype=np.uint32)
    # make one copy of one vertex differ in UV: it must stay separate
    prim.attributes["TEXCOORD_0"][0] += 0.25
    before, after = weld.weld_primitive(prim, 1e-6, 1e-4)
    assert before == 3 * t0
    assert after == n0 + 1
    assert prim.triangle_count == t0
