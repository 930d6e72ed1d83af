"""Headless renders of an avatar from named views under named lighting rigs.

This package is the only place that imports pyrender (through
:func:`pipeline.render.backend.pyrender_module`, which sets ``PYOPENGL_PLATFORM=egl``
when it is unset).  Public API:

* :func:`render_asset` one view as an ``(H, W, 3)`` uint8 array;
* :func:`render_views` several views of one pose, building the scene once;
* :func:`time_rig` median milliseconds per frame of a rig;
* :mod:`pipeline.render.imgdiff` for comparing images.
"""

from __future__ import annotations

import time

import numpy as np

from pipeline.render.backend import downsample, offscreen, pyrender_module
from pipeline.render.cameras import RENDER_SIZE, SUPERSAMPLE, VALIDATION_SIZE, VIEWS, AvatarFrame, CameraSpec, avatar_frame, view_camera
from pipeline.render.rigs import DEFAULT_RIG, RIG_NAMES, RIGS, make_lights
from pipeline.render.scene import build_scene

__all__ = [
    "VIEWS", "RIGS", "RIG_NAMES", "DEFAULT_RIG", "RENDER_SIZE", "VALIDATION_SIZE", "SUPERSAMPLE", "TIMING_FRAMES",
    "render_asset", "render_views", "time_rig", "AvatarFrame", "CameraSpec", "avatar_frame", "view_camera",
]

TIMING_FRAMES = 5
"""Frames :func:`time_rig` times per rig by default (and ``[validation]`` ``timing_frames``)."""


def _pose(asset, world, local):
    if world is None:
        world = asset.world_matrices(local) if local else asset.world_matrices()
    return np.asarray(world, dtype=np.float64)


def _check(view_names, rig, size, supersample):
    for v in view_names:
        if v not in VIEWS:
            raise ValueError(f"render: unknown view {v!r} (known: {', '.join(VIEWS)})")
    if rig not in RIGS:
        raise ValueError(f"render: unknown rig {rig!r} (known: {', '.join(RIGS)})")
    if not (8 <= int(size) <= 8192):
        raise ValueError(f"render: size {size} out of range 8..8192 px")
    if not (1 <= int(supersample) <= 8):
        raise ValueError(f"render: supersample {supersample} out of range 1..8")


def shadow_box(frame: AvatarFrame, cam: CameraSpec) -> tuple[np.ndarray, float]:
    """Centre and half-size of the key light's shadow volume for a view.

    Fitted to the view and the avatar (never to the scene's bounds), so that removing
    a part the view cannot see leaves every shadow texel where it was; tight enough that
    a face close-up gets millimetre shadow texels, loose enough that hair above the
    frame still shadows the forehead.
    """
    half = cam.distance * np.tan(cam.yfov / 2)
    diag = float(np.linalg.norm(frame.bounds_max - frame.bounds_min))
    return np.asarray(cam.target, float), float(min(diag, max(4.0 * half, 0.3 * frame.height)))


class _Stage:
    """A posed scene plus camera/light nodes that views move around."""

    def __init__(self, asset, world, morphs, frame: AvatarFrame):
        self.frame = frame
        self.scene, _ = build_scene(asset, world, morphs)
        self.cam_node = None
        self.light_nodes = []

    def set_view(self, cam: CameraSpec, rig: str):
        pyrender = pyrender_module()
        if self.cam_node is not None:
            self.scene.remove_node(self.cam_node)
        for n in self.light_nodes:
            self.scene.remove_node(n)
        camera = pyrender.PerspectiveCamera(yfov=cam.yfov, znear=cam.znear, zfar=cam.zfar, aspectRatio=1.0)
        self.cam_node = self.scene.add(camera, pose=cam.pose)
        self.light_nodes = [self.scene.add(light, pose=pose, name=spec.name) for spec, light, pose in make_lights(rig, cam)]
        self.scene.avatar_shadow_box = shadow_box(self.frame, cam)
        return any(spec.shadows for spec in RIGS[rig])

    def draw(self, px: int, shadows: bool) -> np.ndarray:
        pyrender = pyrender_module()
        flags = pyrender.RenderFlags.SHADOWS_DIRECTIONAL if shadows else pyrender.RenderFlags.NONE
        color, _ = offscreen(px, px).render(self.scene, flags=flags)
        return np.ascontiguousarray(color[..., :3])


def render_views(
    asset,
    views=("face",),
    rig: str = DEFAULT_RIG,
    size: int = RENDER_SIZE,
    supersample: int = 1,
    world=None,
    morphs=None,
    local=None,
    frame: AvatarFrame | None = None,
) -> dict[str, np.ndarray]:
    """Render several views of one pose; the scene is built (skinned, uploaded) once.

    ``frame`` fixes the cameras and lights: pass the *source* avatar's frame when
    rendering an output so that both are seen through identical cameras.
    """
    views = [views] if isinstance(views, str) else list(views)
    _check(views, rig, size, supersample)
    world = _pose(asset, world, local)
    if frame is None:
        frame = avatar_frame(asset, world, morphs)
    stage = _Stage(asset, world, morphs, frame)
    out = {}
    for v in views:
        shadows = stage.set_view(view_camera(frame, v), rig)
        out[v] = downsample(stage.draw(int(size) * int(supersample), shadows), int(supersample))
    return out


def render_asset(
    asset,
    view: str = "face",
    rig: str = DEFAULT_RIG,
    size: int = RENDER_SIZE,
    supersample: int = 1,
    world=None,
    morphs=None,
    local=None,
    frame: AvatarFrame | None = None,
) -> np.ndarray:
    """One view of ``asset`` as an ``(size, size, 3)`` uint8 sRGB image.

    Parameters
    ----------
    asset : Asset
    view : str
        One of :data:`pipeline.render.cameras.VIEWS`.
    rig : str
        ``"three_point_fill"`` (4 lights, key shadowed) or ``"six_point"``.
    size, supersample : int
        Output edge in pixels; rendered at ``size * supersample`` and box-filtered down.
    world : (n_nodes, 4, 4) array, optional
        Every node's world matrix for a pose; wins over ``local``.
    morphs : dict, optional
        Morph weights by target name, e.g. ``{"blink_L": 1.0}``.
    local : dict, optional
        Node index -> local 4x4 override, turned into ``world`` by ``asset.world_matrices``.
    frame : AvatarFrame, optional
        Landmarks that place the camera and lights (default: found on this asset).
    """
    return render_views(asset, [view], rig, size, supersample, world, morphs, local, frame)[view]


def time_rig(asset, rig: str, view: str = "upper_body", size: int = VALIDATION_SIZE, frames: int = TIMING_FRAMES, world=None, frame=None) -> dict:
    """Median wall time per frame of a rig on a built scene (scene upload excluded).

    The first frame (shader compilation, texture upload) is drawn and discarded so the
    median measures the steady per-frame lighting and shadow cost the paper compares.
    """
    _check([view], rig, size, 1)
    world = _pose(asset, world, None)
    frame = frame or avatar_frame(asset, world)
    stage = _Stage(asset, world, None, frame)
    shadows = stage.set_view(view_camera(frame, view), rig)
    stage.draw(size, shadows)
    times = []
    for _ in range(max(1, frames)):
        t = time.perf_counter()
        stage.draw(size, shadows)
        times.append((time.perf_counter() - t) * 1000.0)
    specs = RIGS[rig]
    return {
        "rig": rig,
        "view": view,
        "size": size,
        "frames": len(times),
        "median_ms": float(np.median(times)),
        "lights": len(specs),
        "shadow_casters": sum(s.shadows for s in specs),
    }
