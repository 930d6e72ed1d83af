"""Small glTF assets built in code for tests (no files needed)."""

from __future__ import annotations

import numpy as np

from pipeline.gltf.asset import Asset, Material, Mesh, Node, Primitive, Skin


def grid(nx: int = 4, ny: int = 8, size=(0.2, 1.0)):
    """A vertical grid in the XY plane: positions, uvs, triangles."""
    xs = np.linspace(-size[0] / 2, size[0] / 2, nx + 1)
    ys = np.linspace(0, size[1], ny + 1)
    X, Y = np.meshgrid(xs, ys)
    pos = np.stack([X.ravel(), Y.ravel(), np.zeros(X.size)], axis=1).astype(np.float32)
    uv = np.stack([(X.ravel() - xs[0]) / (xs[-1] - xs[0]), 1 - Y.ravel() / ys[-1]], axis=1).astype(np.float32)
    i = np.arange((ny) * (nx + 1)).reshape(ny, nx + 1)[:, :nx].ravel()
    a, b, c, d = i, i + 1, i + nx + 1, i + nx + 2
    tris = np.concatenate([np.stack([a, b, d], 1), np.stack([a, d, c], 1)]).astype(np.uint32)
    return pos, uv, tris


def skinned_strip() -> Asset:
    """A strip skinned to two joints (root at y=0, child at y=0.5) with one morph target.

    The morph ``bulge`` pushes the upper half forward by 0.1 m.
    """
    pos, uv, tris = grid()
    n = len(pos)
    w1 = np.clip((pos[:, 1] - 0.3) / 0.4, 0, 1)
    joints = np.zeros((n, 4), np.uint16)
    joints[:, 1] = 1
    weights = np.zeros((n, 4), np.float32)
    weights[:, 0] = 1 - w1
    weights[:, 1] = w1
    normals = np.tile(np.array([[0, 0, 1]], np.float32), (n, 1))
    delta = np.zeros_like(pos)
    delta[:, 2] = np.where(pos[:, 1] > 0.5, 0.1, 0.0)
    prim = Primitive(
        attributes={"POSITION": pos, "NORMAL": normals, "TEXCOORD_0": uv, "JOINTS_0": joints, "WEIGHTS_0": weights},
        indices=tris.reshape(-1),
        material=0,
        targets=[{"POSITION": delta.astype(np.float32)}],
    )
    a = Asset()
    a.materials = [Material(name="strip", base_color_factor=(0.8, 0.2, 0.2, 1.0))]
    a.meshes = [Mesh("Strip", [prim], weights=[0.0], target_names=["bulge"])]
    a.nodes = [
        Node(name="Armature", children=[1, 3]),
        Node(name="root", children=[2], translation=(0, 0, 0)),
        Node(name="child", translation=(0, 0.5, 0)),
        Node(name="Strip", mesh=0, skin=0),
    ]
    ibm = np.tile(np.eye(4), (2, 1, 1))
    ibm[1, 1, 3] = -0.5
    a.skins = [Skin(joints=[1, 2], inverse_bind_matrices=ibm, skeleton=1, name="skin")]
    a.scenes = [{"name": "Scene", "nodes": [0]}]
    a.scene = 0
    return a


def box_asset(name: str = "Box", material_name: str = "mat", n_boxes: int = 1) -> Asset:
    """Unskinned cubes, one mesh node each, for selection and stats tests."""
    import trimesh

    a = Asset()
    a.scenes = [{"nodes": []}]
    for k in range(n_boxes):
        m = trimesh.creation.box()
        prim = Primitive(
            attributes={"POSITION": m.vertices.astype(np.float32), "NORMAL": m.vertex_normals.astype(np.float32)},
            indices=m.faces.astype(np.uint32).reshape(-1),
            material=len(a.materials),
        )
        a.materials.append(Material(name=f"{material_name}{k}"))
        nm = name if n_boxes == 1 else f"{name}{k}"
        a.meshes.append(Mesh(nm, [prim]))
        a.nodes.append(Node(name=nm, mesh=k, translation=(2.0 * k, 0, 0)))
        a.scenes[0]["nodes"].append(k)
    return a
