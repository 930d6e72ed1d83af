"""Silhouette masks of posed triangles from fixed orthographic views, and their comparison.

Why silhouettes: the paper's hair lesson (section 4) is that plain decimation removed
6,000 polygons but gave a jagged *profile*; shading hides interior loss, the outline does
not.  So the guard renders only coverage (pyrender's depth buffer, culling off, one
opaque colour), from views a viewer actually sees an avatar's outline from: both
profiles, front, back and top.

Cameras are orthographic (no perspective, so a pixel is the same length everywhere and
contour deviations are in comparable units), framed once on the union of all meshes
compared, so masks of "before" and "after" are pixel-aligned.  glTF avatars face +Z with
+Y up and their left hand on +X.
"""

from __future__ import annotations

import numpy as np

from pipeline.render.backend import offscreen, pyrender_module

VIEWS: dict[str, tuple[tuple[float, float, float], tuple[float, float, float]]] = {
    # name: (direction from the subject to the camera, camera up)
    "front": ((0.0, 0.0, 1.0), (0.0, 1.0, 0.0)),
    "back": ((0.0, 0.0, -1.0), (0.0, 1.0, 0.0)),
    "profile_left": ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0)),
    "profile_right": ((-1.0, 0.0, 0.0), (0.0, 1.0, 0.0)),
    "top": ((0.0, 1.0, 0.0), (0.0, 0.0, -1.0)),
}
DEFAULT_VIEWS = tuple(VIEWS)


def _camera_pose(direction, up, centre, distance) -> np.ndarray:
    z = np.asarray(direction, dtype=np.float64)
    z = z / np.linalg.norm(z)
    x = np.cross(np.asarray(up, dtype=np.float64), z)
    x = x / np.linalg.norm(x)
    y = np.cross(z, x)
    pose = np.eye(4)
    pose[:3, 0], pose[:3, 1], pose[:3, 2] = x, y, z
    pose[:3, 3] = np.asarray(centre) + z * distance
    return pose


def render_silhouettes(
    meshes: list[tuple[np.ndarray, np.ndarray]],
    views=DEFAULT_VIEWS,
    resolution: int = 512,
    margin: float = 0.05,
) -> dict[str, np.ndarray]:
    """Boolean coverage masks ``{view: (len(meshes), res, res)}`` of world-space triangle sets.

    Parameters
    ----------
    meshes : list of (positions (n, 3), triangles (t, 3))
        Posed, world-space geometry; every set is rendered with the same cameras.
    views : iterable of str
        Names from :data:`VIEWS`.
    resolution : int
        Square image side in pixels: the reference resolution contour deviations are
        measured at.
    margin : float
        Fraction of the framed extent left empty on each side.
    """
    pyrender = pyrender_module()
    unknown = [v for v in views if v not in VIEWS]
    if unknown:
        raise ValueError(f"silhouette: unknown view(s) {unknown}; known: {sorted(VIEWS)}")
    allpts = np.concatenate([np.asarray(p, dtype=np.float64)[np.unique(np.asarray(t, dtype=np.int64))] for p, t in meshes if len(t)] or [np.zeros((1, 3))])
    lo, hi = allpts.min(axis=0), allpts.max(axis=0)
    centre = 0.5 * (lo + hi)
    diag = float(np.linalg.norm(hi - lo)) or 1.0
    mat = pyrender.MetallicRoughnessMaterial(baseColorFactor=(1.0, 1.0, 1.0, 1.0), doubleSided=True, alphaMode="OPAQUE")
    # pyrender's depth-only pass always culls back faces (it ignores doubleSided), so
    # each triangle is drawn in both windings: a silhouette covers every face, whichever
    # way it points (open hair cards otherwise flicker in and out as collapses tilt them).
    pm = [
        None if len(t) == 0 else pyrender.Mesh([pyrender.Primitive(positions=np.asarray(p, dtype=np.float32), indices=_both_windings(t), material=mat)])
        for p, t in meshes
    ]
    r = offscreen(resolution, resolution)
    out = {}
    for v in views:
        d, up = VIEWS[v]
        pose = _camera_pose(d, up, centre, 2.0 * diag)
        # half-extent of the union's bounding box corners seen from this camera
        corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
        rel = corners - centre
        half = max(float(np.abs(rel @ pose[:3, 0]).max()), float(np.abs(rel @ pose[:3, 1]).max()), 1e-6) * (1.0 + 2 * margin)
        cam = pyrender.OrthographicCamera(xmag=half, ymag=half, znear=0.01 * diag, zfar=4.0 * diag)
        masks = np.zeros((len(meshes), resolution, resolution), dtype=bool)
        for k, m in enumerate(pm):
            if m is None:
                continue
            scene = pyrender.Scene(bg_color=(0, 0, 0, 0))
            scene.add(m)
            scene.add(cam, pose=pose)
            depth = r.render(scene, flags=pyrender.RenderFlags.DEPTH_ONLY)
            masks[k] = np.asarray(depth) > 0
        out[v] = masks
    return out


def _both_windings(t) -> np.ndarray:
    t = np.asarray(t, dtype=np.uint32).reshape(-1, 3)
    return np.ascontiguousarray(np.concatenate([t, t[:, ::-1]]))


def boundary(mask: np.ndarray) -> np.ndarray:
    """Outline pixels: inside the mask with a 4-neighbour outside it."""
    from scipy import ndimage  # lazy: scipy.ndimage adds ~0.3 s to loading the ops (every recipe load)

    return mask & ~ndimage.binary_erosion(mask, border_value=0)


def compare_masks(a: np.ndarray, b: np.ndarray) -> dict:
    """IoU and largest contour deviation (pixels) between two silhouettes.

    The deviation is the symmetric Hausdorff distance between the outlines, via
    Euclidean distance transforms: the farthest any outline pixel of one mask is from the
    other's outline.  A jagged profile or a lost strand moves the outline by several
    pixels even when the IoU barely changes, which is why both are judged.
    """
    a = np.asarray(a, dtype=bool)
    b = np.asarray(b, dtype=bool)
    union = np.logical_or(a, b).sum()
    iou = 1.0 if union == 0 else float(np.logical_and(a, b).sum() / union)
    ba, bb = boundary(a), boundary(b)
    if not ba.any() and not bb.any():
        dev = 0.0
    elif not ba.any() or not bb.any():
        dev = float(np.hypot(*a.shape))
    else:
        from scipy import ndimage  # lazy, as above

        da = ndimage.distance_transform_edt(~ba)
        db = ndimage.distance_transform_edt(~bb)
        dev = float(max(db[ba].max(), da[bb].max()))
    return {"iou": iou, "contour_px": dev, "pixels_before": int(a.sum()), "pixels_after": int(b.sum())}


def pair_image(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``(h, 3w, 3)`` uint8 picture: before | after | overlay (red lost, cyan gained, grey kept)."""
    a = np.asarray(a, dtype=bool)
    b = np.asarray(b, dtype=bool)
    h, w = a.shape
    img = np.zeros((h, 3 * w + 8, 3), dtype=np.uint8)
    img[:, w : w + 4] = 80
    img[:, 2 * w + 4 : 2 * w + 8] = 80
    img[:, :w][a] = 230
    img[:, w + 4 : 2 * w + 4][b] = 230
    ov = np.zeros((h, w, 3), dtype=np.uint8)
    ov[a & b] = (150, 150, 150)
    ov[a & ~b] = (255, 40, 40)
    ov[~a & b] = (40, 220, 255)
    img[:, 2 * w + 8 :] = ov
    return img
