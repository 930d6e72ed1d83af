"""VRMC_node_constraint (VRM 1.0): roll, aim and rotation constraints on nodes.

Read: carried in ``Node.extensions``, so the constraint moves with its node; its
``source`` node index is remapped by :func:`remap_references`.
"""

from __future__ import annotations

from pipeline.gltf.asset import Asset
from pipeline.gltf.extensions import Extension

NAME = "VRMC_node_constraint"
EXTENSION = Extension(
    names=(NAME,),
    read="carried in Node.extensions",
    write="written back, source node remapped (remap_references)",
    remap="the constraint's source node",
)


def driven_nodes(asset: Asset) -> set[int]:
    """Constrained nodes and their sources."""
    out: set = set()
    for i, node in enumerate(asset.nodes):
        ext = node.extensions.get(NAME)
        con = ext.get("constraint") if isinstance(ext, dict) else None
        if isinstance(con, dict) and con:
            out |= {i} | {c.get("source") for c in con.values() if isinstance(c, dict)}
    return {i for i in out if isinstance(i, int)}


def remap_references(asset: Asset, maps, warn) -> None:
    """Follow each constraint's source node; a constraint whose source is gone is dropped."""
    for ni, node in enumerate(asset.nodes):
        ext = node.extensions.get(NAME)
        con = ext.get("constraint") if isinstance(ext, dict) else None
        if not isinstance(con, dict):
            continue
        for kind, spec in list(con.items()):
            if not isinstance(spec, dict) or "source" not in spec:
                continue
            new = maps.node(spec["source"])
            if new is None:
                warn(f"nodes[{ni}].extensions.{NAME}: {kind} source node {spec['source']} is gone; constraint dropped")
                del node.extensions[NAME]
                break
            spec["source"] = new
