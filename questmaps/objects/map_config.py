"""Parameters of the 3D object map (``params.yaml`` section ``object_map``).

The defaults are ConceptGraphs' mapping defaults (``conceptgraph/configs/slam_pipeline/base.yaml``
and ``slam/utils.py``): lengths in metres, similarities in [-1, 1].
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields

from questmaps.errors import InputError


@dataclass(frozen=True)
class ObjectMapConfig:
    """How detections become 3D objects (``questmaps.objects.fusion.fuse`` keyword arguments).

    The 2D mask filters (area, box size, confidence) run before, in ``detect_frame``
    (``questmaps.objects.detect_config.DetectConfig``).

    max_depth_m: depth farther than this is ignored (None: all depth).
    voxel_m: voxel size of every downsampling (m).
    dbscan_eps, dbscan_min_points: DBSCAN that keeps the largest cluster of a detection or object.
    min_points: a detection with fewer 3D points after DBSCAN is dropped.
    spatial_radius_m: a detection point overlaps an object when an object point is this close.
    phys_bias: score = (1 + phys_bias) * spatial + (1 - phys_bias) * visual (0: their sum).
    sim_threshold: a detection merges into its best object when the score exceeds this.
    denoise_interval: every this many frames, each object keeps its largest DBSCAN cluster (0: never).
    min_detections: objects seen fewer times are dropped at the end.
    min_object_points: objects with fewer points are dropped at the end.
    merge_overlap: final post-merge of two objects whose overlap exceeds this ...
    merge_cosine: ... and whose features' cosine exceeds this.
    """

    max_depth_m: float | None = None
    voxel_m: float = 0.025
    dbscan_eps: float = 0.1
    dbscan_min_points: int = 10
    min_points: int = 16
    spatial_radius_m: float = 0.025
    phys_bias: float = 0.0
    sim_threshold: float = 1.2
    denoise_interval: int = 20
    min_detections: int = 3
    min_object_points: int = 0
    merge_overlap: float = 0.7
    merge_cosine: float = 0.7

    def fuse_kwargs(self) -> dict:
        """The keyword arguments of ``fuse`` (every field)."""
        return asdict(self)

    @classmethod
    def from_dict(cls, raw: dict | None) -> ObjectMapConfig:
        """From a ``params.yaml`` section; unknown keys or wrong types raise ``InputError``."""
        raw = dict(raw or {})
        names = {f.name: f for f in fields(cls)}
        unknown = sorted(set(raw) - set(names))
        if unknown:
            raise InputError(f"object_map: unknown key(s) {', '.join(unknown)}")
        out = {}
        for key, value in raw.items():
            default = getattr(cls, key)
            if value is None and key == "max_depth_m":
                out[key] = None
            elif isinstance(default, bool) or isinstance(value, bool):
                raise InputError(f"object_map.{key}: expected a number, got {value!r}")
            elif isinstance(default, int) and not isinstance(default, bool):
                if not isinstance(value, int):
                    raise InputError(f"object_map.{key}: expected an integer, got {value!r}")
                out[key] = value
            else:
                if not isinstance(value, (int, float)):
                    raise InputError(f"object_map.{key}: expected a number, got {value!r}")
                out[key] = float(value)
        return cls(**out)
