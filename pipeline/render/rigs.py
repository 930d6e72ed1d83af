"""Lighting rigs from section 4.2 of the paper.

* ``six_point``: the original set-up, six equal lights placed symmetrically around the
  viewer's axis, every one casting shadows: even light, but each light costs a shading
  term and a shadow pass, and the symmetry draws a line down the middle of the face.
* ``three_point_fill``: portrait three-point lighting plus a fourth light standing in
  for the ambient term the real-time renderer lacks.  Only the key light casts shadows
  (a shadowed directional light); fill, accent and the ambient substitute are point
  lights without shadows (pyrender cannot shadow point lights, and the paper removed
  those shadows on purpose).

Lights are placed relative to the view (the camera's right/up/back axes around its
target, at the camera's distance), so every named view is lit the way a portrait
photographer would light it and a diff compares like with like.  Positions and
intensities are plain numbers in :data:`RIGS`, so the rigs are reproducible and easy to
document.  pyrender point lights fall off as ``intensity / d**2``; intensities are given
relative to the squared distance so a close-up and a full-body view get the same
illumination at the target.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pipeline.render.backend import pyrender_module
from pipeline.render.cameras import CameraSpec, look_at


@dataclass(frozen=True)
class LightSpec:
    """One light: ``direction`` is (right, up, back) in camera axes from the target toward the light."""

    name: str
    kind: str  # "directional" or "point"
    direction: tuple[float, float, float]
    intensity: float  # directional: irradiance; point: irradiance at the target (scaled by d**2)
    shadows: bool
    color: tuple[float, float, float] = (1.0, 1.0, 1.0)


def _ring(n: int, elevation_deg: float, intensity: float) -> list[LightSpec]:
    out = []
    for k, az in enumerate(np.deg2rad([-30.0, 30.0, -90.0, 90.0, -150.0, 150.0][:n])):
        el = np.deg2rad(elevation_deg)
        d = (float(np.sin(az) * np.cos(el)), float(np.sin(el)), float(np.cos(az) * np.cos(el)))
        out.append(LightSpec(f"light{k + 1}", "directional", d, intensity, True))
    return out


RIGS: dict[str, list[LightSpec]] = {
    "six_point": _ring(6, 30.0, 1.15),
    "three_point_fill": [
        LightSpec("key", "directional", (-0.55, 0.45, 0.70), 2.5, True, (1.0, 0.98, 0.95)),
        LightSpec("fill", "point", (0.85, 0.10, 0.50), 1.3, False, (0.95, 0.97, 1.0)),
        LightSpec("accent", "point", (0.35, 0.75, -0.55), 1.6, False),
        LightSpec("ambient", "point", (0.0, -0.25, 1.0), 0.9, False),
    ],
}


DEFAULT_RIG = "three_point_fill"
"""The rig renders, the `render` command and `[validation]` use unless told otherwise."""
RIG_NAMES: tuple[str, ...] = (DEFAULT_RIG, *(k for k in RIGS if k != DEFAULT_RIG))
"""Names of :data:`RIGS`, the default first (the order choices are listed in)."""


def light_poses(rig: str, cam: CameraSpec) -> list[tuple[LightSpec, np.ndarray]]:
    """World poses (pyrender lights shine down their -Z) for a rig around a camera."""
    axes = cam.pose[:3, :3]  # columns: right, up, back
    out = []
    for spec in RIGS[rig]:
        d = axes @ np.asarray(spec.direction, dtype=np.float64)
        d = d / np.linalg.norm(d)
        pos = cam.target + d * cam.distance
        up = axes[:, 1] if abs(float(np.dot(d, axes[:, 1]))) < 0.99 else axes[:, 2]
        out.append((spec, look_at(pos, cam.target, up)))
    return out


def make_lights(rig: str, cam: CameraSpec):
    """pyrender light objects with poses, ready to add to a scene."""
    pyrender = pyrender_module()
    out = []
    for spec, pose in light_poses(rig, cam):
        if spec.kind == "directional":
            light = pyrender.DirectionalLight(color=np.array(spec.color), intensity=spec.intensity)
        else:
            light = pyrender.PointLight(color=np.array(spec.color), intensity=spec.intensity * cam.distance**2)
        out.append((spec, light, pose))
    return out


def shadow_casters(rig: str) -> list[str]:
    """Names of the lights of a rig that cast shadows."""
    return [s.name for s in RIGS[rig] if s.shadows]
