"""Generated tangents: glTF's handedness convention, orthogonality, degenerate UVs."""

from __future__ import annotations

import numpy as np
import pytest

from pipeline.mesh.tangents import vertex_tangents
from tests.builders import grid

QUAD = np.array([[-0.5, -0.5, 0], [0.5, -0.5, 0], [0.5, 0.5, 0], [-0.5, 0.5, 0]], float)
TRIS = np.array([[0, 1, 2], [0, 2, 3]])
UP = np.tile([0.0, 0.0, 1.0], (4, 1))


@pytest.mark.parametrize(
    "uv, want",
    [
        ([[0, 1], [1, 1], [1, 0], [0, 0]], (1, 0, 0, 1)),  # image upright: bitangent = cross(n, t) is up
        ([[1, 1], [0, 1], [0, 0], [1, 0]], (-1, 0, 0, -1)),  # mirrored in u
        ([[0, 0], [1, 0], [1, 1], [0, 1]], (1, 0, 0, -1)),  # upside down (mirrored in v)
        ([[1, 1], [1, 0], [0, 0], [0, 1]], (0, -1, 0, 1)),  # rotated a quarter turn: u runs down the quad
    ],
)
def test_quad_tangent_follows_u_and_handedness_follows_the_image_up(uv, want):
    t = vertex_tangents(QUAD, UP, np.array(uv, float), TRIS)
    assert t.dtype == np.float32 and t.shape == (4, 4)
    assert np.allclose(t, want, atol=1e-6)


def test_curved_grid_tangents_are_unit_and_orthogonal_to_bent_normals():
    pos, uv, tris = grid(8, 8, size=(1.0, 1.0))
    pos = pos.astype(float)
    pos[:, 2] = 0.3 * np.sin(3 * pos[:, 0])  # a wave across u
    nrm = np.stack([-0.9 * np.cos(3 * pos[:, 0]), np.zeros(len(pos)), np.ones(len(pos))], axis=1)
    nrm /= np.linalg.norm(nrm, axis=1, keepdims=True)
    t = vertex_tangents(pos, nrm, uv, tris.reshape(-1, 3))
    assert np.allclose(np.linalg.norm(t[:, :3], axis=1), 1, atol=1e-5)
    assert np.abs((t[:, :3] * nrm).sum(1)).max() < 1e-5
    assert (t[:, 0] > 0.3).all() and (t[:, 3] == 1).all(), "u runs along +x, the grid's image is upright"


def test_degenerate_uvs_still_give_a_valid_tangent():
    """All UVs equal (an unmapped part): a unit vector orthogonal to the normal, w = +1, for normals on any axis."""
    for n in ([0, 0, 1], [0, 1, 0], [1, 0, 0]):
        t = vertex_tangents(QUAD, np.tile(n, (4, 1)).astype(float), np.zeros((4, 2)), TRIS)
        assert np.allclose(np.linalg.norm(t[:, :3], axis=1), 1) and np.allclose(t[:, :3] @ n, 0) and (t[:, 3] == 1).all()
