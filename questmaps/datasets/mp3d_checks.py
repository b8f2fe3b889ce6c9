"""Consistency checks of a Matterport3D ``.house`` file that the record parser does not make.

``questmaps.datasets.matterport3d.read_house`` parses records one by one; these checks look across
them: the counts the H record announces against the records present, region codes against the
known set, and the indices that records use to point at each other (region -> level, portal ->
regions, surface -> region, vertex -> surface, object -> region / category). Each problem is an
``InputError`` naming the file and line.
"""

from __future__ import annotations

from pathlib import Path

from questmaps.errors import InputError

# Every region code of the Matterport3D label set (the 23 room types' codes, 't', and the
# non-room codes); see DESIGN.md.
KNOWN_REGION_CODES = frozenset("abcdefghijklmnoprstuvwxyzBCDSZ-")

# H fields: name label #images #panoramas #vertices #surfaces #segments #objects #categories
# #regions #portals #levels. Only the counts of records the importer uses are checked.
_H_COUNTS = {"V": 5, "S": 6, "O": 8, "C": 9, "R": 10, "Pp": 11, "L": 12}


def check_house(path: str | Path) -> None:
    """Raise ``InputError`` (file and line) on the first cross-record problem of a ``.house``."""
    path = Path(path)
    lines = path.read_text(errors="replace").splitlines()
    header: list[str] | None = None
    header_line = 2
    counts = dict.fromkeys(_H_COUNTS, 0)
    levels, regions, surfaces, categories = set(), set(), set(), set()
    refs: list[tuple[int, str, str, int]] = []  # (line, what, kind of target, index)
    seen_surfaces = False
    for lineno, line in enumerate(lines[1:], start=2):
        f = line.split()
        if not f:
            continue
        kind = f[0]
        try:
            if kind == "H":
                header, header_line = f, lineno
                continue
            if kind == "P":
                kind = "Pp" if not seen_surfaces else "Pano"
            if kind in ("S", "V"):
                seen_surfaces = True
            if kind in counts:
                counts[kind] += 1
            if kind == "L":
                levels.add(int(f[1]))
            elif kind == "R":
                regions.add(int(f[1]))
                if f[5] not in KNOWN_REGION_CODES:
                    raise InputError(f"line {lineno}: unknown region label {f[5]!r} (Matterport3D "
                                     f"codes are {''.join(sorted(KNOWN_REGION_CODES))})", path)
                if int(f[2]) >= 0:
                    refs.append((lineno, "region's level", "L", int(f[2])))
            elif kind == "Pp":
                refs += [(lineno, "portal's region", "R", int(f[2])), (lineno, "portal's region", "R", int(f[3]))]
            elif kind == "S":
                surfaces.add(int(f[1]))
                refs.append((lineno, "surface's region", "R", int(f[2])))
            elif kind == "V":
                refs.append((lineno, "vertex's surface", "S", int(f[2])))
            elif kind == "C":
                categories.add(int(f[1]))
            elif kind == "O":
                if int(f[2]) >= 0:
                    refs.append((lineno, "object's region", "R", int(f[2])))
                if int(f[3]) >= 0:
                    refs.append((lineno, "object's category", "C", int(f[3])))
        except (IndexError, ValueError):
            raise InputError(f"line {lineno}: malformed {f[0]} record", path) from None
    if header is None:
        raise InputError("no H (header) record", path)
    names = {"V": "vertices", "S": "surfaces", "O": "objects", "C": "categories", "R": "regions",
             "Pp": "portals", "L": "levels"}
    for kind, field in _H_COUNTS.items():
        try:
            announced = int(header[field])
        except (IndexError, ValueError):
            raise InputError(f"line {header_line}: H record field {field} (#{names[kind]}) is not an "
                             "integer", path) from None
        if announced != counts[kind]:
            raise InputError(f"line {header_line}: H record announces {announced} {names[kind]} but "
                             f"the file has {counts[kind]}", path)
    targets = {"L": levels, "R": regions, "S": surfaces, "C": categories}
    for lineno, what, target, index in refs:
        if index not in targets[target]:
            raise InputError(f"line {lineno}: {what} {index} does not exist", path)
