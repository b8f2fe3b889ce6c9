"""The map's graph: levels > rooms > objects, rooms <-> rooms through doorways.

Graph nodes are strings: ``"level/<k>"``, ``"room/<id>"``, ``"object/<id>"``; every node has a
``kind`` attribute. Edges: level - room and room - object (``relation="contains"``), room - room
(``relation="transition"``, ``transitions`` = the doorway ids, ``weight`` = metres walked from one
room's centroid through the doorway's centre to the other's).
"""

from __future__ import annotations

import networkx as nx
import numpy as np

from questmaps.topomap.records import MapBundle


def level_node(k: int) -> str:
    return f"level/{k}"


def room_node(room_id: int) -> str:
    return f"room/{room_id}"


def object_node(object_id: int) -> str:
    return f"object/{object_id}"


def build_graph(bundle: MapBundle) -> nx.Graph:
    """The map's graph (see the module docstring); doorways touching < 2 rooms add no edge."""
    g = nx.Graph(scene_id=bundle.scene_id)
    for lv in bundle.levels:
        g.add_node(
            level_node(lv.index),
            kind="level",
            index=lv.index,
            floor_z=lv.floor_z,
            ceiling_z=lv.ceiling_z,
        )
    centroids = {}
    for r in bundle.rooms:
        c = (
            r.polygon.representative_point()
            if not r.polygon.contains(r.polygon.centroid)
            else r.polygon.centroid
        )
        centroids[r.room_id] = np.array([c.x, c.y]) if not r.polygon.is_empty else np.zeros(2)
        if level_node(r.level) not in g:
            g.add_node(level_node(r.level), kind="level", index=r.level)
        g.add_node(
            room_node(r.room_id),
            kind="room",
            room_id=r.room_id,
            level=r.level,
            label=r.label,
            label_score=None if np.isnan(r.label_score) else round(r.label_score, 4),
            area_m2=round(r.area_m2, 3),
            centroid=[round(float(v), 3) for v in centroids[r.room_id]],
        )
        g.add_edge(level_node(r.level), room_node(r.room_id), relation="contains")
    frame = bundle.objects.frame
    for i, (oid, rid, cap) in enumerate(
        zip(frame["object_id"], frame["room_id"], frame["caption"])
    ):
        g.add_node(
            object_node(int(oid)),
            kind="object",
            object_id=int(oid),
            caption=str(cap),
            centroid=[round(float(v), 3) for v in bundle.objects.centroids[i]],
        )
        if room_node(int(rid)) in g:
            g.add_edge(room_node(int(rid)), object_node(int(oid)), relation="contains")
    for t in bundle.transitions:
        a, b = t.room_a, t.room_b
        if a is None or b is None or a == b or room_node(a) not in g or room_node(b) not in g:
            continue
        door = (
            np.array(t.polygon.centroid.coords[0])
            if not t.polygon.is_empty
            else 0.5 * (centroids[a] + centroids[b])
        )
        w = float(np.linalg.norm(centroids[a] - door) + np.linalg.norm(door - centroids[b]))
        ea, eb = room_node(a), room_node(b)
        if g.has_edge(ea, eb):  # several doorways between one pair: keep all ids, the shortest walk
            g[ea][eb]["transitions"].append(t.transition_id)
            g[ea][eb]["weight"] = min(g[ea][eb]["weight"], round(w, 3))
        else:
            g.add_edge(
                ea, eb, relation="transition", transitions=[t.transition_id], weight=round(w, 3)
            )
    return g
