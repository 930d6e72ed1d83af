"""Synthetic lashes and teeth built in code, and checks that the builders are sane.

Lashes are tapered tubes along arcs above and below two eyes (rooted on the lid,
sweeping out and forward with a curl), skinned to ``head`` with ``blink_L`` /
``blink_R`` morphs moving the upper lashes down.  Teeth are squashed spheres along
upper and lower parabolic arches, skinned to ``head`` and ``jaw``.
"""

from __future__ import annotations

import numpy as np

from tests.builders import lash_asset, teeth_geometry


def test_lash_builder_is_dense_and_skinned():
    a = lash_asset()
    prim = a.meshes[0].primitives[0]
    assert prim.triangle_count > 5000  # thousands of tube triangles, like the paper's 17k
    assert len(prim.targets) == 2
    assert np.allclose(prim.attributes["WEIGHTS_0"].sum(axis=1), 1.0)


def test_teeth_builder_has_two_arches():
    P, T, lower = teeth_geometry()
    assert lower.any() and (~lower).any()
    assert P[lower, 1].mean() < P[~lower, 1].mean()
