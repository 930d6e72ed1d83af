"""Assemble parts, skeleton, weights, morphs and materials into one :class:`Asset`."""

from __future__ import annotations

import numpy as np

from pipeline.gltf.asset import Asset, Image, Material, Mesh, Node, Primitive, Sampler, Skin, Texture, TextureRef
from pipeline.reference import body, face, hair, hands, mouth, textures
from pipeline.reference import weights as W
from pipeline.reference.geometry import Part, vertex_normals
from pipeline.reference.skeleton import FINGERS, HEAD_ORIGIN, SEGMENTS, bone_index, build_bones, hand_frame

SEED = 20150701
BUDGET = {"Eyelashes": 17356, "Teeth+Tongue": 8929, "Hair": 8088, "Head": 6180, "Sweater": 8300, "Hand.L": 3922, "Hand.R": 3922}
"""Triangle counts of the paper's offline avatar (Table 1) that the parts aim at."""
BODY_TRIS = 2600

MATERIALS = {
    # name: (texture builder, alpha mode, double sided, roughness)
    "skin": (textures.skin_atlas, "OPAQUE", False, 0.62),
    "body": (textures.body_texture, "OPAQUE", False, 0.85),
    "sweater": (textures.knit_texture, "OPAQUE", False, 0.95),
    "hair": (textures.hair_texture, "MASK", True, 0.55),
    "eye": (textures.eye_texture, "OPAQUE", False, 0.15),
    "lash": (textures.lash_texture, "OPAQUE", False, 0.6),
    "brow": (textures.brow_texture, "MASK", False, 0.7),
    "teeth": (textures.teeth_texture, "OPAQUE", False, 0.3),
    "tongue": (textures.tongue_texture, "OPAQUE", False, 0.45),
}


def build_parts(bones):
    bi = bone_index(bones)
    seg = {bi[b.name]: (b.head, b.tail) for b in bones}
    rng = np.random.default_rng(SEED)
    parts: list[Part] = []

    head = face.build_head(BUDGET["Head"])
    q = head.positions - HEAD_ORIGIN
    Wd, jids = W.chain_dense(head.positions, {bi[n]: seg[bi[n]] for n in ("upperChest", "neck", "head")}, [([bi["upperChest"], bi["neck"], bi["head"]], None)])
    jw = face.jaw_weight(q)[:, None]
    Wd = np.concatenate([Wd * (1 - jw), jw], axis=1)
    head.joints, head.weights = W.top_k(Wd, np.concatenate([jids, [bi["jaw"]]]))
    head.morphs = face.face_morphs(q)
    parts.append(head)

    eyes = face.build_eyes()
    left = eyes.positions[:, 0] > 0
    eyes.joints, eyes.weights = W.rigid(len(left), bi["rightEye"])
    eyes.joints[left, 0] = bi["leftEye"]
    parts.append(eyes)

    lashes = face.build_lashes(np.random.default_rng(SEED + 1))
    lashes.joints, lashes.weights = W.rigid(len(lashes.positions), bi["head"])
    parts.append(lashes)

    brows = face.build_brows()
    brows.joints, brows.weights = W.rigid(len(brows.positions), bi["head"])
    parts.append(brows)

    teeth, jaw_mask, tongue = mouth.build_teeth_and_tongue()
    teeth.joints, teeth.weights = W.rigid(len(jaw_mask), bi["head"])
    teeth.joints[jaw_mask, 0] = bi["jaw"]
    tongue.joints, tongue.weights = W.rigid(len(tongue.positions), bi["jaw"])
    parts += [teeth, tongue]

    hr = hair.build_hair(np.random.default_rng(SEED + 2))
    hr.joints, hr.weights = W.rigid(len(hr.positions), bi["head"])
    parts.append(hr)

    bd, regions = body.build_body(BODY_TRIS)
    spine = ["hips", "spine", "chest", "upperChest", "neck", "head"]
    chains = [([bi[n] for n in spine], regions["spine"])]
    for tag in ("left", "right"):
        chains.append(([bi[f"{tag}{n}"] for n in ("UpperLeg", "LowerLeg", "Foot", "Toes")], regions[f"{tag}Leg"]))
    used = {j for js, _ in chains for j in js}
    bd.joints, bd.weights = W.chain_weights(bd.positions, {j: seg[j] for j in used}, chains, region_sigma=0.02)
    parts.append(bd)

    named = {b.name: b for b in bones}
    sw, regions = body.build_sweater(BUDGET["Sweater"], named)
    chains = [([bi[n] for n in spine[:4]], regions["spine"])]
    for tag in ("left", "right"):
        chains.append(([bi[f"{tag}{n}"] for n in ("Shoulder", "UpperArm", "LowerArm", "Hand")], regions[f"{tag}Arm"]))
    used = {j for js, _ in chains for j in js}
    sw.joints, sw.weights = W.chain_weights(sw.positions, {j: seg[j] for j in used}, chains, region_sigma=0.02)
    parts.append(sw)

    frames = {1.0: hand_frame(1.0), -1.0: hand_frame(-1.0)}
    wrists = {1.0: named["leftHand"].head, -1.0: named["rightHand"].head}
    for (hp, reg), tag in zip(hands.build_hands(BUDGET["Hand.L"], frames, wrists), ("left", "right")):
        chains = [([bi[f"{tag}LowerArm"], bi[f"{tag}Hand"]], reg["palm"])]
        for fn in FINGERS:
            chains.append(([bi[f"{tag}Hand"]] + [bi[f"{tag}{fn}{s}"] for s in SEGMENTS], reg[fn]))
        used = {j for js, _ in chains for j in js}
        groups = ["palm"] + ["finger"] * len(FINGERS)
        hp.joints, hp.weights = W.chain_weights(hp.positions, {j: seg[j] for j in used}, chains, region_sigma=0.006, groups=groups, group_sigma={"finger": 0.002})
        parts.append(hp)
    _ = rng
    for p in parts:
        if p.normals is None:
            p.normals = vertex_normals(p.positions, p.faces)
    return parts


def build_asset(parts: list[Part], bones) -> Asset:
    asset = Asset()
    asset.asset_info = {"version": "2.0", "copyright": "CC0 (generated by avatar-pipeline make-reference)"}
    rng = np.random.default_rng(SEED + 3)
    mat_index = {}
    asset.samplers.append(Sampler(mag_filter=9729, min_filter=9987, wrap_s=10497, wrap_t=10497, name="repeat"))
    for name, (make, alpha, two_sided, rough) in MATERIALS.items():
        png = make(rng)
        asset.images.append(Image(data=png, mime_type="image/png", name=f"{name}_basecolor"))
        asset.textures.append(Texture(source=len(asset.images) - 1, sampler=0, name=f"{name}_basecolor"))
        asset.materials.append(
            Material(
                name=name,
                base_color_texture=TextureRef(len(asset.textures) - 1),
                metallic_factor=0.0,
                roughness_factor=rough,
                alpha_mode=alpha,
                alpha_cutoff=0.5,
                double_sided=two_sided,
            )
        )
        mat_index[name] = len(asset.materials) - 1
    root = Node(name="ReferenceAvatar")
    asset.nodes.append(root)
    bi = bone_index(bones)
    first = len(asset.nodes)
    for b in bones:
        parent = bones[bi[b.parent]].head if b.parent else np.zeros(3)
        asset.nodes.append(Node(name=b.name, translation=tuple(float(x) for x in (b.head - parent))))
    for b in bones:
        if b.parent:
            asset.nodes[first + bi[b.parent]].children.append(first + bi[b.name])
    root.children.append(first + bi["hips"])
    joints = [first + i for i in range(len(bones))]
    ibm = np.tile(np.eye(4), (len(bones), 1, 1))
    for i, b in enumerate(bones):
        ibm[i, :3, 3] = -b.head.astype(np.float32).astype(np.float64)
    asset.skins.append(Skin(joints=joints, inverse_bind_matrices=ibm, skeleton=first + bi["hips"], name="Armature"))
    for p in parts:
        attrs = {
            "POSITION": p.positions.astype(np.float32),
            "NORMAL": p.normals.astype(np.float32),
            "TEXCOORD_0": p.uv.astype(np.float32),
            "JOINTS_0": p.joints.astype(np.uint16),
            "WEIGHTS_0": p.weights.astype(np.float32),
        }
        targets, names = [], None
        if p.morphs:
            names = list(face.MORPHS)
            targets = [{"POSITION": p.morphs[k].astype(np.float32)} for k in names]
        prim = Primitive(attributes=attrs, indices=p.faces.astype(np.uint32).ravel(), material=mat_index[p.material], targets=targets)
        asset.meshes.append(Mesh(name=p.name, primitives=[prim], target_names=names, weights=[0.0] * len(names) if names else None))
        asset.nodes.append(Node(name=p.name, mesh=len(asset.meshes) - 1, skin=0))
        root.children.append(len(asset.nodes) - 1)
    asset.scenes = [{"name": "Scene", "nodes": [0]}]
    asset.scene = 0
    asset.extras = {"generator": "pipeline.reference", "pose": "A-pose, upper arms 45 deg below horizontal", "seed": SEED}
    return asset


def build_reference() -> Asset:
    """The whole reference avatar (deterministic)."""
    bones = build_bones()
    return build_asset(build_parts(bones), bones)
