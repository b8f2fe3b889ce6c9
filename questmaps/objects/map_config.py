"""Parameters of the 3D object map (``params.yaml`` section ``object_map``).

The defaults are ConceptGraphs' mapping defaults (``conceptgraph/configs/slam_pipeline/base.yaml``
and ``slam/utils.py``): lengths in metres, similarities in [-1, 1].
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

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
    merge_box_overlap: then also alike pairs whose boxes overlap by more than this share of the
        smaller box (0: off, ConceptGraphs' rule only).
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
    merge_box_overlap: float = 0.0

    def fuse_kwargs(self) -> dict:
        """The keyword arguments of ``fuse`` (every field)."""
        return asdict(self)

    def __post_init__(self) -> None:
        for key in ("voxel_m", "dbscan_eps", "spatial_radius_m"):
            if not getattr(self, key) > 0:
                raise InputError(f"object_map.{key} must be > 0, got {getattr(self, key)}")
        if self.max_depth_m is not None and not self.max_depth_m > 0:
            raise InputError(f"object_map.max_depth_m must be > 0 or null, got {self.max_depth_m}")
        if not -1.0 <= self.phys_bias <= 1.0:
            raise InputError(f"object_map.phys_bias must be in [-1, 1], got {self.phys_bias}")

    @classmethod
    def from_dict(cls, raw: dict | None) -> ObjectMapConfig:
        """From a ``params.yaml`` section through the strict loader (unknown keys, wrong types and
        bad values raise ``InputError``)."""
        from questmaps.config import build_section

        return build_section(cls, raw, key="object_map")
