"""remove: only the selected mesh instance goes, and what it alone used is pruned."""

import numpy as np

from pipeline.gltf.asset import Image, Node, Texture, TextureRef
from pipeline.gltf.select import select
from pipeline.ops import remove
from pipeline.texture.images import encode_png
from tests.builders import box_asset


def test_remove_shared_mesh_instance_only():
    a = box_asset(n_boxes=1)
    a.nodes.append(Node(name="Copy", mesh=0, translation=(5, 0, 0)))
    a.scenes[0]["nodes"].append(1)
    targets = select(a, ["Copy"])
    assert len(targets) == 1
    remove.run(a, targets, remove.Options(op="remove"), None)
    assert [s.node_path for s in a.submeshes()] == ["Box"]
    assert a.nodes[0].mesh is not None and a.meshes[a.nodes[0].mesh].primitives


def test_remove_prunes_material_texture_and_image_it_alone_used():
    a = box_asset(n_boxes=2)
    a.images = [Image(encode_png(np.ones((2, 2, 4), np.float32)))]
    a.textures = [Texture(source=0)]
    a.materials[1].base_color_texture = TextureRef(index=0)
    metrics = remove.run(a, select(a, ["Box1"]), remove.Options(op="remove"), None)
    assert metrics["removed"] == ["Box1"]
    assert metrics["pruned"]["materials"] == 1 and metrics["pruned"]["textures"] == 1 and metrics["pruned"]["images"] == 1
    assert [s.name for s in a.submeshes()] == ["Box0"] and len(a.materials) == 1 and not a.images
