"""remove: only the selected mesh instance goes."""

from pipeline.gltf.asset import Asset
from pipeline.gltf.select import select
from tests.builders import box_asset


def test_remove_shared_mesh_instance_only():
    a = box_asset(n_boxes=1)
    from pipeline.gltf.asset import Node

    a.nodes.append(Node(name="Copy", mesh=0, translation=(5, 0, 0)))
    a.scenes[0]["nodes"].append(1)
    from pipeline.ops import remove

    targets = select(a, ["Copy"])
    assert len(targets) == 1
    remove.run(a, targets, remove.Options(op="remove"), None)
    assert [s.node_path for s in a.submeshes()] == ["Box"]
    assert isinstance(a, Asset)
