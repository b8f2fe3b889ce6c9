"""The map a user asks questions of: the bundle on disk, its graph, queries and routes.

``bundle`` reads and writes the map bundle (the folder ``questmaps map`` writes); ``graph`` builds
the levels > rooms > objects graph with room <-> room doorway edges; ``query`` is ``TopoMap``
(rank rooms for a text, objects in a room, routes) and ``answer``. Imports go
records <- graph <- bundle <- query, never back.
"""

from questmaps.topomap.bundle import (
    BUNDLE_SCHEMA_VERSION,
    geojson,
    read_bundle,
    read_bundle_meta,
    write_bundle,
)
from questmaps.topomap.graph import build_graph, level_node, object_node, room_node
from questmaps.topomap.query import ObjectHit, RoomHit, Route, TopoMap, answer, answer_table
from questmaps.topomap.records import MapBundle, MapRoom, MapTransition, empty_objects

__all__ = [
    "BUNDLE_SCHEMA_VERSION",
    "MapBundle",
    "MapRoom",
    "MapTransition",
    "ObjectHit",
    "RoomHit",
    "Route",
    "TopoMap",
    "answer",
    "answer_table",
    "build_graph",
    "empty_objects",
    "geojson",
    "level_node",
    "object_node",
    "read_bundle",
    "read_bundle_meta",
    "room_node",
    "write_bundle",
]
