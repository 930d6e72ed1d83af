"""Small glTF assets built in code for tests (no files needed)."""

from __future__ import annotations

import json
import math
import struct

import numpy as np

from pipeline.gltf.asset import Asset, Image, Material, Mesh, Node, Primitive, Sampler, Skin, Texture, TextureRef, trs_matrix
from pipeline.texture import atlas as atl
from pipeline.texture.images import encode_png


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


def strip_with_second_skin() -> Asset:
    """:func:`skinned_strip` plus a node ``tip`` and a second skin over ``child`` and ``tip``.

    The second skin binds ``child`` 0.2 m shifted from the first skin's bind, so merging
    must pick one bind per joint; meshes using it are left to the caller.
    """
    a = skinned_strip()
    a.nodes.append(Node(name="tip", translation=(0, 0.4, 0)))
    a.nodes[2].children.append(4)
    shift = trs_matrix(t=(0.0, 0.0, 0.2))
    ibm = np.array([a.skins[0].inverse_bind_matrices[1] @ shift, np.linalg.inv(a.world_matrices()[4]) @ shift])
    a.skins.append(Skin(joints=[2, 4], inverse_bind_matrices=ibm, name="second"))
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


# ---------------------------------------------------------------- from test_anim.py
def humanoid(names: dict[str, str] | None = None, lower=0.26, hand=0.25, bent=0.0, root_rot=None) -> Asset:
    """A T-pose VRM-named skeleton (Y up, facing +Z, left = +X), no meshes.

    ``bent`` bends the rest elbows forward by that many degrees; ``hand`` is the
    forearm length (0 makes a zero-length bone); ``root_rot`` rotates an armature above.
    """
    names = names or {}
    nodes: list[Node] = []

    def add(name, parent, t):
        nodes.append(Node(name=names.get(name, name), translation=tuple(float(v) for v in t)))
        i = len(nodes) - 1
        if parent is not None:
            nodes[parent].children.append(i)
        return i

    arm = add("Armature", None, (0, 0, 0))
    if root_rot is not None:
        nodes[arm].rotation = tuple(root_rot)
    hips = add("hips", arm, (0, 1.0, 0))
    spine = add("spine", hips, (0, 0.1, 0))
    chest = add("chest", spine, (0, 0.15, 0))
    upper = add("upperChest", chest, (0, 0.15, 0))
    neck = add("neck", upper, (0, 0.1, 0))
    head = add("head", neck, (0, 0.1, 0))
    add("leftEye", head, (0.03, 0.07, 0.08))
    add("rightEye", head, (-0.03, 0.07, 0.08))
    b = math.radians(bent)
    for s, sx in (("left", 1.0), ("right", -1.0)):
        sh = add(f"{s}Shoulder", upper, (0.03 * sx, 0.08, 0))
        ua = add(f"{s}UpperArm", sh, (0.12 * sx, 0, 0))
        la = add(f"{s}LowerArm", ua, (lower * sx, 0, 0))
        hd = add(f"{s}Hand", la, (hand * math.cos(b) * sx, 0, hand * math.sin(b)))
        for f, z in (("Thumb", 0.03), ("Index", 0.02), ("Middle", 0.0), ("Ring", -0.015), ("Little", -0.03)):
            p = add(f"{s}{f}Proximal", hd, (0.08 * sx if f != "Thumb" else 0.03 * sx, 0, z))
            m = add(f"{s}{f}Intermediate", p, (0.035 * sx, 0, 0))
            add(f"{s}{f}Distal", m, (0.025 * sx, 0, 0))
    a = Asset(nodes=nodes)
    joints = list(range(1, len(nodes)))
    a.skins = [Skin(joints=joints, inverse_bind_matrices=np.tile(np.eye(4), (len(joints), 1, 1)))]
    a.scenes = [{"nodes": [0]}]
    W = a.world_matrices()
    a.skins[0].inverse_bind_matrices = np.linalg.inv(W[joints])
    return a


# ---------------------------------------------------------------- from test_gltf_io.py
def glb_parts(data: bytes):
    jlen = struct.unpack("<I", data[12:16])[0]
    doc = json.loads(data[20 : 20 + jlen])
    rest = data[20 + jlen :]
    blen = struct.unpack("<I", rest[:4])[0]
    return doc, rest[8 : 8 + blen]


def glb_bytes(doc: dict, blob: bytes) -> bytes:
    j = json.dumps(doc).encode()
    j += b" " * (-len(j) % 4)
    blob = blob + b"\0" * (-len(blob) % 4)
    body = struct.pack("<I4s", len(j), b"JSON") + j + struct.pack("<I4s", len(blob), b"BIN\0") + blob
    return struct.pack("<4sII", b"glTF", 2, 12 + len(body)) + body


# ---------------------------------------------------------------- from test_cards_synth.py
EYE_L = np.array([0.031, 1.57, 0.12])


EYE_R = np.array([-0.031, 1.57, 0.12])


JAW = np.array([0.0, 1.50, 0.06])


def _lash_tube(path: np.ndarray, r0: float, r1: float, sides: int = 4) -> tuple[np.ndarray, np.ndarray]:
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
                v, f = _lash_tube(path, 0.00018, 0.00004)
                verts.append(v)
                tris.append(f + base)
                base += len(v)
                eye_of.append(np.full(len(v), e))
                upper_of.append(np.full(len(v), upper))
    return np.concatenate(verts), np.concatenate(tris), np.concatenate(eye_of), np.concatenate(upper_of)


def _head_skeleton(a: Asset) -> None:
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
    _head_skeleton(a)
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
    _head_skeleton(a)
    a.materials = [Material(name="teeth", base_color_factor=(0.9, 0.88, 0.8, 1.0), metallic_factor=0.0)]
    a.meshes = [Mesh("Teeth", [prim])]
    a.nodes.append(Node(name="Teeth", mesh=0, skin=0))
    a.scenes[0]["nodes"].append(len(a.nodes) - 1)
    return a


# ---------------------------------------------------------------- from test_decimate.py
def tube_primitive(around: int = 32, along: int = 48) -> Primitive:
    """Open tube along +Y with a UV seam (split column), a 3-joint skin blend and one morph bump."""
    th = np.linspace(0, 2 * np.pi, around + 1)  # last column duplicates the first: UV seam
    ys = np.linspace(0, 1.0, along + 1)
    T, Y = np.meshgrid(th, ys)
    r = 0.1 + 0.02 * np.sin(3 * Y * np.pi)
    pos = np.stack([r * np.cos(T), Y, r * np.sin(T)], axis=-1).reshape(-1, 3)
    pos[np.isclose(T.ravel(), 2 * np.pi)] = pos[np.isclose(T.ravel(), 0)]  # exact seam positions
    uv = np.stack([T.ravel() / (2 * np.pi), 1 - Y.ravel()], axis=1)
    nrm = np.stack([np.cos(T), np.zeros_like(T), np.sin(T)], axis=-1).reshape(-1, 3)
    cols = around + 1
    i = (np.arange(along)[:, None] * cols + np.arange(around)[None, :]).ravel()
    a, b, c, d = i, i + 1, i + cols, i + cols + 1
    tris = np.concatenate([np.stack([a, c, b], 1), np.stack([b, c, d], 1)]).astype(np.uint32)
    y = pos[:, 1]
    w1 = np.clip((y - 0.23) / 0.2, 0, 1)
    w2 = np.clip((y - 0.56) / 0.2, 0, 1)
    weights = np.stack([1 - w1, w1 - w2, w2, np.zeros_like(y)], axis=1)
    joints = np.tile(np.array([0, 1, 2, 0], np.uint16), (len(pos), 1))
    bump = np.exp(-(((y - 0.5) / 0.08) ** 2)) * np.clip(np.cos(T.ravel()), 0, None)
    delta = np.zeros_like(pos)
    delta[:, 0] = 0.04 * bump * np.cos(T.ravel())
    delta[:, 2] = 0.04 * bump * np.sin(T.ravel())
    return Primitive(
        attributes={
            "POSITION": pos.astype(np.float32),
            "NORMAL": nrm.astype(np.float32),
            "TEXCOORD_0": uv.astype(np.float32),
            "JOINTS_0": joints,
            "WEIGHTS_0": weights.astype(np.float32),
        },
        indices=tris.reshape(-1),
        material=0,
        targets=[{"POSITION": delta.astype(np.float32)}],
    )


def tube_asset(around: int = 32, along: int = 48) -> Asset:
    """A skinned tube (3-joint chain along +Y) with a UV seam and one morph ``blink_L``."""
    prim = tube_primitive(around, along)
    ast = Asset()
    ast.materials = [Material(name="skin")]
    ast.meshes = [Mesh("Tube", [prim], weights=[0.0], target_names=["blink_L"])]
    ast.nodes = [
        Node(name="Armature", children=[1, 4]),
        Node(name="j0", children=[2]),
        Node(name="j1", children=[3], translation=(0, 0.33, 0)),
        Node(name="j2", translation=(0, 0.33, 0)),
        Node(name="Tube", mesh=0, skin=0),
    ]
    ibm = np.tile(np.eye(4), (3, 1, 1))
    ibm[1, 1, 3] = -0.33
    ibm[2, 1, 3] = -0.66
    ast.skins = [Skin(joints=[1, 2, 3], inverse_bind_matrices=ibm)]
    ast.scenes = [{"nodes": [0]}]
    return ast


# ---------------------------------------------------------------- from test_atlas.py
def add_texture(asset: Asset, rgba: np.ndarray, wrap=atl.REPEAT) -> int:
    asset.images.append(Image(encode_png(rgba)))
    asset.samplers.append(Sampler(wrap_s=wrap, wrap_t=wrap))
    asset.textures.append(Texture(source=len(asset.images) - 1, sampler=len(asset.samplers) - 1))
    return len(asset.textures) - 1


def pattern(w: int, h: int, seed: int) -> np.ndarray:
    """A smooth (bilinear-friendly) colour pattern, distinct per seed."""
    y, x = np.mgrid[0:h, 0:w] + 0.5
    r = 0.5 + 0.4 * np.sin(2 * np.pi * x / w * 2 + seed)
    g = 0.5 + 0.4 * np.cos(2 * np.pi * y / h * 3 + seed)
    b = 0.5 + 0.4 * np.sin(2 * np.pi * (x / w + y / h) + 2 * seed)
    return np.stack([r, g, b, np.ones_like(r)], axis=2).astype(np.float32)


def quantised(rgba):
    return np.round(rgba * 255) / 255


def meshopt_parts(asset, name="EXT_meshopt_compression") -> tuple[dict, bytes]:
    """``asset`` as a GLB document whose every buffer view is meshopt-compressed (as gltfpack -c writes).

    Buffer 1 becomes the fallback (declared, no data); buffer 0 holds the compressed streams.
    """
    import meshoptimizer

    from pipeline.gltf.writer import to_document

    doc, blob = to_document(asset)
    packed = bytearray()
    for v in doc["bufferViews"]:
        raw = blob[v.get("byteOffset", 0) : v.get("byteOffset", 0) + v["byteLength"]]
        acc = next(a for a in doc["accessors"] if a.get("bufferView") == doc["bufferViews"].index(v))
        is_index = v.get("target") == 34963
        stride = {5121: 1, 5123: 2, 5125: 4}[acc["componentType"]] if is_index else v["byteLength"] // acc["count"]
        if is_index:
            data = meshoptimizer.encode_index_buffer(np.frombuffer(raw, {2: np.uint16, 4: np.uint32}[stride]).astype(np.uint32), acc["count"], acc["count"])
            mode = "TRIANGLES"
        else:
            data = meshoptimizer.encode_vertex_buffer(np.frombuffer(raw, np.uint8).reshape(acc["count"], stride), acc["count"], stride)
            mode = "ATTRIBUTES"
        v["extensions"] = {name: {"buffer": 0, "byteOffset": len(packed), "byteLength": len(data), "byteStride": stride, "count": acc["count"], "mode": mode}}
        v["buffer"] = 1
        packed += data + b"\0" * (-len(data) % 4)
    doc["buffers"] = [{"byteLength": len(packed)}, {"byteLength": len(blob), "extensions": {name: {"fallback": True}}}]
    doc["extensionsUsed"] = sorted(set(doc.get("extensionsUsed", [])) | {name})
    doc["extensionsRequired"] = sorted(set(doc.get("extensionsRequired", [])) | {name})
    return doc, bytes(packed)


def webp(rgba: np.ndarray) -> bytes:
    """Lossless WebP bytes of a float RGBA image."""
    import io

    from PIL import Image as PILImage

    buf = io.BytesIO()
    PILImage.fromarray(np.clip(np.rint(rgba * 255), 0, 255).astype(np.uint8)).save(buf, format="WEBP", lossless=True)
    return buf.getvalue()


def webp_asset(rgba: np.ndarray, unused_first: bool = False):
    """The skinned strip with a WebP base colour and no PNG fallback (as gltfpack -tw writes it)."""
    a = skinned_strip()
    if unused_first:
        a.images.append(Image(webp(rgba[::-1]), "image/webp"))
    a.images.append(Image(webp(rgba), "image/webp"))
    a.textures.append(Texture(source=None, extensions={"EXT_texture_webp": {"source": len(a.images) - 1}}))
    a.materials[0].base_color_texture = TextureRef(len(a.textures) - 1)
    a.extensions_used = a.extensions_required = ["EXT_texture_webp"]
    return a


def ktx2(rgba: np.ndarray, codec: str = "uastc") -> bytes:
    """KTX2 bytes of a float RGBA image (Basis Universal at its highest quality, one level)."""
    import alktx2

    px = np.clip(np.rint(rgba * 255), 0, 255).astype(np.uint8)
    return alktx2.encode_raw_rgba_to_ktx2(px.tobytes(), px.shape[1], px.shape[0], bool((px[..., 3] < 255).any()), codec=codec, quality=100, threads=1)


def ktx2_asset(rgba: np.ndarray, unused_first: bool = False, codec: str = "uastc"):
    """The skinned strip with a KTX2 base colour and no PNG fallback (as gltfpack -tc / glTF-Transform uastc write it)."""
    a = skinned_strip()
    if unused_first:
        a.images.append(Image(ktx2(rgba[::-1], codec), "image/ktx2"))
    a.images.append(Image(ktx2(rgba, codec), "image/ktx2"))
    a.textures.append(Texture(source=None, extensions={"KHR_texture_basisu": {"source": len(a.images) - 1}}))
    a.materials[0].base_color_texture = TextureRef(len(a.textures) - 1)
    a.extensions_used = a.extensions_required = ["KHR_texture_basisu"]
    return a


def draco_parts(asset) -> tuple[dict, bytes]:
    """``asset`` as a GLB document whose first primitive is Draco-compressed (vertex order kept)."""
    import DracoPy

    from pipeline.gltf.writer import to_document

    doc, blob = to_document(asset)
    prim = doc["meshes"][0]["primitives"][0]
    src = asset.meshes[0].primitives[0]
    at = src.attributes
    stream = DracoPy.encode(
        at["POSITION"], src.indices.reshape(-1, 3), quantization_bits=11, preserve_order=True,
        normals=at["NORMAL"].astype(np.float64), tex_coord=at["TEXCOORD_0"].astype(np.float64),
        generic_attributes={10: at["JOINTS_0"].astype(np.uint8), 11: at["WEIGHTS_0"].astype(np.float32)},
    )
    ids = {a["attribute_type"]: a["unique_id"] for a in DracoPy.decode(stream).attributes}
    attributes = {"POSITION": ids[0], "NORMAL": ids[1], "TEXCOORD_0": ids[3], "JOINTS_0": 10, "WEIGHTS_0": 11}
    for sem, ai in [*prim["attributes"].items(), ("indices", prim["indices"])]:
        if sem in attributes or sem == "indices":
            doc["accessors"][ai].pop("bufferView")
            doc["accessors"][ai].pop("byteOffset", None)
    doc["bufferViews"].append({"buffer": 0, "byteOffset": len(blob), "byteLength": len(stream)})
    blob = blob + stream + b"\0" * (-len(stream) % 4)
    doc["buffers"][0]["byteLength"] = len(blob)
    prim["extensions"] = {"KHR_draco_mesh_compression": {"bufferView": len(doc["bufferViews"]) - 1, "attributes": attributes}}
    doc["extensionsUsed"] = doc["extensionsRequired"] = ["KHR_draco_mesh_compression"]
    return doc, blob


# ---------------------------------------------------------------- textures and normal maps
def png_raw(rows: list[bytes], width: int, height: int, bit_depth: int, colour_type: int, chunks: dict[bytes, bytes] | None = None) -> bytes:
    """A PNG from already packed scanlines, for encodings Pillow cannot write (16-bit RGB/LA, 2-bit grey, keys).

    ``chunks`` (e.g. ``{b"PLTE": ..., b"tRNS": ...}``) go between IHDR and IDAT in order.
    """
    import zlib

    def chunk(kind: bytes, data: bytes) -> bytes:
        return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data) & 0xFFFFFFFF)

    ihdr = struct.pack(">IIBBBBB", width, height, bit_depth, colour_type, 0, 0, 0)
    body = b"".join(chunk(k, v) for k, v in (chunks or {}).items())
    idat = zlib.compress(b"".join(b"\0" + r for r in rows))
    return b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", ihdr) + body + chunk(b"IDAT", idat) + chunk(b"IEND", b"")


def quad(material: Material, *, uv=None, normal=(0.0, 0.0, 1.0), tangent=None, image: bytes | None = None, normal_image: bytes | None = None) -> Asset:
    """A unit quad in the XY plane facing +Z; ``image`` is its base colour, ``normal_image`` its normal map.

    Default UVs show an image upright (u right, glTF v down); ``normal`` and ``tangent``
    are given to all four vertices.
    """
    pos = np.array([[-0.5, -0.5, 0], [0.5, -0.5, 0], [0.5, 0.5, 0], [-0.5, 0.5, 0]], np.float32)
    uv = np.array([[0, 1], [1, 1], [1, 0], [0, 0]], np.float32) if uv is None else np.asarray(uv, np.float32)
    attrs = {"POSITION": pos, "NORMAL": np.tile(np.asarray(normal, np.float32), (4, 1)), "TEXCOORD_0": uv}
    if tangent is not None:
        attrs["TANGENT"] = np.tile(np.asarray(tangent, np.float32), (4, 1))
    a = Asset()
    for slot, data in (("base_color_texture", image), ("normal_texture", normal_image)):
        if data is not None:
            a.images.append(Image(data, "image/jpeg" if data[:2] == b"\xff\xd8" else "image/png"))
            a.textures.append(Texture(source=len(a.images) - 1))
            setattr(material, slot, TextureRef(len(a.textures) - 1))
    a.materials = [material]
    a.meshes = [Mesh("Quad", [Primitive(attrs, np.array([0, 1, 2, 0, 2, 3], np.uint32), material=0)])]
    a.nodes = [Node(name="Quad", mesh=0)]
    a.scenes = [{"nodes": [0]}]
    return a


# ---------------------------------------------------------------- Blender/Cycles cross-check scenes
def _matte(**kw) -> Material:
    """Roughness 1, metallic 0: the specular lobes of the two renderers stay out of the way."""
    return Material(roughness_factor=1.0, metallic_factor=0.0, **kw)


def _with_alpha(rgba: np.ndarray, alpha: np.ndarray) -> bytes:
    out = rgba.copy()
    out[..., 3] = alpha
    return encode_png(out)


def _alpha_ramp(w: int = 32, h: int = 32) -> np.ndarray:
    """Alpha rising left to right from 0 to 1: a cutoff shows as a vertical edge, blending as a ramp."""
    return np.tile((np.arange(w) + 0.5) / w, (h, 1)).astype(np.float32)


def _grid_quad(material: Material, nx: int = 4, ny: int = 4) -> Asset:
    """A unit quad split into a grid (vertex colours and morphs need inner vertices)."""
    pos, uv, tris = grid(nx, ny, (1.0, 1.0))
    pos[:, 1] -= 0.5
    attrs = {"POSITION": pos, "NORMAL": np.tile(np.array([[0, 0, 1]], np.float32), (len(pos), 1)), "TEXCOORD_0": uv}
    a = Asset(materials=[material], nodes=[Node(name="Quad", mesh=0)], scenes=[{"nodes": [0]}])
    a.meshes = [Mesh("Quad", [Primitive(attrs, tris.reshape(-1), material=0)])]
    return a


def _vertex_colours(a: Asset, alpha: bool) -> Asset:
    pos = a.meshes[0].primitives[0].attributes["POSITION"]
    r, g = pos[:, 0] + 0.5, pos[:, 1] + 0.5
    cols = [r, g, 1 - r * g] + ([0.25 + 0.75 * r] if alpha else [])
    a.meshes[0].primitives[0].attributes["COLOR_0"] = np.stack(cols, axis=1).astype(np.float32)
    return a


def _transformed(a: Asset) -> Asset:
    a.materials[0].base_color_texture.extensions["KHR_texture_transform"] = {"offset": [0.2, -0.1], "rotation": 0.4, "scale": [1.5, 0.8]}
    a.extensions_used = ["KHR_texture_transform"]
    return a


def _posed_strip() -> Asset:
    """The skinned strip, textured, its child joint turned 35 degrees in the node rest pose (not the bind pose)."""
    a = skinned_strip()
    a.materials[0] = _matte(base_color_texture=TextureRef(add_texture(a, pattern(16, 32, 3))))
    half = math.radians(35.0) / 2
    a.nodes[2].rotation = (0.0, 0.0, math.sin(half), math.cos(half))
    return a


def _morphed_quad() -> Asset:
    """A textured grid quad whose morph (default mesh weight 1) shears its top half sideways."""
    a = _grid_quad(_matte())
    a.materials[0].base_color_texture = TextureRef(add_texture(a, pattern(32, 32, 5)))
    pos = a.meshes[0].primitives[0].attributes["POSITION"]
    delta = np.zeros_like(pos)
    delta[:, 0] = np.clip(pos[:, 1], 0, None) * 0.4
    a.meshes[0].primitives[0].targets = [{"POSITION": delta}]
    a.meshes[0].weights, a.meshes[0].target_names = [1.0], ["shear"]
    return a


def _tilted_normal_map() -> bytes:
    """A normal map whose normals lean along +u on the left half and along +v on the right half."""
    n = np.zeros((16, 16, 4), np.float32)
    t = math.sin(math.radians(40.0))
    n[:, :8, :3] = (t, 0.0, math.cos(math.radians(40.0)))
    n[:, 8:, :3] = (0.0, t, math.cos(math.radians(40.0)))
    n[..., :3] = n[..., :3] * 0.5 + 0.5
    n[..., 3] = 1.0
    return encode_png(n)


def crosscheck_scenes() -> dict[str, tuple[Asset, str]]:
    """``name -> (asset, lighting)`` that the Blender/Cycles cross-check renders (:mod:`pipeline.render.cycles`).

    One material feature each, on matte materials: ``ambient`` lighting for base-colour
    plumbing, ``sun`` for normal maps.
    """
    tex = pattern(32, 32, 1)
    ramp = _alpha_ramp()
    grey = (0.7, 0.7, 0.7, 1.0)
    return {
        "opaque_texture": (quad(_matte(), image=_with_alpha(tex, 0.3 * ramp)), "ambient"),
        "mask_cutoff": (quad(_matte(alpha_mode="MASK", alpha_cutoff=0.4, double_sided=True), image=_with_alpha(tex, ramp)), "ambient"),
        "blend": (quad(_matte(alpha_mode="BLEND"), image=_with_alpha(tex, ramp)), "ambient"),
        "texture_transform": (_transformed(quad(_matte(), image=encode_png(tex))), "ambient"),
        "vertex_colours": (_vertex_colours(_grid_quad(_matte(base_color_factor=(0.9, 0.9, 0.9, 1.0))), False), "ambient"),
        "vertex_alpha_mask": (_vertex_colours(_grid_quad(_matte(alpha_mode="MASK", alpha_cutoff=0.6)), True), "ambient"),
        "vertex_alpha_blend": (_vertex_colours(_grid_quad(_matte(alpha_mode="BLEND")), True), "ambient"),
        "emissive": (quad(_matte(base_color_factor=(0.1, 0.1, 0.1, 1.0), emissive_factor=(0.6, 0.3, 0.1)), image=encode_png(tex)), "sun"),
        "skin_rest_pose": (_posed_strip(), "ambient"),
        "morph_default_weight": (_morphed_quad(), "ambient"),
        "normal_map": (quad(_matte(base_color_factor=grey), normal_image=_tilted_normal_map()), "sun"),
        "normal_map_mirror_u": (quad(_matte(base_color_factor=grey), uv=[[1, 1], [0, 1], [0, 0], [1, 0]], normal_image=_tilted_normal_map()), "sun"),
        "normal_map_mirror_v": (quad(_matte(base_color_factor=grey), uv=[[0, 0], [1, 0], [1, 1], [0, 1]], normal_image=_tilted_normal_map()), "sun"),
    }
