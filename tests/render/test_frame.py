"""Face landmarks on avatars without usable eye joints (issue 14 item 8).

The views and the eye/mouth region masks are placed from the eyes; Ready Player Me and
VRoid rigs either lack eye joints or put them at a pivot off the eyeball, so the frame
must find the eyes from the parts whose role is eyes.
"""

import numpy as np
import pytest

from pipeline.gltf import io
from pipeline.render.cameras import avatar_frame

EYE_JOINTS = {"lefteye", "righteye", "eye.l", "eye.r"}


def _truth(asset):
    f = avatar_frame(asset)
    assert f.source == "joints"
    return f


def _anonymise(asset, *, joints: bool):
    for m in asset.meshes:
        m.name = None
    for n in asset.nodes:
        if n.mesh is not None:
            n.name = None
        elif joints and n.name and n.name.lower() in EYE_JOINTS:
            n.name = f"unused_{n.name}"
    for m in asset.materials:
        m.name = None


@pytest.mark.parametrize("which", ["reference", "makehuman"])
def test_eyes_and_mouth_from_geometry_alone(which, reference_path, makehuman_path):
    path = reference_path if which == "reference" else makehuman_path
    truth = _truth(io.load(path))
    a = io.load(path)
    _anonymise(a, joints=True)
    f = avatar_frame(a)
    assert f.source == "submeshes"
    tol = 0.1 * truth.ipd
    assert np.linalg.norm(f.eye_l - truth.eye_l) < tol and np.linalg.norm(f.eye_r - truth.eye_r) < tol
    # the mouth is found from the teeth and tongue, not guessed from the eyes
    assert abs(f.mouth[1] - truth.mouth[1]) < 0.25 * truth.ipd


def test_eye_joints_off_the_eyes_are_not_trusted(reference_path):
    """VRoid-style eye joints at a pivot behind and below the eyeball: the eye parts win."""
    truth = _truth(io.load(reference_path))
    a = io.load(reference_path)
    before = a.world_matrices()
    moved = [i for i, n in enumerate(a.nodes) if n.name in ("leftEye", "rightEye")]
    for i in moved:
        a.nodes[i].translation = tuple(np.asarray(a.nodes[i].translation, float) + np.array([0.0, -0.03, -0.04]))
    after = a.world_matrices()
    for skin in a.skins:  # the eyeballs stay where they were: only the joints move
        for k, j in enumerate(skin.joints):
            if j in moved:
                skin.inverse_bind_matrices[k] = np.linalg.inv(after[j]) @ before[j] @ skin.inverse_bind_matrices[k]
    f = avatar_frame(a)
    assert f.source == "submeshes"
    assert np.linalg.norm(f.eye_mid - truth.eye_mid) < 0.1 * truth.ipd
