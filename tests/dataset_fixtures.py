"""Tiny dataset folders in the real formats: a Matterport3D scan (two levels), a Structured3D
scene (doors, a window, a non-Manhattan room) and a ScanNet scan (instances, exported frames)."""

from __future__ import annotations

import json
import struct
from pathlib import Path

import numpy as np
from PIL import Image

# ---------------------------------------------------------------- meshes


def box_mesh(x0, y0, z0, x1, y1, z1) -> tuple[np.ndarray, np.ndarray]:
    """Vertices (8, 3) and triangles (12, 3) of an axis-aligned box's surface."""
    v = np.array([[x, y, z] for z in (z0, z1) for y in (y0, y1) for x in (x0, x1)], np.float32)
    quads = [(0, 1, 3, 2), (4, 6, 7, 5), (0, 4, 5, 1), (2, 3, 7, 6), (0, 2, 6, 4), (1, 5, 7, 3)]
    f = []
    for a, b, c, d in quads:
        f += [(a, b, c), (a, c, d)]
    return v, np.array(f, np.int32)


def write_mp3d_ply(path: Path, verts: np.ndarray, faces: np.ndarray, rgb=(180, 160, 140)) -> None:
    """Binary PLY with Matterport3D's region mesh properties."""
    hdr = ("ply\nformat binary_little_endian 1.0\n"
           f"element vertex {len(verts)}\n"
           + "".join(f"property float {n}\n" for n in ("x", "y", "z", "nx", "ny", "nz", "tx", "ty"))
           + "property uchar red\nproperty uchar green\nproperty uchar blue\n"
           f"element face {len(faces)}\nproperty list uchar int vertex_indices\n"
           "property int face_material\nproperty int face_segment\nproperty int face_category\nend_header\n")
    b = bytearray(hdr.encode())
    for v in verts:
        b += struct.pack("<8f3B", *v, 0, 0, 1, 0, 0, *rgb)
    for f in faces:
        b += struct.pack("<B3i3i", 3, *f, 0, 0, 0)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(bytes(b))


def write_scannet_ply(path: Path, verts: np.ndarray, faces: np.ndarray, colors: np.ndarray) -> None:
    """Binary PLY as ScanNet's ``_vh_clean_2.ply`` (x y z red green blue alpha)."""
    hdr = ("ply\nformat binary_little_endian 1.0\n"
           f"element vertex {len(verts)}\nproperty float x\nproperty float y\nproperty float z\n"
           "property uchar red\nproperty uchar green\nproperty uchar blue\nproperty uchar alpha\n"
           f"element face {len(faces)}\nproperty list uchar int vertex_indices\nend_header\n")
    b = bytearray(hdr.encode())
    for v, c in zip(verts, colors):
        b += struct.pack("<3f4B", *v, *c, 255)
    for f in faces:
        b += struct.pack("<B3i", 3, *f)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(bytes(b))


def _png16(path: Path, a: np.ndarray) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    Image.fromarray(a.astype(np.uint16)).save(path)


def _rgb(path: Path, h: int, w: int, value=(120, 90, 60)) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    img = np.zeros((h, w, 3), np.uint8) + np.array(value, np.uint8)
    Image.fromarray(img).save(path)


# ---------------------------------------------------------------- Matterport3D

# Regions: (index, level, code, x0, y0, x1, y1, floor z, height)
MP_REGIONS = [
    (0, 0, "b", 0.0, 0.0, 4.0, 5.0, 0.0, 2.6),   # bedroom
    (1, 0, "k", 4.2, 0.0, 10.0, 5.0, 0.0, 2.6),  # kitchen
    (2, 1, "o", 0.0, 0.0, 5.0, 5.0, 3.0, 2.5),   # office upstairs
    (3, 1, "s", 5.2, 0.0, 7.0, 3.0, 3.0, 2.5),   # staircase upstairs
    (4, 1, "y", 7.2, 0.0, 9.0, 3.0, 3.0, 2.5),   # balcony: kept as a non-room region
]
# Portals: (index, r0, r1, xlo, ylo, zlo, xhi, yhi, zhi)
MP_PORTALS = [
    (0, 0, 1, 4.1, 2.0, 0.0, 4.1, 3.0, 2.1),
    (1, 2, 3, 5.1, 1.0, 3.0, 5.1, 2.0, 5.1),
    (2, 1, 3, 5.5, 1.0, 2.6, 6.5, 2.0, 3.0),  # stairs between the storeys
]
# Categories: (index, mapping index, name, mpcat40 index, mpcat40 name)
MP_CATEGORIES = [(0, 1, "bed", 11, "bed"), (1, 2, "kitchen#cabinet", 7, "cabinet"),
                 (2, 3, "desk", 5, "table"), (3, 4, "wall", 1, "wall")]
# Objects: (index, region, category, cx, cy, cz, r0, r1, r2)
MP_OBJECTS = [(0, 0, 0, 2.0, 2.0, 0.4, 1.0, 0.8, 0.4), (1, 1, 1, 8.0, 1.0, 0.5, 0.9, 0.3, 0.5),
              (2, 2, 2, 2.5, 2.5, 3.4, 0.6, 0.4, 0.4), (3, 1, 3, 7.0, 0.0, 1.3, 3.0, 0.1, 1.3)]


def house_text(scan: str = "mpA") -> str:
    n_v = 4 * len(MP_REGIONS)
    lines = ["ASCII 1.1",
             (f"H {scan} - 0 0 {n_v} {len(MP_REGIONS)} 0 {len(MP_OBJECTS)} {len(MP_CATEGORIES)} "
             f"{len(MP_REGIONS)} {len(MP_PORTALS)} 2  0 0 0 0 0  0 0 0 10 5 5.5  0 0 0 0 0"),
             "L 0 2 -  5 2.5 0  0 0 -0.1 10 5 2.7  0 0 0 0 0",
             "L 1 3 -  5 2.5 3  0 0 2.9 9 5 5.6  0 0 0 0 0"]
    for i, lv, code, x0, y0, x1, y1, z, h in MP_REGIONS:
        lines.append(f"R {i} {lv} 0 0 {code}  {(x0 + x1) / 2} {(y0 + y1) / 2} {z}  {x0} {y0} {z} {x1} {y1} {z + h}  {h} 0 0 0 0")
    for i, a, b, *bb in MP_PORTALS:
        lines.append(f"P {i} {a} {b} door  {' '.join(str(v) for v in bb)}  0 0 0 0")
    for i, _, _, x0, y0, x1, y1, z, _ in MP_REGIONS:
        lines.append(f"S {i} {i} 0 floor  {(x0 + x1) / 2} {(y0 + y1) / 2} {z}  0 0 1  {x0} {y0} {z} {x1} {y1} {z}  0 0 0 0 0")
    k = 0
    for i, _, _, x0, y0, x1, y1, z, _ in MP_REGIONS:
        for x, y in ((x0, y0), (x1, y0), (x1, y1), (x0, y1)):
            lines.append(f"V {k} {i} floor  {x} {y} {z}  0 0 1  0 0 0")
            k += 1
    lines.append("P pano_0 0 0 0  2 2 1.5  0 0 0 0 0")
    for c in MP_CATEGORIES:
        lines.append(f"C {c[0]} {c[1]} {c[2]} {c[3]} {c[4]} 0 0 0 0 0")
    for i, r, c, x, y, z, r0, r1, r2 in MP_OBJECTS:
        lines.append(f"O {i} {r} {c}  {x} {y} {z}  1 0 0  0 1 0  {r0} {r1} {r2}  0 0 0 0 0 0 0 0")
    return "\n".join(lines) + "\n"


def write_mp3d_scan(root: Path, scan: str = "mpA", *, frames: bool = True, house_mesh: bool = False) -> Path:
    """``root/<scan>/`` with the .house, one mesh per region (or the house mesh) and two frames."""
    d = root / scan
    (d / "house_segmentations").mkdir(parents=True, exist_ok=True)
    (d / "house_segmentations" / f"{scan}.house").write_text(house_text(scan))
    meshes = [box_mesh(x0, y0, z, x1, y1, z + h) for _, _, _, x0, y0, x1, y1, z, h in MP_REGIONS]
    if house_mesh:
        verts = np.concatenate([v for v, _ in meshes])
        faces = np.concatenate([f + 8 * i for i, (_, f) in enumerate(meshes)])
        write_mp3d_ply(d / "house_segmentations" / f"{scan}.ply", verts, faces)
    else:
        for i, (v, f) in enumerate(meshes):
            write_mp3d_ply(d / "region_segmentations" / f"region{i}.ply", v, f)
    if frames:
        h, w = 24, 32
        conf = ["dataset matterport", "n_images 2", "depth_directory undistorted_depth_images",
                "color_directory undistorted_color_images", "intrinsics_matrix 30 0 16  0 30 12  0 0 1"]
        for k, eye in enumerate(((3.0, 2.5, 1.5), (9.0, 2.5, 1.5))):  # 1 m from the east walls
            # OpenGL camera looking along world +x (its -z), up world +z (its +y)
            m = np.array([[0, 0, -1, eye[0]], [-1, 0, 0, eye[1]], [0, 1, 0, eye[2]], [0, 0, 0, 1]], float)
            conf.append(f"scan pano{k}_d1_{k}.png pano{k}_i1_{k}.jpg " + " ".join(f"{v:g}" for v in m.reshape(-1)))
            _rgb(d / "undistorted_color_images" / f"pano{k}_i1_{k}.jpg", h, w)
            depth = np.full((h, w), 1.0 * 4000, np.uint16)
            depth[0, 0] = 0
            _png16(d / "undistorted_depth_images" / f"pano{k}_d1_{k}.png", depth)
        (d / "undistorted_camera_parameters").mkdir(parents=True, exist_ok=True)
        (d / "undistorted_camera_parameters" / f"{scan}.conf").write_text("\n".join(conf) + "\n")
    return d


# ---------------------------------------------------------------- Structured3D


class _S3D:
    def __init__(self):
        self.junctions: list[list[float]] = []
        self.lines: list[tuple[int, int]] = []
        self.planes: list[dict] = []
        self.plane_lines: list[list[int]] = []
        self.semantics: list[dict] = []

    def j(self, p) -> int:
        self.junctions.append([float(v) for v in p])
        return len(self.junctions) - 1

    def loop_plane(self, pts, kind: str) -> int:
        ids = [self.j(p) for p in pts]
        lines = []
        for a, b in zip(ids, ids[1:] + ids[:1]):
            self.lines.append((a, b))
            lines.append(len(self.lines) - 1)
        self.planes.append({"ID": len(self.planes), "type": kind, "normal": [0, 0, 1], "offset": 0.0})
        self.plane_lines.append(lines)
        return len(self.planes) - 1

    def room(self, xy_mm, kind: str, height=2800.0) -> int:
        planes = [self.loop_plane([(x, y, 0.0) for x, y in xy_mm], "floor"),
                  self.loop_plane([(x, y, height) for x, y in xy_mm], "ceiling")]
        for (xa, ya), (xb, yb) in zip(xy_mm, xy_mm[1:] + xy_mm[:1]):
            planes.append(self.loop_plane([(xa, ya, 0), (xb, yb, 0), (xb, yb, height), (xa, ya, height)], "wall"))
        return self.semantic(kind, planes)

    def opening(self, rects, kind: str) -> int:
        return self.semantic(kind, [self.loop_plane(r, "wall") for r in rects])

    def semantic(self, kind: str, planes: list[int]) -> int:
        self.semantics.append({"ID": len(self.semantics), "type": kind, "planeID": planes})
        return len(self.semantics) - 1

    def doc(self) -> dict:
        pl = np.zeros((len(self.planes), len(self.lines)), int)
        for p, ls in enumerate(self.plane_lines):
            pl[p, ls] = 1
        lj = np.zeros((len(self.lines), len(self.junctions)), int)
        for k, (a, b) in enumerate(self.lines):
            lj[k, [a, b]] = 1
        return {
            "junctions": [{"ID": i, "coordinate": c} for i, c in enumerate(self.junctions)],
            "lines": [{"ID": i, "point": self.junctions[a], "direction": [0, 0, 1]} for i, (a, _) in enumerate(self.lines)],
            "planes": self.planes, "semantics": self.semantics,
            "planeLineMatrix": pl.tolist(), "lineJunctionMatrix": lj.tolist(), "cuboids": [], "manhattan": [],
        }


S3D_ROOM_A = [(0, 0), (4000, 0), (4000, 3000), (0, 3000)]  # living room
S3D_ROOM_B = [(4100, 0), (8000, 0), (9000, 1500), (8000, 3000), (4100, 3000)]  # kitchen, slanted walls


def annotation_doc() -> dict:
    s = _S3D()
    s.room(S3D_ROOM_A, "living room")
    s.room(S3D_ROOM_B, "kitchen")
    s.room([(0, 3100), (3000, 3100), (3000, 5000), (0, 5000)], "balcony")
    # A door through the 100 mm wall between A and B (one plane on each face)
    s.opening([[(4000, 1000, 0), (4000, 1900, 0), (4000, 1900, 2000), (4000, 1000, 2000)],
               [(4100, 1000, 0), (4100, 1900, 0), (4100, 1900, 2000), (4100, 1000, 2000)]], "door")
    # The front door in B's south wall, a window in A's south wall
    s.opening([[(5000, 0, 0), (5900, 0, 0), (5900, 0, 2000), (5000, 0, 2000)]], "door")
    s.opening([[(1000, 0, 900), (2000, 0, 900), (2000, 0, 2000), (1000, 0, 2000)]], "window")
    return s.doc()


def write_s3d_scene(root: Path, scene: str = "scene_03300", *, panoramas: bool = True,
                    perspective: bool = True) -> Path:
    d = root / scene
    d.mkdir(parents=True, exist_ok=True)
    (d / "annotation_3d.json").write_text(json.dumps(annotation_doc()))
    centers = {0: (2000, 1500, 1400), 1: (6000, 1500, 1400)}
    for room, c in centers.items():
        base = d / "2D_rendering" / str(room)
        if panoramas:
            full = base / "panorama" / "full"
            depth = np.full((32, 64), 1500, np.uint16)
            depth[:, :4] = 300  # near-camera noise: dropped
            _png16(full / "depth.png", depth)
            _rgb(full / "rgb_rawlight.png", 32, 64)
            (base / "panorama" / "camera_xyz.txt").write_text(" ".join(str(v) for v in c) + "\n")
        if perspective:
            pos = base / "perspective" / "full" / "0"
            _png16(pos / "depth.png", np.full((24, 32), 1500, np.uint16))
            _rgb(pos / "rgb_rawlight.png", 24, 32)
            (pos / "camera_pose.txt").write_text(f"{c[0]} {c[1]} {c[2]} 1 0 0 0 0 1 0.785398 0.6 1\n")
            inst = np.full((24, 32), 65535, np.uint16)
            sem = np.ones((24, 32), np.uint8)  # NYU40 1: wall
            if room == 0:
                inst[8:16, 10:20], sem[8:16, 10:20] = 3, 6  # instance 3 is a sofa
            _png16(pos / "instance.png", inst)
            Image.fromarray(sem).save(pos / "semantic.png")
    boxes = [{"ID": 3, "basis": [[1, 0, 0], [0, 1, 0], [0, 0, 1]], "coeffs": [900, 400, 400], "centroid": [2000, 1500, 400]},
             {"ID": 9, "basis": [[0, 1, 0], [-1, 0, 0], [0, 0, 1]], "coeffs": [300, 300, 300], "centroid": [6000, 1000, 300]}]
    (d / "bbox_3d.json").write_text(json.dumps(boxes))
    return d


# ---------------------------------------------------------------- ScanNet


def write_scannet_scene(root: Path, scene: str = "scene0000_00", *, instances: bool = True,
                        frames: bool = True) -> Path:
    d = root / "scans" / scene
    floor_v, floor_f = box_mesh(0, 0, -0.02, 4, 3, 0.0)
    chair_v, chair_f = box_mesh(1.0, 1.0, 0.0, 1.5, 1.4, 0.9)
    # densify the floor top so the floor band is the densest
    gx, gy = np.meshgrid(np.linspace(0, 4, 21), np.linspace(0, 3, 16))
    grid = np.stack([gx.ravel(), gy.ravel(), np.zeros(gx.size)], 1).astype(np.float32)
    verts = np.concatenate([floor_v, chair_v, grid])
    faces = np.concatenate([floor_f, chair_f + 8])
    colors = np.full((len(verts), 3), 100, np.uint8)
    write_scannet_ply(d / f"{scene}_vh_clean_2.ply", verts, faces, colors)
    # axis alignment: a pure translation by (+1, +2, 0)
    (d / f"{scene}.txt").write_text("sceneType = Bedroom\naxisAlignment = 1 0 0 1 0 1 0 2 0 0 1 0 0 0 0 1\n")
    if instances:
        seg = np.zeros(len(verts), int)
        seg[8:16] = 7
        (d / f"{scene}_vh_clean_2.0.010000.segs.json").write_text(json.dumps({"sceneId": scene, "segIndices": seg.tolist()}))
        (d / f"{scene}.aggregation.json").write_text(json.dumps({"sceneId": scene, "segGroups": [
            {"id": 0, "objectId": 0, "segments": [0], "label": "floor"},
            {"id": 1, "objectId": 1, "segments": [7], "label": "office chair"}]}))
        cols = ["id", "raw_category", "category", "count", "nyu40id", "nyu40class", "mpcat40", "mpcat40index"]
        rows = [["1", "office chair", "chair", "12", "5", "chair", "chair", "3"],
                ["2", "floor", "floor", "9", "2", "floor", "floor", "2"]]
        (root / "scannetv2-labels.combined.tsv").write_text("\n".join("\t".join(r) for r in [cols] + rows) + "\n")
    if frames:
        ex = d / "exported"
        K = "20 0 10 0\n0 20 7.5 0\n0 0 1 0\n0 0 0 1\n"
        (ex / "intrinsic").mkdir(parents=True, exist_ok=True)
        (ex / "intrinsic" / "intrinsic_depth.txt").write_text(K)
        for i in range(3):
            _rgb(ex / "color" / f"{i}.jpg", 30, 40)
            if instances:  # ScanNet's instance-filt: objectId + 1 per pixel, at the colour size
                ids = np.zeros((30, 40), np.uint16)
                ids[6:24, 8:32] = 2
                _png16(d / "instance-filt" / f"{i}.png", ids)
            _png16(ex / "depth" / f"{i}.png", np.full((15, 20), 1200, np.uint16))
            pose = np.eye(4)
            pose[:3, 3] = (1.0 + i, 1.5, 1.2)
            text = "\n".join(" ".join(f"{v:g}" for v in row) for row in pose)
            if i == 1:
                text = "\n".join(" ".join(["-inf"] * 4) for _ in range(4))
            (ex / "pose").mkdir(parents=True, exist_ok=True)
            (ex / "pose" / f"{i}.txt").write_text(text + "\n")
    return d
