"""Tiny posed RGB-D scenes built in memory: boxes on a floor, seen by pinhole cameras (open3d rays)."""

from __future__ import annotations

import numpy as np

from questmaps.io.frames import Frame, intrinsics_matrix
from questmaps.o3d import o3d
from questmaps.objects.boxes import OrientedBox
from questmaps.objects.detections import Detection2D

# two objects: (category, centre, full size, yaw)
TWO_BOXES = (
    ("table", (1.0, 0.0, 0.4), (0.8, 0.6, 0.8), 0.3),
    ("chair", (-0.8, 0.6, 0.5), (0.5, 0.5, 1.0), -0.5),
)


def look_at(eye, target) -> np.ndarray:
    """float64 (4, 4) camera-to-world pose of an OpenCV camera at ``eye`` looking at ``target``."""
    eye, target = np.asarray(eye, float), np.asarray(target, float)
    z = target - eye
    z /= np.linalg.norm(z)
    x = np.cross(z, [0.0, 0.0, 1.0])
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    pose = np.eye(4)
    pose[:3, :3] = np.stack([x, y, z], axis=1)
    pose[:3, 3] = eye
    return pose


def box_mesh(box: OrientedBox):
    mesh = o3d.geometry.TriangleMesh.create_box(*box.extent)
    mesh.translate(-box.extent / 2)
    mesh.rotate(box.axes, center=np.zeros(3))
    mesh.translate(box.center)
    return o3d.t.geometry.TriangleMesh.from_legacy(mesh)


def gt_boxes(spec=TWO_BOXES) -> list[OrientedBox]:
    return [OrientedBox.from_yaw(c, s, y) for _, c, s, y in spec]


def render_frames(spec=TWO_BOXES, *, n_views: int = 8, width: int = 160, height: int = 120,
                  radius: float = 3.0, eye_z: float = 1.4) -> list[Frame]:
    """Frames on a circle around the origin, looking at it: depth (m), instances (box index + 1)."""
    scene = o3d.t.geometry.RaycastingScene()
    ids = []
    for box in gt_boxes(spec):
        ids.append(scene.add_triangles(box_mesh(box)))
    floor = o3d.geometry.TriangleMesh.create_box(8.0, 8.0, 0.01)
    floor.translate([-4.0, -4.0, -0.01])
    scene.add_triangles(o3d.t.geometry.TriangleMesh.from_legacy(floor))
    K = intrinsics_matrix(width * 0.8, width * 0.8, width / 2, height / 2)
    v, u = np.mgrid[0:height, 0:width]
    cam = np.stack([(u - K[0, 2]) / K[0, 0], (v - K[1, 2]) / K[1, 1], np.ones_like(u, float)], -1)
    frames = []
    for k in range(n_views):
        a = 2 * np.pi * k / n_views
        pose = look_at([radius * np.cos(a), radius * np.sin(a), eye_z], [0.0, 0.0, 0.4])
        dirs = cam.reshape(-1, 3) @ pose[:3, :3].T
        rays = np.concatenate([np.broadcast_to(pose[:3, 3], dirs.shape), dirs], 1).astype(np.float32)
        hit = scene.cast_rays(o3d.core.Tensor(rays))
        t = hit["t_hit"].numpy().reshape(height, width)
        gid = hit["geometry_ids"].numpy().reshape(height, width).astype(np.int64)
        depth = np.where(np.isfinite(t), t, np.nan).astype(np.float32)
        inst = np.zeros((height, width), np.uint16)
        for i, g in enumerate(ids):
            inst[gid == g] = i + 1
        frames.append(Frame(id=f"{k:06d}", color=np.zeros((height, width, 3), np.uint8), depth_m=depth,
                            pose=pose, K=K, instances=inst))
    return frames


def class_feature(index: int, dim: int = 16, *, noise: float = 0.05, rng=None) -> np.ndarray:
    """A unit feature near the ``index``-th axis (the same class gives cosines near 1)."""
    rng = np.random.default_rng(index) if rng is None else rng
    f = np.zeros(dim, np.float32)
    f[index % dim] = 1.0
    f += rng.normal(0, noise, dim).astype(np.float32)
    return f / np.linalg.norm(f)


def detections_from_instances(frame: Frame, spec=TWO_BOXES, *, dim: int = 16, rng=None) -> list[Detection2D]:
    """One detection per instance id visible in ``frame`` (the perfect mask generator)."""
    rng = np.random.default_rng(0) if rng is None else rng
    dets = []
    for i, (cat, *_rest) in enumerate(spec):
        mask = frame.instances == i + 1
        if mask.any():
            dets.append(Detection2D(mask=mask, confidence=1.0, feature=class_feature(i, dim, rng=rng),
                                    caption=cat, source_id=i + 1))
    return dets
