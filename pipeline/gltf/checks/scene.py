"""Scene checks: the node graph, node transforms, skins, morph counts, animations, materials.

The graph walks are iterative and linear in the node count (a 10,000-level chain is as
cheap as a flat list, a loop is found without following it forever), and later stages
rely on what they establish: every node has at most one parent, no node is its own
ancestor, a skin's joints share a root.
"""

from __future__ import annotations

import numpy as np

from pipeline.gltf.checks.doc import Doc
from pipeline.gltf.checks.layout import F, formats, use
from pipeline.gltf.checks.schema import check_kind, index
from pipeline.gltf.extensions import khr_materials

UNIT_QUATERNION_TOLERANCE = 0.00769  # the validator's unitLengthThresholdVec4
STRIDE_CODE = "ANIMATION_SAMPLER_ACCESSOR_WITH_BYTESTRIDE"
TRS_TOLERANCE = 5e-5  # the validator's matrix decomposition tolerance
ANIMATION_OUTPUT_FORMATS = {
    "translation": formats(["VEC3"], [(F, False)]),
    "rotation": formats(["VEC4"], [(F, False), (5120, True), (5121, True), (5122, True), (5123, True)]),
    "scale": formats(["VEC3"], [(F, False)]),
    "weights": formats(["SCALAR"], [(F, False), (5120, True), (5121, True), (5122, True), (5123, True)]),
}
TEXTURE_SLOTS = (("pbrMetallicRoughness", "baseColorTexture"), ("pbrMetallicRoughness", "metallicRoughnessTexture"), (None, "normalTexture"), (None, "occlusionTexture"), (None, "emissiveTexture"))


def check(d: Doc) -> None:
    """Graph, nodes, meshes' morph counts, skins, animations, materials, cameras."""
    parent = _graph(d)
    targets = [_target_count(d, mi, m) for mi, m in enumerate(d.array("meshes"))]
    for i, n in enumerate(d.array("nodes")):
        _node(d, i, n, targets)
    _matrices(d)
    _skins(d, parent)
    for i, a in enumerate(d.array("animations")):
        _animation(d, i, a, targets)
    for i, m in enumerate(d.array("materials")):
        _material(d, i, m)
    _texcoords(d)
    for i, c in enumerate(d.array("cameras")):
        _camera(d, i, c)


def _graph(d: Doc) -> list[int]:
    """Parent per node (-1 for roots); one parent each, no loops, scenes list roots."""
    nodes = d.array("nodes")
    parent = [-1] * len(nodes)
    for i, n in enumerate(nodes):
        for c in n.get("children", []):
            if parent[c] == i:
                raise d.err(f"nodes[{i}].children", "DUPLICATE_ELEMENTS", f"node {c} is listed twice")
            if parent[c] != -1:
                raise d.err(f"nodes[{i}].children", "NODE_PARENT_OVERRIDE", f"node {c} already has parent {parent[c]}")
            parent[c] = i
    state = [0] * len(nodes)  # 0 unseen, 1 on the current walk up, 2 known to reach a root
    for start in range(len(nodes)):
        walk, v = [], start
        while v != -1 and state[v] == 0:
            state[v] = 1
            walk.append(v)
            v = parent[v]
        if v != -1 and state[v] == 1:
            raise d.err(f"nodes[{v}]", "NODE_LOOP", f"node {v} is its own ancestor (a loop through children)")
        for u in walk:
            state[u] = 2
    for si, s in enumerate(d.array("scenes")):
        roots = s.get("nodes", [])
        if len(set(roots)) != len(roots):
            raise d.err(f"scenes[{si}].nodes", "DUPLICATE_ELEMENTS", "a node is listed twice")
        for r in roots:
            if parent[r] != -1:
                raise d.err(f"scenes[{si}].nodes", "SCENE_NON_ROOT_NODE", f"node {r} is not a root node (its parent is {parent[r]})")
    return parent


def _target_count(d: Doc, mi: int, m: dict) -> int:
    counts = {len(p.get("targets") or []) for p in m["primitives"]}
    if len(counts) > 1:
        raise d.err(f"meshes[{mi}].primitives", "MESH_PRIMITIVES_UNEQUAL_TARGETS_COUNT", "all primitives must have the same number of morph targets")
    n = counts.pop() if counts else 0
    if "weights" in m and len(m["weights"]) != n:
        raise d.err(f"meshes[{mi}].weights", "MESH_INVALID_WEIGHTS_COUNT", f"{len(m['weights'])} weights for {n} morph targets")
    return n


def _node(d: Doc, i: int, n: dict, targets: list[int]) -> None:
    place = f"nodes[{i}]"
    if "matrix" in n and any(k in n for k in ("translation", "rotation", "scale")):
        raise d.err(place, "NODE_MATRIX_TRS", "a node has either a matrix or translation/rotation/scale")
    if "rotation" in n and abs(float(np.linalg.norm(n["rotation"])) - 1.0) > UNIT_QUATERNION_TOLERANCE:
        raise d.err(place + ".rotation", "ROTATION_NON_UNIT", f"rotation quaternion {n['rotation']} is not normalized")
    mesh = n.get("mesh")
    if "weights" in n and (mesh is None or len(n["weights"]) != targets[mesh]):
        raise d.err(place + ".weights", "NODE_WEIGHTS_INVALID", f"{len(n['weights'])} weights for {0 if mesh is None else targets[mesh]} morph targets")
    if n.get("skin") is not None and mesh is None:
        raise d.err(place + ".skin", "UNSATISFIED_DEPENDENCY", "a node with a skin must have a mesh")
    if n.get("skin") is not None:
        if not any("JOINTS_0" in p["attributes"] for p in d.array("meshes")[mesh]["primitives"]):
            raise d.err(place + ".skin", "NODE_SKIN_WITH_NON_SKINNED_MESH", f"node has skin {n['skin']} but mesh {mesh} has no JOINTS_0")


def _matrices(d: Doc) -> None:
    """Node matrices decompose into translation, rotation and scale (batched SVD)."""
    which = [i for i, n in enumerate(d.array("nodes")) if "matrix" in n]
    if not which:
        return
    m = np.array([d.array("nodes")[i]["matrix"] for i in which], dtype=np.float64).reshape(-1, 4, 4).transpose(0, 2, 1)
    lin = m[:, :3, :3]
    with np.errstate(all="ignore"):  # overflowing values give NaN errors, refused below
        scale = np.linalg.norm(lin, axis=1)
        u, _, vt = np.linalg.svd(np.nan_to_num(lin))
        error = np.abs(u @ vt * scale[:, None, :] - lin).max(axis=(1, 2))
        error = np.maximum(error, np.abs(m[:, 3] - [0, 0, 0, 1]).max(axis=1))
    bad = np.flatnonzero(~(error < TRS_TOLERANCE) | (scale.min(axis=1) == 0))
    if len(bad):
        raise d.err(f"nodes[{which[bad[0]]}].matrix", "NODE_MATRIX_NON_TRS", "matrix must be decomposable to translation, rotation and scale")


def _skins(d: Doc, parent: list[int]) -> None:
    """Joints non-empty, unique, under one root, below the skeleton node; records joint limits."""
    tin, tout, root = _tour(parent)
    for i, s in enumerate(d.array("skins")):
        joints = s["joints"]
        if not joints:
            raise d.err(f"skins[{i}].joints", "EMPTY_ENTITY", "a skin needs at least one joint")
        if len(set(joints)) != len(joints):
            raise d.err(f"skins[{i}].joints", "DUPLICATE_ELEMENTS", "a joint is listed twice")
        if len({root[j] for j in joints}) > 1:
            raise d.err(f"skins[{i}].joints", "SKIN_NO_COMMON_ROOT", "joints do not have a common root")
        sk = s.get("skeleton")
        if sk is not None and not all(tin[sk] <= tin[j] and tout[j] <= tout[sk] for j in joints):
            raise d.err(f"skins[{i}].skeleton", "SKIN_SKELETON_INVALID", f"node {sk} is not a common root of the joints")
    for n in d.array("nodes"):
        if n.get("skin") is not None and n.get("mesh") is not None:
            count = len(d.array("skins")[n["skin"]]["joints"])
            d.joint_limits[n["mesh"]] = min(count, d.joint_limits.get(n["mesh"], count))


def _tour(parent: list[int]) -> tuple[list[int], list[int], list[int]]:
    """Entry and exit times of a depth-first walk (ancestor tests in O(1)) and each node's root."""
    n = len(parent)
    children: list[list[int]] = [[] for _ in range(n)]
    for c, p in enumerate(parent):
        if p != -1:
            children[p].append(c)
    tin, tout, root = [0] * n, [0] * n, list(range(n))
    clock = 0
    for r in (v for v in range(n) if parent[v] == -1):
        stack = [(r, False)]
        while stack:
            v, done = stack.pop()
            clock += 1
            if done:
                tout[v] = clock
                continue
            tin[v] = clock
            root[v] = root[parent[v]] if parent[v] != -1 else v
            stack.append((v, True))
            stack.extend((c, False) for c in children[v])
    return tin, tout, root


def _animation(d: Doc, i: int, a: dict, targets: list[int]) -> None:
    """Channels point at samplers and nodes they can drive; sampler data fits the path."""
    place = f"animations[{i}]"
    samplers = a["samplers"]
    if not a["channels"] or not samplers:
        raise d.err(place, "EMPTY_ENTITY", "an animation needs channels and samplers")
    for k, s in enumerate(samplers):
        check_kind(d, s, "dict", f"{place}.samplers[{k}]")
        for key in ("input", "output"):
            if key not in s:
                raise d.err(f"{place}.samplers[{k}]", "UNDEFINED_PROPERTY", f"property {key!r} must be defined")
        check_kind(d, s.get("interpolation", "LINEAR"), ("enum", {"LINEAR", "STEP", "CUBICSPLINE"}), f"{place}.samplers[{k}].interpolation")
        inp = use(d, s["input"], formats(["SCALAR"], [(F, False)]), f"{place}.samplers[{k}].input", "ANIMATION_SAMPLER_INPUT_ACCESSOR_INVALID_FORMAT", STRIDE_CODE)
        if not {"min", "max"} <= set(inp):
            raise d.err(f"{place}.samplers[{k}].input", "ANIMATION_SAMPLER_INPUT_ACCESSOR_WITHOUT_BOUNDS", "accessor.min and accessor.max must be defined")
    seen: dict[tuple, int] = {}
    for c, ch in enumerate(a["channels"]):
        _channel(d, f"{place}.channels[{c}]", ch, samplers, targets)
        key = (ch["target"].get("node"), ch["target"]["path"])
        if key[0] is not None and key in seen:
            raise d.err(f"{place}.channels[{c}]", "ANIMATION_DUPLICATE_TARGETS", f"same target as channel {seen[key]}")
        seen[key] = c


def _channel(d: Doc, place: str, ch: dict, samplers: list, targets: list[int]) -> None:
    check_kind(d, ch, "dict", place)
    for key, kind in (("sampler", "uint"), ("target", "dict")):
        if key not in ch:
            raise d.err(place, "UNDEFINED_PROPERTY", f"property {key!r} must be defined")
        check_kind(d, ch[key], kind, f"{place}.{key}")
    if ch["sampler"] >= len(samplers):
        raise d.err(place + ".sampler", "UNRESOLVED_REFERENCE", f"sampler {ch['sampler']} does not exist")
    path = ch["target"].get("path")
    pointer = {"pointer"} if "KHR_animation_pointer" in d.doc.get("extensionsUsed", []) else set()
    check_kind(d, path, ("enum", set(ANIMATION_OUTPUT_FORMATS) | pointer), place + ".target.path")
    node = ch["target"].get("node")
    if node is None or path == "pointer":
        return
    n = d.array("nodes")[node]
    if "matrix" in n and path != "weights":
        raise d.err(place + ".target", "ANIMATION_CHANNEL_TARGET_NODE_MATRIX", f"node {node} has a matrix; its {path} cannot be animated")
    mesh_targets = targets[n["mesh"]] if n.get("mesh") is not None else 0
    if path == "weights" and not mesh_targets:
        raise d.err(place + ".target", "ANIMATION_CHANNEL_TARGET_NODE_WEIGHTS_NO_MORPHS", f"node {node} has no morph targets")
    s = samplers[ch["sampler"]]
    out = use(d, s["output"], ANIMATION_OUTPUT_FORMATS[path], f"{place}.sampler output", "ANIMATION_SAMPLER_OUTPUT_ACCESSOR_INVALID_FORMAT", STRIDE_CODE)
    n_in = d.array("accessors")[s["input"]]["count"]
    cubic = s.get("interpolation") == "CUBICSPLINE"
    if cubic and n_in < 2:
        raise d.err(place + ".sampler", "ANIMATION_SAMPLER_INPUT_ACCESSOR_TOO_FEW_ELEMENTS", "CUBICSPLINE needs at least 2 keys")
    want = n_in * (3 if cubic else 1) * (mesh_targets if path == "weights" else 1)
    if out["count"] != want:
        raise d.err(place + ".sampler", "ANIMATION_SAMPLER_OUTPUT_ACCESSOR_INVALID_COUNT", f"output accessor of count {want} expected, found {out['count']}")


def _material(d: Doc, i: int, m: dict) -> None:
    place = f"materials[{i}]"
    pbr = m.get("pbrMetallicRoughness", {})
    for key, kind in (("baseColorFactor", ("nums", 4, 0, 1)), ("metallicFactor", ("nums", 0, 0, 1)), ("roughnessFactor", ("nums", 0, 0, 1))):
        if key in pbr:
            check_kind(d, pbr[key], kind, f"{place}.pbrMetallicRoughness.{key}")
    for info, iplace in _texture_infos(m, place):
        check_kind(d, info, "dict", iplace)
        if "index" not in info:
            raise d.err(iplace, "UNDEFINED_PROPERTY", "property 'index' must be defined")
        index(d, info["index"], "textures", iplace + ".index")
        for key, kind in (("texCoord", "uint"), ("scale", ("nums", 0, None, None)), ("strength", ("nums", 0, 0, 1))):
            if key in info:
                check_kind(d, info[key], kind, f"{iplace}.{key}")
        tt = info.get("extensions", {}).get("KHR_texture_transform")
        if tt is not None:
            check_kind(d, tt, "dict", f"{iplace}.extensions.KHR_texture_transform")
        for key, kind in (("offset", ("nums", 2, None, None)), ("scale", ("nums", 2, None, None)), ("rotation", ("nums", 0, None, None)), ("texCoord", "uint")):
            if isinstance(tt, dict) and key in tt:
                check_kind(d, tt[key], kind, f"{iplace}.extensions.KHR_texture_transform.{key}")


def _texture_infos(m: dict, place: str):
    """``(textureInfo, place)`` of the core slots and of those inside material extensions."""
    for group, slot in TEXTURE_SLOTS:
        owner = m.get(group, {}) if group else m
        if slot in owner:
            yield owner[slot], f"{place}.{group + '.' if group else ''}{slot}"
    for info in khr_materials.texture_infos(m.get("extensions", {})):
        yield info, f"{place}.extensions"


def _texcoords(d: Doc) -> None:
    """Every texture a primitive's material samples has its TEXCOORD_n on the primitive."""
    for mi, mesh in enumerate(d.array("meshes")):
        for pi, p in enumerate(mesh["primitives"]):
            if p.get("material") is None:
                continue
            for info, iplace in _texture_infos(d.array("materials")[p["material"]], f"materials[{p['material']}]"):
                tt = info.get("extensions", {}).get("KHR_texture_transform") or {}
                n = tt.get("texCoord", info.get("texCoord", 0))
                if f"TEXCOORD_{n}" not in p["attributes"]:
                    raise d.err(f"meshes[{mi}].primitives[{pi}]", "MESH_PRIMITIVE_TOO_FEW_TEXCOORDS", f"{iplace} needs TEXCOORD_{n}, which the primitive lacks")


def _camera(d: Doc, i: int, c: dict) -> None:
    place = f"cameras[{i}]"
    kind = c["type"]
    if not isinstance(c.get(kind), dict):
        raise d.err(place, "UNDEFINED_PROPERTY", f"property {kind!r} must be defined")
    p = c[kind]
    need = ("yfov", "znear") if kind == "perspective" else ("xmag", "ymag", "zfar", "znear")
    for key in need:
        if key not in p:
            raise d.err(f"{place}.{kind}", "UNDEFINED_PROPERTY", f"property {key!r} must be defined")
    for key, value in p.items():
        if key in ("yfov", "znear", "zfar", "aspectRatio", "xmag", "ymag"):
            check_kind(d, value, ("nums", 0, None if key in ("xmag", "ymag") else 0, None), f"{place}.{kind}.{key}")
    if "zfar" in p and p["zfar"] <= p["znear"]:
        raise d.err(f"{place}.{kind}", "CAMERA_ZFAR_LEQUAL_ZNEAR", "zfar must be greater than znear")
    if kind == "orthographic" and (p["xmag"] == 0 or p["ymag"] == 0):
        raise d.err(f"{place}.{kind}", "CAMERA_XMAG_YMAG_ZERO", "xmag and ymag must not be zero")
