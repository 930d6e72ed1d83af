"""Named validation views placed from the avatar itself.

A sign-language avatar is judged on its face (eyes, brows, mouth: the non-manual
signals), its signing space (head to waist, arms' reach) and its silhouette (hair
profile), so the views are placed from landmarks rather than fixed coordinates, which
makes the same recipe work on avatars of any size.  Landmarks come, in order of trust,
from the eye and head joints (VRM ``leftEye``/``rightEye``/``head``, MakeHuman
``eye.L``/``eye.R``/``head``) where they sit on the eyes, then from the parts whose role is
eyes, teeth or tongue (:mod:`pipeline.gltf.roles`), then from the bounding box.  glTF is y-up and an avatar faces +Z (the
side its eyes are on is used, so a -Z avatar also works); its left is +X.

Cameras are computed once from the *source* avatar and reused for the output, so that a
before/after diff sees only what the recipe changed, never a re-framing.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

import numpy as np

from pipeline.gltf.asset import Asset
from pipeline.gltf.roles import LEFT_EYE_JOINT, RIGHT_EYE_JOINT, roles
from pipeline.render.scene import posed_vertices

VIEWS = ("face", "upper_body", "profile_left", "profile_right", "back", "three_quarter", "full")

# Default image sizes, defined only here.  Two on purpose: an ad-hoc render is looked at
# by a person, a validation render is diffed many times per recipe run.
RENDER_SIZE = 512
"""Image edge in pixels of an ad-hoc render (:func:`pipeline.render.render_asset`,
:func:`~pipeline.render.render_views`, the ``render`` command): at 512 px a face
close-up shows single eyelashes and the lip line."""
VALIDATION_SIZE = 256
"""Image edge in pixels of a recipe's ``[validation]`` renders and of rig timings
(:func:`pipeline.render.time_rig`).  Smaller than :data:`RENDER_SIZE` because validation
renders every view and pose twice (input and output) at ``SUPERSAMPLE**2`` the pixels, and
because the recipes' thresholds were set on 256 px images (how many pixels fail depends on
the resolution): changing it changes every recipe's validation results."""
SUPERSAMPLE = 2
"""Supersampling of the ``render`` command and of ``[validation]``: render at ``size x 2``
and box-filter down, so edges are anti-aliased and a diff does not score jaggies."""

_HEAD = re.compile(r"^(j_bip_c_head|head)$", re.I)


@dataclass
class AvatarFrame:
    """Landmarks of a posed avatar that views, lights and region masks are placed from."""

    bounds_min: np.ndarray
    bounds_max: np.ndarray
    eye_l: np.ndarray
    eye_r: np.ndarray
    mouth: np.ndarray
    forward: np.ndarray  # unit, horizontal: where the face points (+Z for glTF avatars)
    up: np.ndarray
    source: str  # "joints", "submeshes" or "bounds": how the eyes were found

    @property
    def height(self) -> float:
        return float(self.bounds_max[1] - self.bounds_min[1])

    @property
    def left(self) -> np.ndarray:
        """The avatar's own left (+X for a +Z-facing avatar)."""
        v = np.cross(self.up, self.forward)
        return v / np.linalg.norm(v)

    @property
    def eye_mid(self) -> np.ndarray:
        return (self.eye_l + self.eye_r) / 2

    @property
    def ipd(self) -> float:
        """Inter-pupillary distance, the face's natural unit (about 6 cm on an adult)."""
        return float(max(np.linalg.norm(self.eye_l - self.eye_r), 0.02 * self.height, 1e-4))


@dataclass
class CameraSpec:
    """A perspective camera: ``pose`` is camera-to-world (camera looks down its -Z)."""

    name: str
    pose: np.ndarray
    yfov: float
    znear: float
    zfar: float
    target: np.ndarray
    distance: float

    def project(self, points: np.ndarray, size: int) -> tuple[np.ndarray, np.ndarray]:
        """Pixel ``(x, y)`` (origin top-left) and view depth of world points in a square image."""
        view = np.linalg.inv(self.pose)
        p = np.asarray(points, dtype=np.float64).reshape(-1, 3) @ view[:3, :3].T + view[:3, 3]
        depth = -p[:, 2]
        f = 1.0 / np.tan(self.yfov / 2)
        d = np.where(np.abs(depth) > 1e-9, depth, 1e-9)
        x = (p[:, 0] * f / d + 1) * 0.5 * size
        y = (1 - p[:, 1] * f / d) * 0.5 * size
        return np.stack([x, y], axis=1), depth

    def pixels_per_metre(self, size: int, depth: float | None = None) -> float:
        d = self.distance if depth is None else depth
        return size / (2 * d * np.tan(self.yfov / 2))


def look_at(eye: np.ndarray, target: np.ndarray, up: np.ndarray) -> np.ndarray:
    """Camera-to-world matrix for a camera at ``eye`` looking at ``target``."""
    z = eye - target
    z = z / np.linalg.norm(z)
    x = np.cross(up, z)
    if np.linalg.norm(x) < 1e-9:  # looking straight up/down
        x = np.cross(np.array([0.0, 0.0, 1.0]), z)
    x = x / np.linalg.norm(x)
    y = np.cross(z, x)
    m = np.eye(4)
    m[:3, 0], m[:3, 1], m[:3, 2], m[:3, 3] = x, y, z, eye
    return m


def _named_nodes(asset: Asset, pattern: re.Pattern) -> list[int]:
    return [i for i, n in enumerate(asset.nodes) if n.name and pattern.match(n.name)]


def _posed_parts(asset: Asset, world: np.ndarray, morphs) -> dict[tuple[int, int, int], np.ndarray]:
    """Posed vertices of every drawn sub-mesh with triangles, by :attr:`SubMesh.key`."""
    out = {}
    for sm in asset.submeshes():
        if len(asset.primitive(sm).triangles()) == 0:
            continue
        out[sm.key] = posed_vertices(asset, sm, world, morphs)[0]
    return out


def _role_points(parts: dict, found: dict, wanted: tuple[str, ...]) -> np.ndarray | None:
    pts = [p for k, p in parts.items() if k in found and found[k].role in wanted]
    return np.concatenate(pts) if pts else None


def _eyes_from_geometry(eye_pts: np.ndarray | None) -> tuple[np.ndarray, np.ndarray] | None:
    """Centres of the left and right halves of the eye parts (+X is the avatar's left)."""
    if eye_pts is None:
        return None
    cx = float(eye_pts[:, 0].min() + eye_pts[:, 0].max()) / 2  # not the median: eyes differ in vertex count
    lp, rp = eye_pts[eye_pts[:, 0] >= cx], eye_pts[eye_pts[:, 0] < cx]
    if not len(lp) or not len(rp):
        return None
    return (lp.min(0) + lp.max(0)) / 2, (rp.min(0) + rp.max(0)) / 2


def _joints_on_eyes(el: np.ndarray, er: np.ndarray, geo: tuple[np.ndarray, np.ndarray] | None) -> bool:
    """Whether eye joints sit on the eyes: some rigs (VRoid's ``J_Adj_*_FaceEye``) put them
    at a pivot away from the eyeball, and a face view framed on them misses the eyes."""
    if geo is None:
        return True
    ipd = max(float(np.linalg.norm(geo[0] - geo[1])), 1e-6)
    return max(float(np.linalg.norm(el - geo[0])), float(np.linalg.norm(er - geo[1]))) < 0.35 * ipd


def _find_eyes(asset: Asset, world: np.ndarray, eye_pts: np.ndarray | None):
    """``(left, right, source)``: eye joints when they sit on the eyes, else the eye parts, else None."""
    geo = _eyes_from_geometry(eye_pts)
    li, ri = _named_nodes(asset, LEFT_EYE_JOINT), _named_nodes(asset, RIGHT_EYE_JOINT)
    if li and ri:
        el, er = world[li[0]][:3, 3].copy(), world[ri[0]][:3, 3].copy()
        if _joints_on_eyes(el, er, geo):
            return el, er, "joints"
    if geo is not None:
        return geo[0], geo[1], "submeshes"
    return None, None, "bounds"


def avatar_frame(asset: Asset, world: np.ndarray | None = None, morphs: dict[str, float] | None = None) -> AvatarFrame:
    """Find the landmarks of ``asset`` posed by ``world`` (rest pose when ``None``).

    The eyes and the mouth are the parts whose role (:mod:`pipeline.gltf.roles`) says so,
    so primitives inside one mesh (VRoid's ``Face``) and unnamed parts count too.
    """
    if world is None:
        world = asset.world_matrices()
    up = np.array([0.0, 1.0, 0.0])
    parts = _posed_parts(asset, world, morphs)
    if not parts:
        z = np.zeros(3)
        return AvatarFrame(z - 0.5, z + 0.5, np.array([0.03, 0, 0.1]), np.array([-0.03, 0, 0.1]), np.array([0, -0.07, 0.1]), np.array([0.0, 0, 1]), up, "bounds")
    pts = np.concatenate(list(parts.values()))
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    h = float(hi[1] - lo[1]) or 1.0
    centre = (lo + hi) / 2
    found = roles(asset)
    el, er, src = _find_eyes(asset, world, _role_points(parts, found, ("eyes",)))
    heads = _named_nodes(asset, _HEAD)
    head = world[heads[0]][:3, 3] if heads else None

    if el is None:
        # proportions of an adult figure: eyes ~ 1/16 of the height below the crown
        y = hi[1] - h / 16 if head is None else max(head[1] + 0.02 * h, hi[1] - h / 10)
        z = hi[2] - 0.04 * h
        x = centre[0]
        el, er = np.array([x + 0.018 * h, y, z]), np.array([x - 0.018 * h, y, z])

    # facing: eyes in front of the head joint (or of the body's centre)
    # (estimated eyes say nothing: then the glTF convention, +Z, holds)
    ref = head if head is not None else centre
    dz = float((el[2] + er[2]) / 2 - ref[2]) if src != "bounds" else 1.0
    forward = np.array([0.0, 0.0, 1.0 if dz >= 0 else -1.0])
    mouth = _mouth(_role_points(parts, found, ("teeth", "tongue")), el, er, forward, up, h)
    return AvatarFrame(lo, hi, el, er, mouth, forward, up, src)


def _mouth(mp: np.ndarray | None, el: np.ndarray, er: np.ndarray, forward: np.ndarray, up: np.ndarray, h: float) -> np.ndarray:
    """The lips: in front of the teeth and tongue, else a face's proportion below the eyes."""
    ipd = max(float(np.linalg.norm(el - er)), 0.02 * h)
    if mp is not None:
        m = (mp.min(0) + mp.max(0)) / 2
        m[2] = mp[:, 2].max() if forward[2] > 0 else mp[:, 2].min()  # front of the teeth/tongue: the lips sit there
        if abs(m[1] - (el[1] + er[1]) / 2) < 3 * ipd:
            return m
    return (el + er) / 2 - up * 1.15 * ipd + forward * 0.1 * ipd


_YFOV = np.deg2rad(25.0)


def view_camera(frame: AvatarFrame, view: str) -> CameraSpec:
    """The named camera for an avatar frame (square image; see :data:`VIEWS`)."""
    f, left, up, h = frame.forward, frame.left, frame.up, frame.height
    top = frame.bounds_max[1]
    xc = float((frame.bounds_min[0] + frame.bounds_max[0]) / 2)
    zc = float((frame.bounds_min[2] + frame.bounds_max[2]) / 2)
    head_c = np.array([frame.eye_mid[0], frame.eye_mid[1], zc])
    if view == "face":
        target = (frame.eye_mid + frame.mouth) / 2
        half, direction = 1.9 * frame.ipd, f
    elif view in ("upper_body", "three_quarter"):
        bottom = top - 0.56 * h
        target = np.array([xc, (top + bottom) / 2, zc])
        half = (top - bottom) / 2 * 1.02
        direction = f if view == "upper_body" else (f + left) / np.linalg.norm(f + left)
    elif view in ("profile_left", "profile_right", "back"):
        bottom = top - 0.27 * h
        target = np.array([head_c[0], (top + bottom) / 2, head_c[2]])
        half = (top - bottom) / 2 * 1.05
        direction = {"profile_left": left, "profile_right": -left, "back": -f}[view]
    elif view == "full":
        target = (frame.bounds_min + frame.bounds_max) / 2
        half = 0.53 * h
        direction = f
    else:
        raise KeyError(view)
    dist = half / np.tan(_YFOV / 2)
    depth_extent = float(np.linalg.norm(frame.bounds_max - frame.bounds_min))
    eye = target + direction * dist
    pose = look_at(eye, target, up)
    znear = max(dist - depth_extent, dist * 0.02, 1e-3)
    return CameraSpec(view, pose, float(_YFOV), float(znear), float(dist + depth_extent), np.asarray(target, float), float(dist))


def region_visible(frame: AvatarFrame, cam: CameraSpec) -> bool:
    """Whether the face (eyes, mouth) faces the camera at all (not from behind)."""
    to_cam = cam.pose[:3, 3] - frame.eye_mid
    return float(np.dot(to_cam / np.linalg.norm(to_cam), frame.forward)) > -0.05
