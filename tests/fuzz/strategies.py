"""Hypothesis strategies for fuzz cases: GLB bytes, single JSON edits, corrupt recipes.

Every strategy draws a :class:`Case` (the bytes to write, the file suffix and a one-line
description of the mutation, so a failure report says what was done).  JSON edits work
on a copy of the seed's document; values JSON cannot express (``NaN``, ``Infinity``,
``1e999``, nesting deeper than ``json.dumps`` can write) go in as raw tokens.
"""

from __future__ import annotations

import base64
import copy
import datetime
import json
import re
import struct
from dataclasses import dataclass
from pathlib import Path

from hypothesis import strategies as st

from tests.fuzz.seeds import Seed

REPO = Path(__file__).resolve().parents[2]


@dataclass(frozen=True)
class Case:
    seed: str
    what: str
    data: bytes
    suffix: str = ".glb"

    def __repr__(self) -> str:  # hypothesis prints this for a failing example
        return f"Case({self.seed}: {self.what}; {len(self.data)} bytes{self.suffix})"


# ---------------------------------------------------------------- raw JSON tokens
_RAW = "\x00raw:"
_RAW_RE = re.compile(r'"\\u0000raw:((?:[^"\\]|\\.)*?)\\u0000"')


def raw(token: str) -> str:
    """A placeholder :func:`dump_json` replaces with ``token`` verbatim."""
    return f"{_RAW}{token}\x00"


def dump_json(doc) -> bytes:
    text = json.dumps(doc, separators=(",", ":"))
    return _RAW_RE.sub(lambda m: json.loads(f'"{m.group(1)}"'), text).encode("utf-8")


def deep_list(depth: int) -> str:
    return raw("[" * depth + "]" * depth)


def deep_object(depth: int) -> str:
    return raw('{"a":' * depth + "0" + "}" * depth)


def glb_from_json(j: bytes, blob: bytes) -> bytes:
    j = j + b" " * (-len(j) % 4)
    blob = blob + b"\0" * (-len(blob) % 4)
    body = struct.pack("<I4s", len(j), b"JSON") + j
    if blob:
        body += struct.pack("<I4s", len(blob), b"BIN\0") + blob
    return struct.pack("<4sII", b"glTF", 2, 12 + len(body)) + body


def encode(doc: dict, blob: bytes, fmt: str) -> tuple[bytes, str]:
    """Bytes and suffix of ``doc`` as a GLB, or as ``.gltf`` with the buffer as a data URI."""
    if fmt == "gltf":
        return dump_json(doc), ".gltf"
    return glb_from_json(dump_json(doc), blob), ".glb"


def to_gltf_doc(doc: dict, blob: bytes) -> dict:
    doc = copy.deepcopy(doc)
    if doc.get("buffers"):
        doc["buffers"][0]["uri"] = "data:application/octet-stream;base64," + base64.b64encode(blob).decode()
    return doc


# ---------------------------------------------------------------- bad values
NONFINITE = [raw("NaN"), raw("Infinity"), raw("-Infinity"), raw("1e999"), raw("-1e999"), raw("nan")]
BAD_INTS = [-1, -2, -4, -(2**31), 2**31, 2**32, 2**32 + 1, 2**53 + 1, 2**63, 2**64, 10**12, 10**30, 0, 1, 3, 7, 255, 65535]
BAD_OTHERS = [1.5, -0.5, 1e308, -0.0, "x", "", "0", None, True, False, [], {}, [0], [-1], {"a": 1}, [[0]]]


def bad_value(extra_ints=()):
    return st.one_of(
        st.sampled_from(BAD_INTS + list(extra_ints)),
        st.sampled_from(BAD_OTHERS),
        st.sampled_from(NONFINITE),
        st.integers(-(2**40), 2**40),
        st.floats(allow_nan=False, allow_infinity=False),
    )


def paths(obj, prefix=()):
    """Every path into ``obj`` (tuples of keys and indices), containers and leaves."""
    out = []
    stack = [(prefix, obj)]
    while stack:
        p, v = stack.pop()
        if p:
            out.append(p)
        if isinstance(v, dict):
            stack.extend((p + (k,), x) for k, x in reversed(list(v.items())))
        elif isinstance(v, list):
            stack.extend((p + (i,), x) for i, x in reversed(list(enumerate(v))))
    return out


def get(doc, path):
    for k in path:
        doc = doc[k]
    return doc


def put(doc, path, value):
    get(doc, path[:-1])[path[-1]] = value


def fmt_path(path) -> str:
    out = ""
    for k in path:
        out += f"[{k}]" if isinstance(k, int) else (f".{k}" if out else str(k))
    return out or "(document)"


def _short(v) -> str:
    s = repr(v).replace(_RAW, "").replace("\\x00", "")
    return s if len(s) <= 40 else s[:37] + "..."


# ---------------------------------------------------------------- JSON edits
# each takes (draw, doc) and mutates doc; returns a description (or None if not applicable)
def _edit_set(draw, doc):
    p = draw(st.sampled_from(paths(doc)))
    lens = [len(v) for v in doc.values() if isinstance(v, list)]
    v = draw(bad_value(extra_ints=lens))
    put(doc, p, v)
    return f"set {fmt_path(p)} = {_short(v)}"


def _edit_delete(draw, doc):
    p = draw(st.sampled_from(paths(doc)))
    parent = get(doc, p[:-1])
    del parent[p[-1]]
    return f"delete {fmt_path(p)}"


def _edit_empty(draw, doc):
    cs = [p for p in paths(doc) if isinstance(get(doc, p), (list, dict))]
    p = draw(st.sampled_from(cs))
    put(doc, p, [] if isinstance(get(doc, p), list) else {})
    return f"empty {fmt_path(p)}"


def _edit_duplicate(draw, doc):
    ls = [p for p in paths(doc) if isinstance(get(doc, p), list) and get(doc, p)]
    p = draw(st.sampled_from(ls))
    lst = get(doc, p)
    i = draw(st.integers(0, len(lst) - 1))
    lst.insert(draw(st.integers(0, len(lst))), copy.deepcopy(lst[i]))
    return f"duplicate {fmt_path(p)}[{i}]"


def _edit_nonfinite(draw, doc):
    nums = [p for p in paths(doc) if isinstance(get(doc, p), (int, float)) and not isinstance(get(doc, p), bool)]
    p = draw(st.sampled_from(nums))
    tok = draw(st.sampled_from(NONFINITE))
    put(doc, p, tok)
    return f"set {fmt_path(p)} = {_short(tok)}"


def _edit_deep(draw, doc):
    p = draw(st.sampled_from(paths(doc) + [("extras",)]))
    depth = draw(st.sampled_from([1001, 2000, 5000, 100_000]))
    v = draw(st.sampled_from([deep_list(depth), deep_object(depth)]))
    if p == ("extras",):
        doc["extras"] = v
    else:
        put(doc, p, v)
    return f"nest {fmt_path(p)} {depth} levels deep"


def _parents(doc) -> dict[int, list[int]]:
    out: dict[int, list[int]] = {}
    for i, n in enumerate(doc.get("nodes", [])):
        for c in n.get("children", []):
            out.setdefault(c, []).append(i)
    return out


def _edit_node_cycle(draw, doc):
    nodes = doc.get("nodes", [])
    if not nodes:
        return None
    i = draw(st.integers(0, len(nodes) - 1))
    par = _parents(doc)
    chain = [i]
    while chain[-1] in par and len(chain) < len(nodes):
        chain.append(par[chain[-1]][0])
    j = draw(st.sampled_from(chain))
    nodes[i].setdefault("children", []).append(j)
    return f"nodes[{i}].children += {j} ({'itself' if i == j else 'an ancestor'})"


def _edit_two_parents(draw, doc):
    nodes = doc.get("nodes", [])
    par = _parents(doc)
    if not par or len(nodes) < 2:
        return None
    c = draw(st.sampled_from(sorted(par)))
    q = draw(st.sampled_from([k for k in range(len(nodes)) if k not in par[c] and k != c] or [par[c][0]]))
    nodes[q].setdefault("children", []).append(c)
    if draw(st.booleans()) and doc.get("scenes"):
        doc["scenes"][0].setdefault("nodes", []).append(c)
        return f"nodes[{q}].children += {c} and scenes[0].nodes += {c} (two parents, non-root in scene)"
    return f"nodes[{q}].children += {c} (second parent)"


def _edit_scene(draw, doc):
    n = len(doc.get("nodes", []))
    v = draw(st.sampled_from([-1, -2, n, n + 1, 10**9, 2**32, len(doc.get("scenes", [])), 1.5, "0"]))
    where = draw(st.sampled_from(["scene", "scene_node", "scene_node_append"]))
    if where == "scene" or not doc.get("scenes"):
        doc["scene"] = v
        return f"scene = {v!r}"
    nodes = doc["scenes"][0].setdefault("nodes", [])
    if where == "scene_node" and nodes:
        nodes[0] = v
        return f"scenes[0].nodes[0] = {v!r}"
    nodes.append(v)
    return f"scenes[0].nodes += {v!r}"


def _accessor_users(doc) -> dict[int, str]:
    """Accessor index -> what uses it (POSITION, indices, inverseBindMatrices, ...)."""
    out = {}
    for m in doc.get("meshes", []):
        for p in m.get("primitives", []):
            for k, a in p.get("attributes", {}).items():
                out.setdefault(a, k)
            if "indices" in p:
                out.setdefault(p["indices"], "indices")
            for t in p.get("targets", []):
                for k, a in t.items():
                    out.setdefault(a, f"target {k}")
    for s in doc.get("skins", []):
        if "inverseBindMatrices" in s:
            out.setdefault(s["inverseBindMatrices"], "inverseBindMatrices")
    for an in doc.get("animations", []):
        for s in an.get("samplers", []):
            out.setdefault(s.get("input"), "animation input")
            out.setdefault(s.get("output"), "animation output")
    return out


def _edit_stride(draw, doc):
    views = doc.get("bufferViews", [])
    used = sorted({a["bufferView"] for a in doc.get("accessors", []) if isinstance(a.get("bufferView"), int)})
    if not used:
        return None
    vi = draw(st.sampled_from(used))
    s = draw(st.sampled_from([0, 1, 2, 3, -4, -12, 4, 5, 6, 252, 256, 1024, 2**31, 2**32 + 4, 10**12]))
    views[vi]["byteStride"] = s
    return f"bufferViews[{vi}].byteStride = {s}"


def _edit_count(draw, doc):
    accs = doc.get("accessors", [])
    if not accs:
        return None
    ai = draw(st.integers(0, len(accs) - 1))
    c = draw(st.sampled_from([0, 1, -1, -(2**31), 10**12, 2**31, 2**32, 2**63, 10**30, accs[ai].get("count", 1) + 1]))
    accs[ai]["count"] = c
    what = f"accessors[{ai}].count = {c}"
    if draw(st.booleans()):
        accs[ai].pop("bufferView", None)
        accs[ai].pop("byteOffset", None)
        what += " without bufferView"
    return what + f" ({_accessor_users(doc).get(ai, 'unused')})"


def _edit_offsets(draw, doc):
    targets = [("accessors", i, k) for i in range(len(doc.get("accessors", []))) for k in ("byteOffset", "count")]
    targets += [("bufferViews", i, k) for i in range(len(doc.get("bufferViews", []))) for k in ("byteOffset", "byteLength")]
    targets += [("buffers", i, "byteLength") for i in range(len(doc.get("buffers", [])))]
    if not targets:
        return None
    arr, i, k = draw(st.sampled_from(targets))
    v = draw(st.sampled_from([-1, -4, -(2**31), 1, 2, 3, 2**31, 2**32, 2**63, 10**12]))
    doc[arr][i][k] = v
    return f"{arr}[{i}].{k} = {v}"


def _edit_types(draw, doc):
    users = _accessor_users(doc)
    if not users:
        return None
    ai = draw(st.sampled_from(sorted(k for k in users if isinstance(k, int))))
    acc = doc["accessors"][ai]
    if draw(st.booleans()):
        v = draw(st.sampled_from([5120, 5121, 5122, 5123, 5124, 5125, 5126, 5130, 0, -1, "5126"]))
        acc["componentType"] = v
        acc.pop("min", None) if draw(st.booleans()) else None
        return f"accessors[{ai}].componentType = {v!r} ({users[ai]})"
    v = draw(st.sampled_from(["SCALAR", "VEC2", "VEC3", "VEC4", "MAT2", "MAT3", "MAT4", "VEC5", "vec3", 3]))
    acc["type"] = v
    return f"accessors[{ai}].type = {v!r} ({users[ai]})"


def _edit_skin(draw, doc):
    skins = doc.get("skins", [])
    if not skins:
        return None
    s = skins[0]
    n = len(doc.get("nodes", []))
    kind = draw(st.sampled_from(["node_skin", "skeleton", "empty", "dup", "joint_oob", "ibm_count", "ibm_swap", "no_ibm"]))
    skinned = [i for i, nd in enumerate(doc["nodes"]) if "skin" in nd]
    if kind == "node_skin" and skinned:
        v = draw(st.sampled_from([-1, len(skins), 10**6, 1.5]))
        doc["nodes"][skinned[0]]["skin"] = v
        return f"nodes[{skinned[0]}].skin = {v}"
    if kind == "skeleton":
        v = draw(st.sampled_from([-1, n, n + 5, 10**9]))
        s["skeleton"] = v
        return f"skins[0].skeleton = {v}"
    if kind == "empty":
        s["joints"] = []
        return "skins[0].joints = []"
    if kind == "dup":
        s["joints"].append(s["joints"][0])
        return f"skins[0].joints += {s['joints'][0]} (duplicate joint)"
    if kind == "joint_oob":
        v = draw(st.sampled_from([-1, n, 10**6]))
        s["joints"][0] = v
        return f"skins[0].joints[0] = {v}"
    if kind == "ibm_count" and "inverseBindMatrices" in s:
        acc = doc["accessors"][s["inverseBindMatrices"]]
        v = draw(st.sampled_from([acc["count"] - 1, acc["count"] + 1, 0]))
        acc["count"] = v
        return f"accessors[{s['inverseBindMatrices']}].count = {v} (inverseBindMatrices for {len(s['joints'])} joints)"
    if kind == "ibm_swap" and doc.get("accessors"):
        v = draw(st.integers(0, len(doc["accessors"]) - 1))
        s["inverseBindMatrices"] = v
        return f"skins[0].inverseBindMatrices = {v} ({_accessor_users(doc).get(v, 'another accessor')})"
    s["joints"] = s["joints"][:1]
    return "skins[0].joints cut to one joint (JOINTS_0 beyond the list)"


def _edit_mesh(draw, doc):
    meshes = doc.get("meshes", [])
    if not meshes:
        return None
    mi = draw(st.integers(0, len(meshes) - 1))
    m = meshes[mi]
    kind = draw(st.sampled_from(["no_prims", "empty_prims", "mode", "indices_float", "position_swap", "no_position", "targets"]))
    if kind == "no_prims":
        del m["primitives"]
        return f"delete meshes[{mi}].primitives"
    if kind == "empty_prims":
        m["primitives"] = []
        return f"meshes[{mi}].primitives = []"
    p = m["primitives"][0]
    if kind == "mode":
        v = draw(st.sampled_from([7, -1, 8, 255, 2**32, "4", 4.5, 0, 1, 2, 3]))
        p["mode"] = v
        return f"meshes[{mi}].primitives[0].mode = {v!r}"
    if kind == "indices_float":
        pos = p["attributes"]["POSITION"]
        p["indices"] = pos
        return f"meshes[{mi}].primitives[0].indices = POSITION accessor {pos}"
    if kind == "position_swap" and doc.get("accessors"):
        v = draw(st.integers(0, len(doc["accessors"]) - 1))
        p["attributes"]["POSITION"] = v
        return f"meshes[{mi}].primitives[0].attributes.POSITION = {v} ({_accessor_users(doc).get(v, 'other')})"
    if kind == "no_position":
        p["attributes"].pop("POSITION", None)
        return f"delete meshes[{mi}].primitives[0].attributes.POSITION"
    p["targets"] = p.get("targets", []) + [{"POSITION": p["attributes"]["POSITION"]}]
    return f"meshes[{mi}].primitives[0].targets += POSITION accessor (target count mismatch)"


def _edit_extensions(draw, doc):
    name = draw(st.sampled_from(["EXT_fuzz_unknown", "KHR_unknown_future", "KHR_draco_mesh_compression", "EXT_meshopt_compression", "", "KHR_mesh_quantization"]))
    where = draw(st.sampled_from(["required", "both", "used", "object"]))
    if where in ("required", "both"):
        doc.setdefault("extensionsRequired", []).append(name)
    if where in ("used", "both"):
        doc.setdefault("extensionsUsed", []).append(name)
    if where == "object":
        doc.setdefault("extensions", {})[name] = {"x": 1}
    return f"extension {name!r} in {where}"


def _edit_image(draw, doc):
    ims = doc.get("images", [])
    if not ims:
        return None
    kind = draw(st.sampled_from(["mime", "view", "uri", "texture"]))
    if kind == "mime":
        v = draw(st.sampled_from(["image/jpeg", "image/webp", "image/ktx2", "text/plain", ""]))
        ims[0]["mimeType"] = v
        return f"images[0].mimeType = {v!r}"
    if kind == "view":
        v = draw(st.sampled_from([-1, len(doc.get("bufferViews", [])), 0]))
        ims[0]["bufferView"] = v
        return f"images[0].bufferView = {v}"
    if kind == "uri":
        ims[0].pop("bufferView", None)
        v = draw(st.sampled_from(["data:image/png;base64,AAAA", "data:image/png;base64,%%%", "missing.png", "../../etc/passwd", "http://x/y.png", "data:"]))
        ims[0]["uri"] = v
        return f"images[0] = uri {v!r}"
    v = draw(st.sampled_from([-1, len(ims), 10**6]))
    doc["textures"][0]["source"] = v
    return f"textures[0].source = {v}"


_REF_KEYS = {"mesh", "skin", "camera", "material", "source", "sampler", "index", "bufferView", "buffer", "input", "output", "indices", "node", "skeleton", "inverseBindMatrices"}


def _edit_reference(draw, doc):
    refs = [p for p in paths(doc) if isinstance(p[-1], str) and p[-1] in _REF_KEYS or (len(p) > 1 and p[-2] in ("attributes", "children", "joints", "nodes"))]
    refs = [p for p in refs if isinstance(get(doc, p), int)]
    if not refs:
        return None
    p = draw(st.sampled_from(refs))
    n = max((len(v) for v in doc.values() if isinstance(v, list)), default=1)
    v = draw(st.sampled_from([-1, -2, n, n + 1, 2**31, 2**32, 10**12]))
    put(doc, p, v)
    return f"set reference {fmt_path(p)} = {v}"


def _edit_transform(draw, doc):
    nodes = doc.get("nodes", [])
    if not nodes:
        return None
    i = draw(st.integers(0, len(nodes) - 1))
    key = draw(st.sampled_from(["translation", "rotation", "scale", "matrix", "weights"]))
    size = {"translation": 3, "rotation": 4, "scale": 3, "matrix": 16, "weights": 1}[key]
    vals = [1.0 if key == "scale" else 0.0] * size
    if key == "rotation":
        vals[3] = 1.0
    if key == "matrix":
        vals = [1.0 if k % 5 == 0 else 0.0 for k in range(16)]
    kind = draw(st.sampled_from(["nonfinite", "length", "huge", "type"]))
    if kind == "nonfinite":
        vals[draw(st.integers(0, size - 1))] = draw(st.sampled_from(NONFINITE))
    elif kind == "length":
        vals = vals[: draw(st.integers(0, size - 1))] if draw(st.booleans()) else vals + [0.0]
    elif kind == "huge":
        vals[draw(st.integers(0, size - 1))] = draw(st.sampled_from([1e308, -1e308, 1e38, 0.0]))
    else:
        vals = draw(st.sampled_from(["0", None, {"x": 0}, [["0"]]]))
    nodes[i][key] = vals
    return f"nodes[{i}].{key} = {_short(vals)}"


JSON_EDITS = {
    "set": _edit_set,
    "delete": _edit_delete,
    "empty": _edit_empty,
    "duplicate": _edit_duplicate,
    "nonfinite": _edit_nonfinite,
    "deep": _edit_deep,
    "node_cycle": _edit_node_cycle,
    "two_parents": _edit_two_parents,
    "scene": _edit_scene,
    "stride": _edit_stride,
    "count": _edit_count,
    "offsets": _edit_offsets,
    "types": _edit_types,
    "skin": _edit_skin,
    "mesh": _edit_mesh,
    "extensions": _edit_extensions,
    "image": _edit_image,
    "reference": _edit_reference,
    "transform": _edit_transform,
}


@st.composite
def json_edit_cases(draw, seeds: tuple[Seed, ...]) -> Case:
    seed = draw(st.sampled_from(seeds))
    fmt = draw(st.sampled_from(["glb", "glb", "glb", "gltf"]))
    doc = copy.deepcopy(seed.doc) if fmt == "glb" else to_gltf_doc(seed.doc, seed.blob)
    kind = draw(st.sampled_from(sorted(JSON_EDITS)))
    what = JSON_EDITS[kind](draw, doc)
    if what is None:  # not applicable to this seed: fall back to a random set
        kind, what = "set", _edit_set(draw, doc)
    data, suffix = encode(doc, seed.blob, fmt)
    return Case(seed.name, f"{kind}: {what}", data, suffix)


@st.composite
def byte_cases(draw, seeds: tuple[Seed, ...]) -> Case:
    seed = draw(st.sampled_from(seeds))
    data = bytearray(seed.data)
    kinds = ["truncate", "flip_json", "flip_bin", "flip_header"] + (["flip_image", "flip_image"] if seed.image_ranges else [])
    kind = draw(st.sampled_from(kinds))
    if kind == "truncate":
        n = draw(st.integers(0, len(data) - 1))
        return Case(seed.name, f"truncate to {n} of {len(data)} bytes", bytes(data[:n]))
    if kind == "flip_header":
        ranges = [(0, 20), (seed.bin_range[0] - 8, seed.bin_range[0])]
    elif kind == "flip_json":
        ranges = [seed.json_range]
    elif kind == "flip_bin":
        ranges = [seed.bin_range]
    else:
        ranges = seed.image_ranges
    lo, hi = draw(st.sampled_from(ranges))
    flips = []
    for _ in range(draw(st.integers(1, 4))):
        off = draw(st.integers(lo, hi - 1))
        mask = draw(st.sampled_from([0x01, 0x80, 0xFF, 0x20, 0x7F])) if draw(st.booleans()) else draw(st.integers(1, 255))
        data[off] ^= mask
        flips.append(f"{off}^{mask:#04x}")
    return Case(seed.name, f"{kind} at {', '.join(flips)}", bytes(data))


# ---------------------------------------------------------------- recipes
class RawToml(str):
    """Emitted verbatim by :func:`dump_toml`."""


_BARE = re.compile(r"^[A-Za-z0-9_-]+$")


def _toml_key(k) -> str:
    k = str(k)
    return k if _BARE.match(k) else json.dumps(k, ensure_ascii=False)


def toml_value(v) -> str:
    if isinstance(v, RawToml):
        return str(v)
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if v != v:
            return "nan"
        if v in (float("inf"), float("-inf")):
            return "inf" if v > 0 else "-inf"
        s = repr(v)
        return s if any(c in s for c in ".en") else s + ".0"
    if isinstance(v, str):
        return json.dumps(v, ensure_ascii=False)
    if isinstance(v, (datetime.date, datetime.datetime, datetime.time)):
        return v.isoformat()
    if isinstance(v, list):
        return "[" + ", ".join(toml_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{_toml_key(k)} = {toml_value(x)}" for k, x in v.items()) + "}"
    raise TypeError(type(v))


def dump_toml(doc: dict) -> bytes:
    """A TOML document of ``doc`` with every table inline (one ``key = value`` line per top-level key)."""
    return "".join(f"{_toml_key(k)} = {toml_value(v)}\n" for k, v in doc.items()).encode("utf-8")


RECIPE_SEED_FILES = [REPO / "recipes" / "realtime.toml", REPO / "recipes" / "makehuman.toml"]
SYNTH_RECIPE = """\
version = 1
input = "skinned.glb"
output = "out.glb"
seed = 3

[[steps]]
op = "weld"
select = ["Strip"]
tolerance = 1e-5

[[steps]]
op = "decimate"
select = ["role:hair", "Strip*"]
exclude = ["Eyes.*"]
ratio = 0.5

[[steps]]
op = "remove"
select = ["Nothing*"]

[budget]
preset = "vrchat-pc-good"
triangles = 70000
draw_calls = 3

[budget.parts.strip]
select = ["Strip"]
triangles = 200
allow_empty = true
"""


def recipe_seeds() -> tuple[tuple[str, str], ...]:
    out = [("synthetic", SYNTH_RECIPE)]
    out += [(p.stem, p.read_text()) for p in RECIPE_SEED_FILES if p.is_file()]
    return tuple(out)


TOML_BAD = [
    -1, 0, 1, 2**63 - 1, -(2**63), 10**18, 1.5, -0.5, 1e308, float("nan"), float("inf"), float("-inf"),
    "", "x", "nonexistent-preset", "../../../../etc/passwd", "/abs/out.glb", "out.txt", "[", "role:bogus", "re:(", "**",
    True, False, [], {}, [1, "a"], {"bogus": 1}, [[]], datetime.date(2020, 1, 1),
]  # fmt: skip


@st.composite
def recipe_cases(draw, seeds) -> Case:
    import tomllib

    name, text = draw(st.sampled_from(seeds))
    kind = draw(st.sampled_from(["truncate", "flip", "line", "set", "set", "set", "delete", "unknown_key", "op", "deep", "selector", "list_item"]))
    data = bytearray(text.encode("utf-8"))
    if kind == "truncate":
        n = draw(st.integers(0, len(data) - 1))
        return Case(name, f"truncate to {n} bytes", bytes(data[:n]), ".toml")
    if kind == "flip":
        flips = []
        for _ in range(draw(st.integers(1, 3))):
            off = draw(st.integers(0, len(data) - 1))
            mask = draw(st.sampled_from([0x80, 0xFF, 0x01, 0x20])) if draw(st.booleans()) else draw(st.integers(1, 255))
            data[off] ^= mask
            flips.append(f"{off}^{mask:#04x}")
        return Case(name, f"flip bytes {', '.join(flips)}", bytes(data), ".toml")
    if kind == "line":
        lines = text.splitlines(keepends=True)
        i = draw(st.integers(0, len(lines) - 1))
        if draw(st.booleans()):
            del lines[i]
            return Case(name, f"delete line {i + 1}", "".join(lines).encode(), ".toml")
        lines.insert(i, lines[i])
        return Case(name, f"duplicate line {i + 1}", "".join(lines).encode(), ".toml")
    doc = tomllib.loads(text)
    ps = paths(doc)
    if kind == "set":
        p = draw(st.sampled_from(ps))
        v = draw(st.one_of(st.sampled_from(TOML_BAD), st.integers(-(2**63), 2**63 - 1), st.floats(), st.text(max_size=20)))
        put(doc, p, v)
        what = f"set {fmt_path(p)} = {_short(v)}"
    elif kind == "delete":
        p = draw(st.sampled_from(ps))
        del get(doc, p[:-1])[p[-1]]
        what = f"delete {fmt_path(p)}"
    elif kind == "unknown_key":
        ds = [()] + [p for p in ps if isinstance(get(doc, p), dict)]
        p = draw(st.sampled_from(ds))
        get(doc, p)[draw(st.sampled_from(["bogus", "ratoi", "Select", "op", "version"]))] = 1
        what = f"add a key to {fmt_path(p)}"
    elif kind == "op":
        steps = doc.get("steps") or [{}]
        i = draw(st.integers(0, len(steps) - 1))
        v = draw(st.sampled_from(["decimat", "", "merge", "cards", "fit_budget", "remove", "weld", "__import__", 1]))
        if not doc.get("steps"):
            doc["steps"] = steps
        steps[i]["op"] = v
        what = f"steps[{i}].op = {v!r}"
    elif kind == "deep":
        p = draw(st.sampled_from(ps))
        depth = draw(st.sampled_from([500, 1001, 5000, 50_000]))
        put(doc, p, RawToml("[" * depth + "]" * depth))
        what = f"nest {fmt_path(p)} {depth} arrays deep"
    elif kind == "selector":
        sel = [p for p in ps if p[-1] in ("select", "exclude") or (len(p) > 1 and p[-2] in ("select", "exclude"))]
        p = draw(st.sampled_from(sel or ps))
        v = draw(st.sampled_from(["[", "role:bogus", "re:(", "", "**", "a[b", "role:", "\x00", ["["], []]))
        put(doc, p, v)
        what = f"set {fmt_path(p)} = {v!r}"
    else:
        ls = [p for p in ps if isinstance(get(doc, p), list)]
        p = draw(st.sampled_from(ls))
        get(doc, p).append(draw(st.sampled_from(TOML_BAD)))
        what = f"append to {fmt_path(p)}"
    return Case(name, f"{kind}: {what}", dump_toml(doc), ".toml")
