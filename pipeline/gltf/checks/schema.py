"""Shape checks: JSON depth, types and ranges of the properties the tool reads, indices.

Why not the JSON schema: the tool reads a known subset of properties and must be sure
of each before it sizes an allocation or follows an index; the table below states that
subset once (kind, range) and the code walks it.  Values are checked where they are
read by :mod:`pipeline.gltf.reader`; properties the tool only carries are left to the
writer, which writes them back unchanged.
"""

from __future__ import annotations

import math
import re
from collections.abc import Iterator

from pipeline.gltf import extensions
from pipeline.gltf.checks.doc import MAX_JSON_DEPTH, Doc

COMPONENT_TYPES = {5120, 5121, 5122, 5123, 5125, 5126}
ACCESSOR_TYPES = {"SCALAR", "VEC2", "VEC3", "VEC4", "MAT2", "MAT3", "MAT4"}
VERSION = re.compile(r"^[0-9]+\.[0-9]+$")
TOP_LEVEL_ARRAYS = (
    "accessors", "animations", "buffers", "bufferViews", "cameras", "images", "materials",
    "meshes", "nodes", "samplers", "scenes", "skins", "textures",
)

# property -> kind, per top-level array; kinds: "uint" (>= 0), "pos" (>= 1), "bool", "str",
# ("enum", values), ("nums", length or None (any, at least one), lo, hi), "list", "items"
# (a list of at least one), "dict"; every object may also have a string "name"
FIELDS = {
    "buffers": {"byteLength": "pos", "uri": "str"},
    "bufferViews": {"byteOffset": "uint", "byteLength": "pos", "byteStride": ("enum", set(range(4, 253, 4))), "target": ("enum", {34962, 34963})},
    "accessors": {
        "byteOffset": "uint", "count": "pos", "componentType": ("enum", COMPONENT_TYPES), "type": ("enum", ACCESSOR_TYPES),
        "normalized": "bool", "min": ("nums", None, None, None), "max": ("nums", None, None, None), "sparse": "dict",
    },
    "images": {"uri": "str", "mimeType": "str"},
    "samplers": {
        "magFilter": ("enum", {9728, 9729}), "minFilter": ("enum", {9728, 9729, 9984, 9985, 9986, 9987}),
        "wrapS": ("enum", {33071, 33648, 10497}), "wrapT": ("enum", {33071, 33648, 10497}),
    },
    "nodes": {
        "children": "items", "matrix": ("nums", 16, None, None), "translation": ("nums", 3, None, None),
        "rotation": ("nums", 4, -1, 1), "scale": ("nums", 3, None, None), "weights": ("nums", None, None, None),
    },
    "meshes": {"primitives": "items", "weights": ("nums", None, None, None)},
    "skins": {"joints": "items"},
    "materials": {
        "alphaMode": ("enum", {"OPAQUE", "MASK", "BLEND"}), "alphaCutoff": ("nums", 0, 0, None), "doubleSided": "bool",
        "emissiveFactor": ("nums", 3, 0, 1), "pbrMetallicRoughness": "dict",
        "normalTexture": "dict", "occlusionTexture": "dict", "emissiveTexture": "dict",
    },
    "cameras": {"type": ("enum", {"perspective", "orthographic"})},
    "scenes": {"nodes": "items"},
    "textures": {},
    "animations": {"channels": "items", "samplers": "items"},
}
MUST_BE_REQUIRED = {"KHR_mesh_quantization"}  # no reader can ignore it
# where the objects of extensions the validator knows may sit (owner kinds, see _owner)
EXTENSION_PLACES = {
    "KHR_mesh_quantization": set(),
    "KHR_texture_transform": {"textureInfo"},
    "KHR_materials_": {"material"},
    "KHR_texture_basisu": {"texture"},
    "EXT_texture_webp": {"texture"},
    "KHR_draco_mesh_compression": {"primitive"},
    "EXT_meshopt_compression": {"bufferView", "buffer"},
    "KHR_meshopt_compression": {"bufferView", "buffer"},
    "KHR_lights_punctual": {"document", "node"},
    "KHR_materials_variants": {"document", "primitive"},
}
REQUIRED = {
    "buffers": ("byteLength",),
    "bufferViews": ("buffer", "byteLength"),
    "accessors": ("componentType", "count", "type"),
    "meshes": ("primitives",),
    "skins": ("joints",),
    "animations": ("channels", "samplers"),
    "cameras": ("type",),
}
# (array, path to an index inside each element, array it indexes); "x[]" walks a list,
# "x{}" the values of an object
REFERENCES = (
    ("nodes", "children[]", "nodes"), ("nodes", "mesh", "meshes"), ("nodes", "skin", "skins"), ("nodes", "camera", "cameras"),
    ("scenes", "nodes[]", "nodes"),
    ("skins", "joints[]", "nodes"), ("skins", "skeleton", "nodes"), ("skins", "inverseBindMatrices", "accessors"),
    ("bufferViews", "buffer", "buffers"),
    ("accessors", "bufferView", "bufferViews"),
    ("accessors", "sparse.indices.bufferView", "bufferViews"), ("accessors", "sparse.values.bufferView", "bufferViews"),
    ("images", "bufferView", "bufferViews"),
    ("textures", "source", "images"), ("textures", "sampler", "samplers"), ("textures", "extensions.EXT_texture_webp.source", "images"),
    ("textures", "extensions.KHR_texture_basisu.source", "images"),
    ("meshes", "primitives[].indices", "accessors"), ("meshes", "primitives[].material", "materials"),
    ("meshes", "primitives[].attributes{}", "accessors"), ("meshes", "primitives[].targets[]{}", "accessors"),
    ("animations", "samplers[].input", "accessors"), ("animations", "samplers[].output", "accessors"),
    ("animations", "channels[].target.node", "nodes"),
)


def check(d: Doc) -> None:
    """Depth, asset version, top-level types, property kinds, references, extensions."""
    _depth(d)
    info = d.doc.get("asset")
    if not isinstance(info, dict) or "version" not in info:
        raise d.err("asset", "UNDEFINED_PROPERTY", "property 'asset.version' must be defined")
    for key in ("version", "minVersion"):
        if key in info and not (isinstance(info[key], str) and VERSION.match(info[key])):
            raise d.err(f"asset.{key}", "PATTERN_MISMATCH", f"{_short(info[key])} is not a version like '2.0'")
    if not info["version"].startswith("2."):
        raise d.err("asset.version", "UNKNOWN_ASSET_MAJOR_VERSION", f"version {info['version']!r} is not glTF 2.x")
    if "minVersion" in info and tuple(map(int, info["minVersion"].split("."))) > tuple(map(int, info["version"].split("."))):
        raise d.err("asset.minVersion", "ASSET_MIN_VERSION_GREATER_THAN_VERSION", f"minVersion {info['minVersion']} is greater than version {info['version']}")
    for key in ("generator", "copyright"):
        if key in info:
            check_kind(d, info[key], "str", f"asset.{key}")
    for name in TOP_LEVEL_ARRAYS:
        if name in d.doc:
            check_kind(d, d.doc[name], "items", name)
            _objects(d, d.doc[name], name)
    for name, fields in FIELDS.items():
        for i, obj in enumerate(d.array(name)):
            place = f"{name}[{i}]"
            for key in REQUIRED.get(name, ()):
                if key not in obj:
                    raise d.err(place, "UNDEFINED_PROPERTY", f"property {key!r} must be defined")
            for key, kind in (("name", "str"), *fields.items()):
                if key in obj:
                    check_kind(d, obj[key], kind, f"{place}.{key}")
    if "scene" in d.doc:
        index(d, d.doc["scene"], "scenes", "scene")
    for array, spec, target in REFERENCES:
        for i, obj in enumerate(d.array(array)):
            for place, value in _follow(d, obj, spec.split("."), f"{array}[{i}]"):
                index(d, value, target, place)
    _extensions(d)


def check_kind(d: Doc, v, kind, place: str) -> None:
    """``v`` is of ``kind`` (see ``FIELDS``) or an error names ``place``."""
    if kind in ("uint", "pos"):
        if not _is_int(v):
            raise d.err(place, "TYPE_MISMATCH", f"{v!r} is not an integer")
        if v < (1 if kind == "pos" else 0):
            raise d.err(place, "VALUE_NOT_IN_RANGE", f"value {v} is out of range")
    elif kind in ("bool", "str", "list", "items", "dict"):
        want = {"bool": bool, "str": str, "list": list, "items": list, "dict": dict}[kind]
        if not isinstance(v, want):
            raise d.err(place, "TYPE_MISMATCH", f"{_short(v)} is not a {'list' if kind == 'items' else kind}")
        if kind == "items" and not v:
            raise d.err(place, "EMPTY_ENTITY", "an empty array is not allowed here")
    elif kind[0] == "enum":
        if isinstance(v, bool) or v not in kind[1]:
            raise d.err(place, "VALUE_NOT_IN_LIST", f"invalid value {_short(v)}")
    else:
        _numbers(d, v, kind, place)


def _numbers(d: Doc, v, kind, place: str) -> None:
    _, length, lo, hi = kind
    values = [v] if length == 0 else v
    if length != 0 and not isinstance(v, list):
        raise d.err(place, "TYPE_MISMATCH", f"{_short(v)} is not an array of numbers")
    if length is None and not v:
        raise d.err(place, "EMPTY_ENTITY", "an empty array is not allowed here")
    if length and len(values) != length:
        raise d.err(place, "ARRAY_LENGTH_NOT_IN_LIST", f"invalid array length {len(values)}, expected {length}")
    for k, x in enumerate(values):
        if isinstance(x, bool) or not isinstance(x, (int, float)) or not math.isfinite(x):
            raise d.err(place if length == 0 else f"{place}[{k}]", "TYPE_MISMATCH", f"{_short(x)} is not a finite number")
        if (lo is not None and x < lo) or (hi is not None and x > hi):
            raise d.err(place if length == 0 else f"{place}[{k}]", "VALUE_NOT_IN_RANGE", f"value {x} is out of range")


def index(d: Doc, v, target: str, place: str) -> int:
    """``v`` is a valid index into top-level array ``target``."""
    if not _is_int(v):
        raise d.err(place, "TYPE_MISMATCH", f"{_short(v)} is not an index")
    if v < 0:
        raise d.err(place, "INVALID_INDEX", f"index {v} must be a non-negative integer")
    if v >= d.count(target):
        raise d.err(place, "UNRESOLVED_REFERENCE", f"{target}[{v}] does not exist ({d.count(target)} {target})")
    return v


def _follow(d: Doc, obj, tokens: list[str], place: str) -> Iterator[tuple[str, object]]:
    """Values at a ``REFERENCES`` path below ``obj``, with their places."""
    if not tokens:
        yield place, obj
        return
    token, rest = tokens[0], tokens[1:]
    key = token.rstrip("[]{}")
    if not isinstance(obj, dict) or key not in obj or obj[key] is None:
        return
    value, here = obj[key], f"{place}.{key}"
    if token.endswith("[]{}"):
        for i, item in enumerate(_objects(d, value, here)):
            for k, v in item.items():
                yield f"{here}[{i}].{k}", v
    elif token.endswith("[]"):
        if not isinstance(value, list):
            raise d.err(here, "TYPE_MISMATCH", f"{_short(value)} is not an array")
        for i, item in enumerate(value):
            yield from _follow(d, item, rest, f"{here}[{i}]")
    elif token.endswith("{}"):
        if not isinstance(value, dict):
            raise d.err(here, "TYPE_MISMATCH", f"{_short(value)} is not an object")
        for k, v in value.items():
            yield f"{here}.{k}", v
    else:
        yield from _follow(d, value, rest, here)


def _objects(d: Doc, value, place: str) -> list:
    if not isinstance(value, list):
        raise d.err(place, "TYPE_MISMATCH", f"{_short(value)} is not an array")
    for i, item in enumerate(value):
        if not isinstance(item, dict):
            raise d.err(f"{place}[{i}]", "ARRAY_TYPE_MISMATCH", f"{_short(item)} is not an object")
    return value


def _extensions(d: Doc) -> None:
    """Refused codecs stop here; required extensions must be declared used and known to the tool."""
    used = d.doc.get("extensionsUsed", [])
    required = d.doc.get("extensionsRequired", [])
    for key, names in (("extensionsUsed", used), ("extensionsRequired", required)):
        if not isinstance(names, list) or not all(isinstance(n, str) for n in names):
            raise d.err(key, "TYPE_MISMATCH", "must be an array of extension names")
        if key in d.doc and not names:
            raise d.err(key, "EMPTY_ENTITY", "an empty array is not allowed here")
        if len(set(names)) != len(names):
            raise d.err(key, "DUPLICATE_ELEMENTS", "an extension is listed twice")
    bad = extensions.refused(used + required)
    if bad:
        raise d.err("extensionsUsed", "AVATAR_UNSUPPORTED_EXTENSION", f"{bad[1]} ({bad[0]}) is not supported; re-encode the file without it first (e.g. `gltf-transform png in.glb out.glb` for textures)")
    for name in set(used) & MUST_BE_REQUIRED - set(required):
        raise d.err("extensionsRequired", "NON_REQUIRED_EXTENSION", f"extension {name!r} cannot be optional")
    for name in required:
        if name not in used:
            raise d.err("extensionsRequired", "UNUSED_EXTENSION_REQUIRED", f"extension {name!r} is required but not in extensionsUsed")
        if extensions.lookup(name) is None:
            raise d.err("extensionsRequired", "AVATAR_UNSUPPORTED_REQUIRED_EXTENSION", f"the file requires {name!r}, which avatar-pipeline cannot read; it cannot be processed faithfully")


def _depth(d: Doc) -> None:
    """Refuse JSON nested deeper than ``MAX_JSON_DEPTH`` (iteratively: no recursion).

    The same walk checks every ``extensions`` and ``extras`` is an object (the model keeps
    them as dicts) and that each extension object is declared and sits where it may.
    Application data inside ``extras`` is only measured for depth.
    """
    used = set(d.doc.get("extensionsUsed", [])) if isinstance(d.doc.get("extensionsUsed"), list) else set()
    stack = [(d.doc, 1, "", False)]
    while stack:
        obj, depth, place, in_extras = stack.pop()
        if depth > MAX_JSON_DEPTH:
            raise d.err(place.lstrip(".") or "JSON", "AVATAR_JSON_TOO_DEEP", f"JSON nested deeper than {MAX_JSON_DEPTH} levels")
        if isinstance(obj, dict) and not in_extras:
            _extension_objects(d, obj, place, used)
        items = obj.items() if isinstance(obj, dict) else enumerate(obj)
        stack.extend(
            (c, depth + 1, f"{place}.{k}" if isinstance(k, str) else f"{place}[{k}]", in_extras or k == "extras")
            for k, c in items
            if isinstance(c, (dict, list))
        )


def _extension_objects(d: Doc, obj: dict, place: str, used: set) -> None:
    for key in ("extras", "extensions"):
        if not isinstance(obj.get(key, {}), dict):
            raise d.err(f"{place}.{key}".lstrip("."), "TYPE_MISMATCH", f"{_short(obj[key])} is not an object (the tool keeps {key} as objects)")
    for name in obj.get("extensions", {}):
        where = f"{place}.extensions.{name}".lstrip(".")
        if name not in used:
            bad = extensions.refused([name])
            what = f"; it marks {bad[1]} data, which the tool cannot read" if bad else ""
            raise d.err(where, "UNDECLARED_EXTENSION", f"extension {name!r} is not declared in extensionsUsed{what}")
        allowed = EXTENSION_PLACES.get(name)
        if allowed is None:
            allowed = next((v for k, v in EXTENSION_PLACES.items() if k.endswith("_") and name.startswith(k)), None)
        if allowed is not None and _owner(place) not in allowed:
            raise d.err(where, "UNEXPECTED_EXTENSION_OBJECT", f"{name} cannot sit on this object")


def _owner(place: str) -> str:
    """Kind of the object at ``place`` (``.materials[0]`` -> ``material``) for extension placement."""
    if not place:
        return "document"
    top = re.fullmatch(r"\.(\w+)\[\d+\]", place)
    if top:
        return top.group(1)[:-1] if top.group(1) != "meshes" else "mesh"
    if re.search(r"\.primitives\[\d+\]$", place):
        return "primitive"
    return "textureInfo" if place.endswith("Texture") else "other"


def _is_int(v) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


def _short(v) -> str:
    text = repr(v)
    return text if len(text) <= 40 else text[:37] + "..."
