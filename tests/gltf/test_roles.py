"""Part roles: exporters' naming conventions, geometry for unnamed parts, role: selectors."""

import json

import pytest

from pipeline.cli import main
from pipeline.errors import InputError
from pipeline.gltf import io
from pipeline.gltf.roles import role_of_name, roles
from pipeline.gltf.select import select

# Names as the exporters write them (meshes, nodes or materials) and the role each means.
EXPORTER_NAMES = {
    # MakeHuman (Blender exporter)
    "Eyelashes.eyelashes01": "eyelashes", "Eyebrows.eyebrow001": "eyebrows", "Eyes.high-poly": "eyes",
    "Eyes.cornea": "eyes", "Teeth.teeth_base": "teeth", "Tongue.tongue01": "tongue", "Hair.ponytail01": "hair",
    "Clothes.female_casualsuit01": "clothing", "Shoes.shoes02": "clothing", "Body": "body",
    # Ready Player Me
    "Wolf3D_Head": "head", "Wolf3D_Teeth": "teeth", "Wolf3D_Hair": "hair", "Wolf3D_Body": "body",
    "Wolf3D_Outfit_Top": "clothing", "Wolf3D_Outfit_Bottom": "clothing", "Wolf3D_Outfit_Footwear": "clothing",
    "Wolf3D_Glasses": "accessory", "Wolf3D_Headwear": "accessory", "Wolf3D_Beard": "hair", "EyeLeft": "eyes",
    "EyeRight": "eyes",
    # VRoid Studio (material names of the Face, Body and Hair meshes)
    "N00_000_00_FaceEyelash_00_FACE (Instance)": "eyelashes", "N00_000_00_FaceEyeline_00_FACE": "eyelashes",
    "N00_000_00_FaceBrow_00_FACE": "eyebrows", "N00_000_00_EyeIris_00_EYE": "eyes", "N00_000_00_EyeWhite_00_EYE": "eyes",
    "N00_000_00_EyeHighlight_00_EYE": "eyes", "N00_000_00_FaceMouth_00_FACE": "teeth", "N00_000_00_Face_00_SKIN": "head",
    "N00_000_00_Body_00_SKIN": "body", "N00_001_01_Bottoms_01_CLOTH": "clothing", "N00_002_03_Tops_01_CLOTH": "clothing",
    "N00_000_00_HairBack_00_HAIR": "hair", "N00_000_Hair_00_HAIR_01": "hair", "N00_010_01_Onepiece_00_CLOTH": "clothing",
    # Mixamo
    "Beta_Surface": "body", "Beta_Joints": "body", "Alpha_Surface": "body", "Ch03_Body": "body", "Eyelashes": "eyelashes",
    "Tops": "clothing", "Bottoms": "clothing", "Moustache": "hair",
    # Character Creator / iClone (meshes and CC_Base_Body's materials)
    "CC_Base_Body": "body", "CC_Base_Eye": "eyes", "CC_Base_EyeOcclusion": "eyes", "CC_Base_TearLine": "eyes",
    "CC_Base_Teeth": "teeth", "CC_Base_Tongue": "tongue", "Std_Skin_Head": "head", "Std_Skin_Body": "body",
    "Std_Skin_Arm": "body", "Std_Nails": "body", "Std_Eyelash": "eyelashes", "Std_Upper_Teeth": "teeth",
    # MetaHuman (LOD0 meshes)
    "head_lod0_mesh": "head", "teeth_lod0_mesh": "teeth", "eyeLeft_lod0_mesh": "eyes", "eyeshell_lod0_mesh": "eyes",
    "eyelashes_lod0_mesh": "eyelashes", "eyeEdge_lod0_mesh": "eyes", "cartilage_lod0_mesh": "head",
    "saliva_lod0_mesh": "teeth", "f_med_nrw_body_lod0_mesh": "body",
    # compounds that must not fall to their first word
    "EyeWear": "accessory", "HairClip_L": "accessory", "Headphones": "accessory",
}


@pytest.mark.parametrize("name", sorted(EXPORTER_NAMES))
def test_exporter_names(name):
    hit = role_of_name(name)
    assert hit is not None and hit[0] == EXPORTER_NAMES[name], (name, hit)


@pytest.mark.parametrize("name", ["Object_12", "mesh0", "Cube.001", "Wolf3D_Avatar", "Armature", "polySurface5"])
def test_names_that_say_nothing(name):
    assert role_of_name(name) is None


def _anonymised(path):
    """The avatar with every mesh, mesh-node and material name removed: only geometry is left."""
    a = io.load(path)
    for m in a.meshes:
        m.name = None
    for n in a.nodes:
        if n.mesh is not None:
            n.name = None
    for m in a.materials:
        m.name = None
    return a


REFERENCE_ROLES = {
    "Head": "head", "Eyes": "eyes", "Eyelashes": "eyelashes", "Eyebrows": "eyebrows", "Teeth": "teeth", "Tongue": "tongue",
    "Hair": "hair", "Body": "body", "Sweater": "clothing", "Hand.L": "body", "Hand.R": "body",
}
MAKEHUMAN_ROLES = {
    "Body": "body", "Eyes.high-poly": "eyes", "Eyes.cornea": "eyes", "Eyebrows.eyebrow001": "eyebrows",
    "Eyelashes.eyelashes01": "eyelashes", "Teeth.teeth_base": "teeth", "Tongue.tongue01": "tongue",
    "Hair.ponytail01": "hair", "Clothes.female_casualsuit01": "clothing", "Shoes.shoes02": "clothing",
}


@pytest.mark.parametrize("which", ["reference", "makehuman"])
def test_roles_by_name_and_by_geometry_alone(which, reference_path, makehuman_path):
    path, expected = (reference_path, REFERENCE_ROLES) if which == "reference" else (makehuman_path, MAKEHUMAN_ROLES)
    named = io.load(path)
    by_name = {sm.name: roles(named)[sm.key] for sm in named.submeshes()}
    assert {k: r.role for k, r in by_name.items()} == expected
    assert all(r.by.startswith(("name:", "material:")) for r in by_name.values())
    anon = _anonymised(path)
    names = {sm.key: sm.name for sm in named.submeshes()}
    by_geometry = {names[k]: r for k, r in roles(anon).items()}
    assert {k: r.role for k, r in by_geometry.items()} == expected
    assert all(r.by.startswith("geometry:") for r in by_geometry.values())


def test_role_selectors(reference_path):
    a = io.load(reference_path)
    assert [s.name for s in select(a, ["role:body"])] == ["Body", "Hand.L", "Hand.R"]
    assert [s.name for s in select(a, ["role:hair", "role:eyelashes"])] == ["Eyelashes", "Hair"]
    assert [s.name for s in select(a, ["role:body"], ["Hand.*"])] == ["Body"]
    with pytest.raises(InputError, match=r"unknown role 'lashes'.*did you mean role:eyelashes"):
        select(a, ["role:lashes"])
    with pytest.raises(InputError, match="roles present: body, clothing, eyebrows, eyelashes, eyes, hair, head, teeth, tongue"):
        select(a, ["role:accessory"])


def test_extras_role_wins(reference_path):
    a = io.load(reference_path)
    sm = next(s for s in a.submeshes() if s.name == "Sweater")
    a.primitive(sm).extras["role"] = "accessory"
    assert roles(a)[sm.key].role == "accessory" and roles(a)[sm.key].by == "extras"
    a.primitive(sm).extras["role"] = "not-a-role"  # ignored, not trusted
    assert roles(a)[sm.key].role == "clothing"


def test_inspect_roles_json(makehuman_path, capsys):
    assert main(["inspect", str(makehuman_path), "--roles", "--json"]) == 0
    rows = json.loads(capsys.readouterr().out)["meshes"]
    assert {r["name"]: r["role"] for r in rows} == MAKEHUMAN_ROLES
    assert all(r["role_by"] for r in rows)
    assert main(["inspect", str(makehuman_path), "--json"]) == 0
    assert "role" not in json.loads(capsys.readouterr().out)["meshes"][0]
    assert main(["inspect", str(makehuman_path), "--roles"]) == 0
    assert "name: ponytail" in capsys.readouterr().out
