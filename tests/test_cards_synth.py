"""Synthetic lashes and teeth built in code, and checks that the builders are sane.

Lashes are tapered tubes along arcs above and below two eyes (rooted on the lid,
sweeping out and forward with a curl), skinned to ``head`` with ``blink_L`` /
``blink_R`` morphs moving the upper lashes down.  Teeth are squashed spheres along
upper and lower parabolic arches, skinned to ``head`` and ``jaw``.
"""

from __future__ import annotations

import numpy as np

from pipeline.gltf.asset import Asset, Material, Mesh, Node, Primitive, Skin

EYE_L = np.array([0.031, 1.57, 0.12])
EYE_R = np.array([-0.031, 1.57, 0.12])
JAW = np.array([0.0, 1.50, 0.06])


def _tube(path: np.ndarray, r0: float, r1: float, sides: int = 4) -> tuple[np.ndarray, np.ndarray]:
    """A tapered tube along ``path`` (k, 3): vertices and triangles (closed at the tip)."""
    k = len(path)
    t = np.gradient(path, axis=0)
    t /= np.linalg.norm(t, axis=1, keepdims=True)
    a = np.cross(t, [0.3, 0.9, 0.1])
    a /= np.linalg.norm(a, axis=1, keepdims=True)
    b = np.cross(t, a)
    r = np.linspace(r0, r1, k)[:, None, None]
    ang = np.linspace(0, 2 * np.pi, sides, endpoint=False)
    ring = np.cos(ang)[None, :, None] * a[:, None, :] + np.sin(ang)[None, :, None] * b[:, None, :]
    v = (path[:, None, :] + r * ring).reshape(-1, 3)
    idx = np.arange(k * sides).reshape(k, sides)
    tris = []
    for s in range(sides):
        s2 = (s + 1) % sides
        p, q, rr, w = idx[:-1, s], idx[:-1, s2], idx[1:, s2], idx[1:, s]
        tris += [np.stack([p, q, rr], 1), np.stack([p, rr, w], 1)]
    return v, np.concatenate(tris)


def lash_geometry(n_upper: int = 40, n_lower: int = 24, segments: int = 6):
    """Positions, triangles, per-vertex (eye 0/1, upper bool) of synthetic lashes."""
    verts, tris, eye_of, upper_of = [], [], [], []
    base = 0
    lat, up, fwd = np.eye(3)
    for e, c in enumerate((EYE_L, EYE_R)):
        for upper, n, length, span in ((True, n_upper, 0.009, 1.1), (False, n_lower, 0.005, 0.9)):
            for th in np.linspace(-span, span, n):
                sgn = 1.0 if upper else -1.0
                radial = np.sin(th) * lat + sgn * np.cos(th) * up
                root = c + 0.0125 * radial * np.array([1.15, 0.8, 1]) + 0.009 * fwd
                t = np.linspace(0, 1, segments + 1)[:, None]
                path = root + length * (t * (0.55 * radial + 0.8 * fwd) + t**2 * 0.45 * sgn * up)
                v, f = _tube(path, 0.00018, 0.00004)
                verts.append(v)
                tris.append(f + base)
                base += len(v)
                eye_of.append(np.full(len(v), e))
                upper_of.append(np.full(len(v), upper))
    return np.concatenate(verts), np.concatenate(tris), np.concatenate(eye_of), np.concatenate(upper_of)


def _skeleton(a: Asset) -> None:
    """Nodes: Armature -> head -> (eye.L, eye.R, jaw); skin joints [head, eye.L, eye.R, jaw]."""
    a.nodes = [
        Node(name="Armature", children=[1]),
        Node(name="head", translation=(0.0, 1.45, 0.0), children=[2, 3, 4]),
        Node(name="eye.L", translation=tuple(EYE_L - [0, 1.45, 0])),
        Node(name="eye.R", translation=tuple(EYE_R - [0, 1.45, 0])),
        Node(name="jaw", translation=tuple(JAW - [0, 1.45, 0])),
    ]
    ibm = np.tile(np.eye(4), (4, 1, 1))
    for k, p in enumerate([np.array([0, 1.45, 0]), EYE_L, EYE_R, JAW]):
        ibm[k, :3, 3] = -p
    a.skins = [Skin(joints=[1, 2, 3, 4], inverse_bind_matrices=ibm, name="skin")]
    a.scenes = [{"name": "Scene", "nodes": [0]}]
    a.scene = 0


def lash_asset(**kw) -> Asset:
    """Skinned synthetic lashes with ``blink_L``/``blink_R`` morphs (upper lashes move down 6 mm)."""
    P, T, eye_of, upper_of = lash_geometry(**kw)
    n = len(P)
    joints = np.zeros((n, 4), np.uint16)
    weights = np.zeros((n, 4), np.float32)
    weights[:, 0] = 1.0
    targets = []
    for e in (0, 1):
        d = np.zeros((n, 3), np.float32)
        d[(eye_of == e) & upper_of, 1] = -0.006
        targets.append({"POSITION": d})
    prim = Primitive(
        attributes={"POSITION": P.astype(np.float32), "JOINTS_0": joints, "WEIGHTS_0": weights},
        indices=T.astype(np.uint32).reshape(-1),
        material=0,
        targets=targets,
    )
    a = Asset()
    _skeleton(a)
    a.materials = [Material(name="lash", base_color_factor=(0.05, 0.04, 0.04, 1.0), metallic_factor=0.0)]
    a.meshes = [Mesh("Eyelashes", [prim], weights=[0.0, 0.0], target_names=["blink_L", "blink_R"])]
    a.nodes.append(Node(name="Eyelashes", mesh=0, skin=0))
    a.scenes[0]["nodes"].append(len(a.nodes) - 1)
    return a


def teeth_geometry(per_arch: int = 12, subdiv: int = 2):
    """Squashed spheres along two parabolic arches; returns P, T, lower flag per vertex."""
    import trimesh

    s = trimesh.creation.icosphere(subdivisions=subdiv)
    verts, tris, lower = [], [], []
    base = 0
    for is_lower, y in ((False, 1.512), (True, 1.500)):
        for x in np.linspace(-0.022, 0.022, per_arch):
            z = 0.10 - 55.0 * x * x  # arch bows forward at the incisors
            tangent = np.array([1.0, 0.0, -110.0 * x])
            tangent /= np.linalg.norm(tangent)
            normal = np.cross([0, 1, 0], tangent)
            R = np.stack([tangent, [0, 1, 0], normal], 1)
            v = (s.vertices * [0.0018, 0.0055, 0.0028]) @ R.T + [x, y, z]
            verts.append(v)
            tris.append(s.faces + base)
            base += len(v)
            lower.append(np.full(len(v), is_lower))
    return np.concatenate(verts), np.concatenate(tris), np.concatenate(lower)


def teeth_asset(**kw) -> Asset:
    """Skinned synthetic teeth: upper on ``head`` (joint 0), lower on ``jaw`` (joint 3)."""
    P, T, lower = teeth_geometry(**kw)
    n = len(P)
    joints = np.zeros((n, 4), np.uint16)
    joints[lower, 0] = 3
    weights = np.zeros((n, 4), np.float32)
    weights[:, 0] = 1.0
    prim = Primitive(
        attributes={"POSITION": P.astype(np.float32), "JOINTS_0": joints, "WEIGHTS_0": weights},
        indices=T.astype(np.uint32).reshape(-1),
        material=0,
    )
    a = Asset()
    _skeleton(a)
    a.materials = [Material(name="teeth", base_color_factor=(0.9, 0.88, 0.8, 1.0), metallic_factor=0.0)]
    a.meshes = [Mesh("Teeth", [prim])]
    a.nodes.append(Node(name="Teeth", mesh=0, skin=0))
    a.scenes[0]["nodes"].append(len(a.nodes) - 1)
    return a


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
