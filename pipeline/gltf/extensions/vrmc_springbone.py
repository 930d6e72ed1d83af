"""VRMC_springBone (VRM 1.0 secondary motion): springs of joints, colliders on nodes.

Read: carried in ``Asset.extensions``; written back with node indices remapped
(:func:`remap_references`).  Joints are never removed by the tool's ops, so a joint that is gone
means a user's ``remove`` took it: the joint is dropped from its spring, with a warning.
"""

from __future__ import annotations

from pipeline.gltf.asset import Asset
from pipeline.gltf.extensions import Extension

NAME = "VRMC_springBone"
EXTENSION = Extension(
    names=(NAME,),
    read="carried in Asset.extensions",
    write="written back, node indices remapped (remap_references)",
    remap="spring joints, spring centres and collider nodes",
)


def driven_nodes(asset: Asset) -> set[int]:
    """Nodes the springs move or collide with: an op must not strip them as unused joints."""
    sb = asset.extensions.get(NAME)
    if not isinstance(sb, dict):
        return set()
    out: set = set()
    for s in sb.get("springs") or []:
        out |= {j.get("node") for j in s.get("joints") or []} | {s.get("center")}
    out |= {c.get("node") for c in sb.get("colliders") or []}
    return {i for i in out if isinstance(i, int)}


def remap_references(asset: Asset, maps, warn) -> None:
    """Follow every node index of the springs and colliders."""
    sb = asset.extensions.get(NAME)
    if not isinstance(sb, dict):
        return
    for ci, c in enumerate(sb.get("colliders") or []):
        new = maps.node(c.get("node", -1))
        if new is None:
            warn(f"VRMC_springBone.colliders[{ci}]: its node is gone")
        else:
            c["node"] = new
    for si, s in enumerate(sb.get("springs") or []):
        kept = []
        for j in s.get("joints") or []:
            new = maps.node(j.get("node", -1))
            if new is None:
                warn(f"VRMC_springBone.springs[{si}]: joint node {j.get('node')} is gone; dropped from the spring")
            else:
                kept.append({**j, "node": new})
        s["joints"] = kept
        if "center" in s:
            centre = maps.node(s["center"])
            if centre is None:
                del s["center"]
            else:
                s["center"] = centre
