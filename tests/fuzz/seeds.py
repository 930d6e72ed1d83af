"""Seed files for the fuzz: small valid GLBs built in code, plus the big avatars (long run).

Each seed is valid for the Khronos validator (``test_fuzz.py::test_seeds_are_valid``) and
covers one reader path: skinning with morphs, a three-joint skin, an embedded PNG
texture, animation (rotation, STEP translation, morph weights), triangle strips and fans,
KHR_mesh_quantization with strided integer attributes, and a sparse morph accessor.
"""

from __future__ import annotations

import copy
import json
import struct
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path

import numpy as np

from pipeline.gltf.asset import Animation, AnimationChannel, AnimationSampler, Asset, Material, Mesh, Node, Primitive, TextureRef
from pipeline.gltf.io import to_glb_bytes
from tests.builders import (
    add_texture,
    draco_parts,
    glb_bytes,
    glb_parts,
    grid,
    ktx2_asset,
    meshopt_parts,
    pattern,
    skinned_strip,
    tube_asset,
    webp_asset,
)

REPO = Path(__file__).resolve().parents[2]
MAKEHUMAN = REPO.parent / "shared" / "assets" / "makehuman_female" / "mh_female_ponytail.glb"
REFERENCE = REPO / "assets_src" / "reference_avatar.glb"


@dataclass
class Seed:
    """A seed GLB and where its parts are: JSON chunk, BIN chunk, embedded images (byte ranges)."""

    name: str
    data: bytes
    doc: dict = field(repr=False)
    blob: bytes = field(repr=False)
    json_range: tuple[int, int] = (0, 0)
    bin_range: tuple[int, int] = (0, 0)
    image_ranges: list[tuple[int, int]] = field(default_factory=list)


def make_seed(name: str, data: bytes) -> Seed:
    doc, blob = glb_parts(data)
    jlen = struct.unpack("<I", data[12:16])[0]
    bin_start = 20 + jlen + 8
    images = []
    for im in doc.get("images", []):
        if im.get("bufferView") is not None:
            v = doc["bufferViews"][im["bufferView"]]
            start = bin_start + v.get("byteOffset", 0)
            images.append((start, start + v["byteLength"]))
    return Seed(name, data, doc, blob, (20, 20 + jlen), (bin_start, len(data)), images)


def _append_view(doc: dict, blob: bytes, data: bytes, stride: int | None = None, target: int | None = None) -> tuple[int, bytes]:
    blob = blob + b"\0" * (-len(blob) % 4)
    v = {"buffer": 0, "byteOffset": len(blob), "byteLength": len(data)}
    if stride:
        v["byteStride"] = stride
    if target:
        v["target"] = target
    doc.setdefault("bufferViews", []).append(v)
    blob += data
    doc["buffers"][0]["byteLength"] = len(blob) + (-len(blob) % 4)
    return len(doc["bufferViews"]) - 1, blob


def _strided(arr: np.ndarray, stride: int) -> bytes:
    """Rows of ``arr`` padded to ``stride`` bytes each."""
    row = arr.tobytes()
    n, w = len(arr), arr.itemsize * arr.shape[1]
    out = bytearray(n * stride)
    for i in range(n):
        out[i * stride : i * stride + w] = row[i * w : (i + 1) * w]
    return bytes(out)


# ---------------------------------------------------------------- assets
def textured_plane() -> Asset:
    pos, uv, tris = grid(2, 2)
    prim = Primitive({"POSITION": pos, "NORMAL": np.tile(np.float32([[0, 0, 1]]), (len(pos), 1)), "TEXCOORD_0": uv}, tris.reshape(-1), material=0)
    a = Asset(meshes=[Mesh("Plane", [prim])], nodes=[Node(name="Plane", mesh=0)], scenes=[{"nodes": [0]}])
    t = add_texture(a, pattern(8, 8, 1))
    a.materials = [Material(name="tex", base_color_texture=TextureRef(index=t))]
    return a


def animated_strip() -> Asset:
    """:func:`skinned_strip` with a rotation (LINEAR), a translation (STEP) and a morph-weight clip."""
    a = skinned_strip()
    t = np.float32([0.0, 0.5, 1.0])
    ang = np.float32([0.0, 0.4, 0.0])
    rot = np.stack([np.sin(ang / 2), np.zeros(3), np.zeros(3), np.cos(ang / 2)], axis=1).astype(np.float32)
    tr = np.float32([[0, 0, 0], [0, 0.1, 0], [0, 0, 0]])
    w = np.float32([0.0, 1.0, 0.0])
    a.animations = [
        Animation(
            "wave",
            [AnimationChannel(0, 2, "rotation"), AnimationChannel(1, 1, "translation"), AnimationChannel(2, 3, "weights")],
            [AnimationSampler(t, rot), AnimationSampler(t, tr, "STEP"), AnimationSampler(t, w)],
        )
    ]
    return a


def strips_and_fans() -> Asset:
    """A triangle strip (indexed, mode 5) and a fan (not indexed, mode 6)."""
    pos, _, _ = grid(3, 1)  # 2 rows of 4 vertices
    strip = np.array([4, 0, 5, 1, 6, 2, 7, 3], np.uint32)
    fan_pos = np.float32([[0, 0, 0.1], [0.1, 0, 0.1], [0.07, 0.07, 0.1], [0, 0.1, 0.1], [-0.07, 0.07, 0.1]])
    prims = [Primitive({"POSITION": pos}, strip, mode=5, material=0), Primitive({"POSITION": fan_pos}, None, mode=6, material=0)]
    return Asset(materials=[Material(name="m")], meshes=[Mesh("Strips", prims)], nodes=[Node(name="Strips", mesh=0)], scenes=[{"nodes": [0]}])


def quantised_glb() -> bytes:
    """KHR_mesh_quantization: SHORT positions (node scale 1e-4), normalized BYTE normals and
    UNSIGNED_SHORT texcoords, in strided views (8 and 4 bytes)."""
    pos, uv, tris = grid(2, 3)
    a = Asset(meshes=[Mesh("Quantised", [Primitive({"POSITION": pos}, tris.reshape(-1))])], nodes=[Node(name="Q", mesh=0)], scenes=[{"nodes": [0]}])
    doc, blob = glb_parts(to_glb_bytes(a))
    prim = doc["meshes"][0]["primitives"][0]
    q = np.round(pos * 10000).astype("<i2")
    vi, blob = _append_view(doc, blob, _strided(q, 8), stride=8, target=34962)
    doc["accessors"].append({"bufferView": vi, "componentType": 5122, "count": len(q), "type": "VEC3", "min": q.min(0).tolist(), "max": q.max(0).tolist()})
    prim["attributes"]["POSITION"] = len(doc["accessors"]) - 1
    nrm = np.tile(np.array([[0, 0, 127]], "<i1"), (len(q), 1))
    vi, blob = _append_view(doc, blob, _strided(nrm, 4), stride=4, target=34962)
    doc["accessors"].append({"bufferView": vi, "componentType": 5120, "normalized": True, "count": len(q), "type": "VEC3"})
    prim["attributes"]["NORMAL"] = len(doc["accessors"]) - 1
    t = np.round(uv * 65535).astype("<u2")
    vi, blob = _append_view(doc, blob, t.tobytes(), target=34962)
    doc["accessors"].append({"bufferView": vi, "componentType": 5123, "normalized": True, "count": len(q), "type": "VEC2"})
    prim["attributes"]["TEXCOORD_0"] = len(doc["accessors"]) - 1
    doc["nodes"][0]["scale"] = [1e-4, 1e-4, 1e-4]
    doc["extensionsUsed"] = doc["extensionsRequired"] = ["KHR_mesh_quantization"]
    return glb_bytes(_drop_unused_accessors(doc), blob)


def sparse_glb() -> bytes:
    """:func:`skinned_strip` with its morph delta as a sparse accessor (no bufferView)."""
    doc, blob = glb_parts(to_glb_bytes(skinned_strip()))
    prim = doc["meshes"][0]["primitives"][0]
    acc = doc["accessors"][prim["targets"][0]["POSITION"]]
    v = doc["bufferViews"][acc["bufferView"]]
    delta = np.frombuffer(blob, "<f4", acc["count"] * 3, v.get("byteOffset", 0)).reshape(-1, 3)
    rows = np.flatnonzero(np.abs(delta).sum(1) > 0).astype("<u2")
    iv, blob = _append_view(doc, blob, rows.tobytes())
    vv, blob = _append_view(doc, blob, delta[rows].astype("<f4").tobytes())
    sparse = {"count": int(len(rows)), "indices": {"bufferView": iv, "componentType": 5123}, "values": {"bufferView": vv}}
    new = {"componentType": 5126, "count": acc["count"], "type": "VEC3", "sparse": sparse, "min": acc["min"], "max": acc["max"]}
    doc["accessors"].append(new)
    prim["targets"][0]["POSITION"] = len(doc["accessors"]) - 1
    return glb_bytes(_drop_unused_accessors(doc), blob)


def _drop_unused_accessors(doc: dict) -> dict:
    """Remove accessors nothing references (keeps the seeds free of validator infos)."""
    doc = copy.deepcopy(doc)
    used = set()
    for m in doc.get("meshes", []):
        for p in m["primitives"]:
            used.update(p["attributes"].values())
            used.update(ai for t in p.get("targets", []) for ai in t.values())
            if p.get("indices") is not None:
                used.add(p["indices"])
    for s in doc.get("skins", []):
        if s.get("inverseBindMatrices") is not None:
            used.add(s["inverseBindMatrices"])
    for an in doc.get("animations", []):
        for s in an["samplers"]:
            used.update((s["input"], s["output"]))
    keep = sorted(used)
    remap = {old: new for new, old in enumerate(keep)}
    doc["accessors"] = [doc["accessors"][i] for i in keep]

    def fix(d: dict, k):
        d[k] = remap[d[k]]

    for m in doc.get("meshes", []):
        for p in m["primitives"]:
            for k in p["attributes"]:
                fix(p["attributes"], k)
            for t in p.get("targets", []):
                for k in t:
                    fix(t, k)
            if p.get("indices") is not None:
                fix(p, "indices")
    for s in doc.get("skins", []):
        if s.get("inverseBindMatrices") is not None:
            fix(s, "inverseBindMatrices")
    for an in doc.get("animations", []):
        for s in an["samplers"]:
            fix(s, "input")
            fix(s, "output")
    vused = {a["bufferView"] for a in doc["accessors"] if "bufferView" in a}
    vused |= {a["sparse"][k]["bufferView"] for a in doc["accessors"] if "sparse" in a for k in ("indices", "values")}
    vused |= {im["bufferView"] for im in doc.get("images", []) if "bufferView" in im}
    if len(vused) != len(doc.get("bufferViews", [])):  # unused views stay valid JSON but draw warnings; keep them referenced-only
        vkeep = sorted(vused)
        vmap = {old: new for new, old in enumerate(vkeep)}
        doc["bufferViews"] = [doc["bufferViews"][i] for i in vkeep]
        for a in doc["accessors"]:
            if "bufferView" in a:
                a["bufferView"] = vmap[a["bufferView"]]
            for k in ("indices", "values"):
                if "sparse" in a:
                    a["sparse"][k]["bufferView"] = vmap[a["sparse"][k]["bufferView"]]
        for im in doc.get("images", []):
            if "bufferView" in im:
                im["bufferView"] = vmap[im["bufferView"]]
    return doc


@lru_cache(maxsize=1)
def small_seeds() -> tuple[Seed, ...]:
    """The built seeds (a few KB each), used by every fuzz run."""
    return tuple(
        make_seed(name, data)
        for name, data in (
            ("skinned_morph", to_glb_bytes(skinned_strip())),
            ("tube_3_joints", to_glb_bytes(tube_asset(6, 4))),
            ("textured_png", to_glb_bytes(textured_plane())),
            ("animated", to_glb_bytes(animated_strip())),
            ("strips_fans", to_glb_bytes(strips_and_fans())),
            ("quantised", quantised_glb()),
            ("sparse_morph", sparse_glb()),
            ("meshopt", glb_bytes(*meshopt_parts(skinned_strip()))),
            ("webp", to_glb_bytes(webp_asset(pattern(8, 4, 1)))),
            ("draco", glb_bytes(*draco_parts(skinned_strip()))),
            ("ktx2", to_glb_bytes(ktx2_asset(pattern(8, 4, 1), codec="etc1s"))),
        )
    )


def large_seeds() -> tuple[Seed, ...]:
    """The shared MakeHuman avatar and the reference avatar, where present (long run only)."""
    return tuple(make_seed(p.stem, p.read_bytes()) for p in (MAKEHUMAN, REFERENCE) if p.is_file())


def as_gltf_text(doc: dict, blob: bytes) -> dict:
    """The document with its binary chunk as a base64 data URI (for ``.gltf`` cases)."""
    import base64

    doc = copy.deepcopy(doc)
    doc["buffers"] = [dict(doc["buffers"][0], uri="data:application/octet-stream;base64," + base64.b64encode(blob).decode())]
    return doc


def seed_json(seed: Seed) -> str:
    return json.dumps(seed.doc)
