"""In-memory avatar model shared by every operation.

The model keeps geometry as numpy arrays and everything else as small dataclasses,
so that ops can be vectorised while glTF details (extras, extensions, samplers, skins)
survive a load -> op -> save round trip.  trimesh is not used here because its glTF
loader drops skins and morph targets.

Conventions
-----------
* Vertex attributes are decoded on load: floats are ``float32``; normalised integers
  (quantised UVs, colours, weights) become ``float32`` in their real range;
  ``JOINTS_0`` stays integer (``uint16``).  ``COLOR_0`` is always RGBA.
* ``Primitive.indices`` is a flat ``uint32`` array (``None`` for non-indexed draws);
  :meth:`Primitive.triangles` returns ``(t, 3)`` triangles for mode 4 (and 5/6 fans
  and strips are converted on load).
* Matrices are ordinary row-major ``4x4`` numpy matrices acting on column vectors
  (``M @ p``); glTF's column-major storage is converted in :mod:`pipeline.gltf.io`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np


@dataclass
class TextureRef:
    """A material's reference to a texture (glTF ``textureInfo``)."""

    index: int
    tex_coord: int = 0
    scale: float | None = None  # normalTexture.scale / occlusionTexture.strength
    extras: dict[str, Any] = field(default_factory=dict)
    extensions: dict[str, Any] = field(default_factory=dict)  # e.g. KHR_texture_transform


@dataclass
class Material:
    """PBR metallic-roughness material with the fields ops need typed."""

    name: str | None = None
    base_color_factor: tuple[float, float, float, float] = (1.0, 1.0, 1.0, 1.0)
    base_color_texture: TextureRef | None = None
    metallic_factor: float = 1.0
    roughness_factor: float = 1.0
    metallic_roughness_texture: TextureRef | None = None
    normal_texture: TextureRef | None = None
    occlusion_texture: TextureRef | None = None
    emissive_texture: TextureRef | None = None
    emissive_factor: tuple[float, float, float] = (0.0, 0.0, 0.0)
    alpha_mode: str = "OPAQUE"
    alpha_cutoff: float = 0.5
    double_sided: bool = False
    extras: dict[str, Any] = field(default_factory=dict)
    extensions: dict[str, Any] = field(default_factory=dict)

    def texture_refs(self) -> dict[str, TextureRef]:
        """Slot name -> reference for every texture slot in use."""
        slots = {
            "baseColorTexture": self.base_color_texture,
            "metallicRoughnessTexture": self.metallic_roughness_texture,
            "normalTexture": self.normal_texture,
            "occlusionTexture": self.occlusion_texture,
            "emissiveTexture": self.emissive_texture,
        }
        return {k: v for k, v in slots.items() if v is not None}


@dataclass
class Sampler:
    mag_filter: int | None = None
    min_filter: int | None = None
    wrap_s: int = 10497
    wrap_t: int = 10497
    name: str | None = None
    extras: dict[str, Any] = field(default_factory=dict)


@dataclass
class Image:
    """An encoded image (PNG/JPEG bytes), kept encoded so saving is lossless."""

    data: bytes
    mime_type: str = "image/png"
    name: str | None = None
    uri: str | None = None  # the URI it was loaded from, for reporting only
    extras: dict[str, Any] = field(default_factory=dict)

    def size(self) -> tuple[int, int]:
        """(width, height) read from the PNG/JPEG header without decoding pixels."""
        from pipeline.gltf.images import image_size

        return image_size(self.data)


@dataclass
class Texture:
    source: int | None = None
    sampler: int | None = None
    name: str | None = None
    extras: dict[str, Any] = field(default_factory=dict)
    extensions: dict[str, Any] = field(default_factory=dict)


@dataclass
class Primitive:
    """One draw call: vertex attributes, indices, material and morph targets."""

    attributes: dict[str, np.ndarray]
    indices: np.ndarray | None = None
    mode: int = 4
    material: int | None = None
    targets: list[dict[str, np.ndarray]] = field(default_factory=list)
    extras: dict[str, Any] = field(default_factory=dict)
    extensions: dict[str, Any] = field(default_factory=dict)

    @property
    def positions(self) -> np.ndarray:
        return self.attributes["POSITION"]

    @property
    def vertex_count(self) -> int:
        return int(len(self.attributes["POSITION"]))

    def triangles(self) -> np.ndarray:
        """``(t, 3)`` uint32 triangle indices (empty for points and lines)."""
        if self.mode != 4:
            return np.zeros((0, 3), dtype=np.uint32)
        if self.indices is None:
            n = self.vertex_count - self.vertex_count % 3
            return np.arange(n, dtype=np.uint32).reshape(-1, 3)
        idx = self.indices
        return idx[: len(idx) - len(idx) % 3].reshape(-1, 3).astype(np.uint32, copy=False)

    @property
    def triangle_count(self) -> int:
        if self.mode != 4:
            return 0
        n = self.vertex_count if self.indices is None else len(self.indices)
        return n // 3

    def copy(self) -> Primitive:
        return Primitive(
            attributes={k: v.copy() for k, v in self.attributes.items()},
            indices=None if self.indices is None else self.indices.copy(),
            mode=self.mode,
            material=self.material,
            targets=[{k: v.copy() for k, v in t.items()} for t in self.targets],
            extras=dict(self.extras),
            extensions=dict(self.extensions),
        )


@dataclass
class Mesh:
    name: str | None
    primitives: list[Primitive]
    weights: list[float] | None = None
    target_names: list[str] | None = None  # extras.targetNames
    extras: dict[str, Any] = field(default_factory=dict)
    extensions: dict[str, Any] = field(default_factory=dict)

    def target_labels(self, index: int) -> list[str]:
        """Name of each morph target; unnamed ones get ``<mesh>:target<k>`` (``index`` is the
        mesh's own), so targets of different meshes never merge by accident."""
        names = list(self.target_names or [])
        label = self.name or f"mesh{index}"
        n = max((len(p.targets) for p in self.primitives), default=0)
        return [names[k] if k < len(names) and names[k] else f"{label}:target{k}" for k in range(n)]


@dataclass
class Node:
    name: str | None = None
    children: list[int] = field(default_factory=list)
    mesh: int | None = None
    skin: int | None = None
    camera: int | None = None
    translation: tuple[float, float, float] | None = None
    rotation: tuple[float, float, float, float] | None = None  # x, y, z, w
    scale: tuple[float, float, float] | None = None
    matrix: np.ndarray | None = None  # row-major 4x4 when the file used `matrix`
    weights: list[float] | None = None
    extras: dict[str, Any] = field(default_factory=dict)
    extensions: dict[str, Any] = field(default_factory=dict)

    def local_matrix(self) -> np.ndarray:
        if self.matrix is not None:
            return np.asarray(self.matrix, dtype=np.float64)
        return trs_matrix(self.translation, self.rotation, self.scale)


@dataclass
class Skin:
    joints: list[int]
    inverse_bind_matrices: np.ndarray  # (n, 4, 4) row-major
    skeleton: int | None = None
    name: str | None = None
    extras: dict[str, Any] = field(default_factory=dict)
    extensions: dict[str, Any] = field(default_factory=dict)


@dataclass
class AnimationSampler:
    input: np.ndarray
    output: np.ndarray
    interpolation: str = "LINEAR"


@dataclass
class AnimationChannel:
    sampler: int
    node: int | None
    path: str
    extras: dict[str, Any] = field(default_factory=dict)
    extensions: dict[str, Any] = field(default_factory=dict)


@dataclass
class Animation:
    name: str | None
    channels: list[AnimationChannel]
    samplers: list[AnimationSampler]
    extras: dict[str, Any] = field(default_factory=dict)


@dataclass
class SubMesh:
    """One selectable draw: a primitive of a mesh instanced by a node."""

    node: int
    mesh: int
    primitive: int
    name: str  # mesh name, with ``#k`` appended when the mesh has several primitives
    node_path: str  # node names from the scene root, joined by "/"

    @property
    def key(self) -> tuple[int, int, int]:
        return (self.node, self.mesh, self.primitive)


@dataclass
class Asset:
    """A whole glTF asset decoded for editing."""

    nodes: list[Node] = field(default_factory=list)
    meshes: list[Mesh] = field(default_factory=list)
    materials: list[Material] = field(default_factory=list)
    textures: list[Texture] = field(default_factory=list)
    images: list[Image] = field(default_factory=list)
    samplers: list[Sampler] = field(default_factory=list)
    skins: list[Skin] = field(default_factory=list)
    animations: list[Animation] = field(default_factory=list)
    cameras: list[dict[str, Any]] = field(default_factory=list)  # carried verbatim
    scenes: list[dict[str, Any]] = field(default_factory=list)  # {"name", "nodes", ...}
    scene: int | None = 0
    extensions_used: list[str] = field(default_factory=list)
    extensions_required: list[str] = field(default_factory=list)
    asset_info: dict[str, Any] = field(default_factory=lambda: {"version": "2.0"})
    extras: dict[str, Any] = field(default_factory=dict)
    extensions: dict[str, Any] = field(default_factory=dict)
    # things the loader could not interpret and did not carry, one line each
    warnings: list[str] = field(default_factory=list)
    source_path: str | None = None
    # (old, new) nodes, meshes or materials an op merged into new ones: extensions that
    # reference the old ones by index follow them (pipeline.gltf.extensions.keep_references)
    successors: list[tuple[Any, Any]] = field(default_factory=list)
    # (mesh, new index of each of its old morph targets, -1 when removed) for meshes an op
    # took targets from: extensions that reference targets by index follow them
    morph_remaps: list[tuple[Any, list[int]]] = field(default_factory=list)

    # ----------------------------------------------------------------- traversal
    def root_nodes(self) -> list[int]:
        if self.scenes:
            s = self.scenes[self.scene or 0]
            return list(s.get("nodes", []))
        children = {c for n in self.nodes for c in n.children}
        return [i for i in range(len(self.nodes)) if i not in children]

    def parents(self) -> np.ndarray:
        """Parent index per node (-1 for roots)."""
        par = np.full(len(self.nodes), -1, dtype=np.int64)
        for i, n in enumerate(self.nodes):
            for c in n.children:
                par[c] = i
        return par

    def traversal_order(self) -> list[int]:
        """Nodes reachable from the scene roots, parents before children."""
        order: list[int] = []
        stack = list(reversed(self.root_nodes()))
        seen = set()
        while stack:
            i = stack.pop()
            if i in seen:
                continue
            seen.add(i)
            order.append(i)
            stack.extend(reversed(self.nodes[i].children))
        return order

    def world_matrices(self, local: dict[int, np.ndarray] | None = None) -> np.ndarray:
        """World matrix per node; ``local`` overrides some nodes' local matrices."""
        out = np.tile(np.eye(4), (len(self.nodes), 1, 1))
        par = self.parents()
        for i in self.traversal_order():
            m = local[i] if local is not None and i in local else self.nodes[i].local_matrix()
            out[i] = out[par[i]] @ m if par[i] >= 0 else m
        return out

    def node_path(self, i: int) -> str:
        par = self.parents()
        names = []
        while i >= 0:
            names.append(self.nodes[i].name or f"node{i}")
            i = int(par[i])
        return "/".join(reversed(names))

    def submeshes(self) -> list[SubMesh]:
        """Every (node, mesh, primitive) drawn by the scene, in traversal order."""
        out = []
        for ni in self.traversal_order():
            node = self.nodes[ni]
            if node.mesh is None:
                continue
            mesh = self.meshes[node.mesh]
            path = self.node_path(ni)
            for pi in range(len(mesh.primitives)):
                name = mesh.name or node.name or f"mesh{node.mesh}"
                if len(mesh.primitives) > 1:
                    name = f"{name}#{pi}"
                out.append(SubMesh(ni, node.mesh, pi, name, path))
        return out

    def primitive(self, sm: SubMesh) -> Primitive:
        return self.meshes[sm.mesh].primitives[sm.primitive]

    def material_of(self, prim: Primitive) -> Material | None:
        return None if prim.material is None else self.materials[prim.material]

    def joint_names(self, skin: int = 0) -> list[str]:
        return [self.nodes[j].name or f"node{j}" for j in self.skins[skin].joints]

    def node_index(self, name: str) -> int:
        for i, n in enumerate(self.nodes):
            if n.name == name:
                return i
        raise KeyError(name)


# ---------------------------------------------------------------------------- math
def quat_to_matrix(q) -> np.ndarray:
    """3x3 rotation matrix of a glTF quaternion ``(x, y, z, w)``."""
    x, y, z, w = np.asarray(q, dtype=np.float64) / (np.linalg.norm(q) or 1.0)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def trs_matrix(t=None, r=None, s=None) -> np.ndarray:
    m = np.eye(4)
    if r is not None:
        m[:3, :3] = quat_to_matrix(r)
    if s is not None:
        m[:3, :3] = m[:3, :3] * np.asarray(s, dtype=np.float64)[None, :]
    if t is not None:
        m[:3, 3] = t
    return m
