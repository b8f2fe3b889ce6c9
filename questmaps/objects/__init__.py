"""Objects of a map: the objects table, per-frame detections, and object -> room association."""

from questmaps.objects.assign import NO_ROOM, Assignment, assign_objects, object_levels
from questmaps.objects.detections import Detection2D
from questmaps.objects.table import (
    OBJECTS_SCHEMA,
    ObjectsTable,
    objects_schema,
    read_objects_table,
    write_objects_table,
)

__all__ = [
    "NO_ROOM",
    "OBJECTS_SCHEMA",
    "Assignment",
    "Detection2D",
    "ObjectsTable",
    "assign_objects",
    "object_levels",
    "objects_schema",
    "read_objects_table",
    "write_objects_table",
]
