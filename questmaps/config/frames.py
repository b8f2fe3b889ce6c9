"""The sections of ``params.yaml`` for posed RGB-D frames, the detections made on them and the 3D
object map fused from those.

``frames``: how generated houses are filmed (``questmaps.synth.render``); ``detections``: which
mask generator and feature extractor make each frame's detections (``questmaps.objects``);
``object_map``: ConceptGraphs' mapping defaults (``conceptgraph/configs/slam_pipeline/base.yaml``
and ``slam/utils.py``; lengths in metres, similarities in [-1, 1]).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field

from questmaps.errors import InputError


@dataclass(frozen=True)
class RenderConfig:
    """The ``frames:`` section of params.yaml: how generated houses are filmed.

    width, height: image size (px). fov_deg: horizontal field of view (deg).
    frames_per_room: frames taken looking round each room. camera_height_m: above the room's
    floor, while looking round. pitch_deg: mean tilt of the optical axis (negative = down) while
    looking round, +-12 deg as the walker looks round.
    views_per_object: then frames of each object, from directions spread round it (0: none).
    view_height_min_m, view_height_max_m: camera heights of those, above the floor.
    depth_noise_sigma: depth noise std (m) at 1 m, growing with depth squared.
    missing_depth_share: share of the pixels of each frame with their depth dropped.
    max_depth_m: no depth beyond this range. depth_scale: depth PNG units per metre.
    pose_drift_m / pose_drift_deg: std of the reported pose's error per sqrt(metre walked)
        (translation, yaw; roll and pitch at a quarter of the yaw's).
    seed: the walk's and the sensor's random stream (with the house's seed).
    """

    width: int = 320
    height: int = 240
    fov_deg: float = 60.0
    frames_per_room: int = 24
    camera_height_m: float = 1.45
    pitch_deg: float = -20.0
    views_per_object: int = 3
    view_height_min_m: float = 1.0
    view_height_max_m: float = 1.7
    depth_noise_sigma: float = 0.005
    missing_depth_share: float = 0.02
    max_depth_m: float = 8.0
    depth_scale: float = 1000.0
    pose_drift_m: float = 0.01
    pose_drift_deg: float = 0.2
    seed: int = 0


@dataclass(frozen=True)
class RenderMaskOptions:
    """Faults of the ``render`` masks (rates per mask; see ``RenderMaskGenerator``)."""

    seed: int = 0
    miss_small_rate: float = 0.3
    small_px: int = 300
    partial_rate: float = 0.1
    partial_keep: tuple[float, float] = (0.4, 0.8)
    split_rate: float = 0.08
    merge_rate: float = 0.05


@dataclass(frozen=True)
class ProvidedMaskOptions:
    """``provided`` masks: a folder of ``<frame id>.png`` instance images (None: the frames' own)."""

    folder: str | None = None


@dataclass(frozen=True)
class SamOptions:
    """``sam`` masks: the user's checkpoint file and the automatic mask generator's settings."""

    checkpoint: str | None = None
    model_type: str = "vit_h"
    device: str = "cpu"
    points_per_side: int = 32
    pred_iou_thresh: float = 0.88
    stability_score_thresh: float = 0.95


@dataclass(frozen=True)
class CaptionOptions:
    """``caption`` features: the tagger confusion of the captions and its seed."""

    seed: int = 0
    wrong_rate: float = 0.07
    near_miss_rate: float = 0.15
    attribute_rate: float = 0.35


@dataclass(frozen=True)
class ClipOptions:
    """``clip`` features: open_clip model, the user's weights file, crop padding (px)."""

    weights: str | None = None
    model_name: str = "ViT-H-14"
    pad_px: int = 20


@dataclass(frozen=True)
class DetectConfig:
    """masks: ``render`` | ``provided`` | ``sam``; features: ``caption`` | ``clip``.

    min_mask_px: masks under this many pixels are dropped (also masks with fewer valid-depth
    pixels); max_box_frac: masks whose box covers more of the image are dropped (1.0: off);
    min_confidence: masks the generator scores lower are dropped; background: masks captioned
    as one of these words are dropped (ConceptGraphs' background classes; the ``clip`` features
    have them in their vocabulary, so a crop of a wall is captioned "wall").

    ConceptGraphs' default box filter of 0.5 stands in for a background class: a wall or floor
    segment fills much of the image. It also drops every object filmed from close by (a
    wardrobe, a kitchen counter, a sofa from a metre away), 4-8 % of the masks of a generated
    house and up to 15 % where a walk passes close to the furniture; those objects were then
    seen too rarely to be kept, or only from far away. Background is dropped by its caption
    instead.
    """

    masks: str = "render"
    features: str = "caption"
    min_mask_px: int = 25
    max_box_frac: float = 1.0
    min_confidence: float = 0.25
    background: tuple[str, ...] = ("wall", "floor", "ceiling")
    render: RenderMaskOptions = field(default_factory=RenderMaskOptions)
    provided: ProvidedMaskOptions = field(default_factory=ProvidedMaskOptions)
    sam: SamOptions = field(default_factory=SamOptions)
    caption: CaptionOptions = field(default_factory=CaptionOptions)
    clip: ClipOptions = field(default_factory=ClipOptions)

    def mask_kwargs(self) -> dict:
        """Keyword arguments of ``build_mask_generator(self.masks, ...)``."""
        return asdict(getattr(self, self.masks)) if self.masks in ("render", "provided", "sam") \
            else {}

    def feature_kwargs(self) -> dict:
        """Keyword arguments of ``build_feature_extractor(self.features, ...)``."""
        return asdict(getattr(self, self.features)) if self.features in ("caption", "clip") \
            else {}

    def __post_init__(self) -> None:
        if not 0 < self.max_box_frac <= 1:
            raise InputError(f"detections.max_box_frac must be in (0, 1] (1: off), got {self.max_box_frac}")
        if not 0 <= self.min_confidence <= 1 or self.min_mask_px < 0:
            raise InputError("detections.min_confidence must be in [0, 1] and min_mask_px >= 0, got "
                             f"{self.min_confidence} and {self.min_mask_px}")
        if any(not w.strip() for w in self.background):
            raise InputError(f"detections.background must be words, got {list(self.background)}")

    def filter_kwargs(self) -> dict:
        """The mask filters' keyword arguments of ``detect_frame``."""
        return {"min_mask_px": self.min_mask_px, "max_box_frac": self.max_box_frac,
                "min_confidence": self.min_confidence, "background": self.background}


@dataclass(frozen=True)
class ObjectMapConfig:
    """How detections become 3D objects (``questmaps.objects.fusion.fuse`` keyword arguments).

    The 2D mask filters (area, confidence, background captions; box size, off by default) run
    before, in ``detect_frame`` (``questmaps.objects.detect_config.DetectConfig``).

    max_depth_m: depth farther than this is ignored (None: all depth).
    voxel_m: voxel size of every downsampling (m).
    dbscan_eps, dbscan_min_points: DBSCAN that keeps the largest cluster of a detection or object.
    min_points: a detection with fewer 3D points after DBSCAN is dropped.
    spatial_radius_m: a detection point overlaps an object when an object point is this close.
    phys_bias: score = (1 + phys_bias) * spatial + (1 - phys_bias) * visual (0: their sum).
    sim_threshold: a detection merges into its best object when the score exceeds this.
    denoise_interval: every this many frames, each object keeps its largest DBSCAN cluster (0: never).
    min_detections: objects seen fewer times are dropped at the end ...
    min_detections_alone: ... except those seen at least this many times whose box meets the box
        of no object seen ``min_detections`` times (0: none kept). A rarely seen object beside a
        well-seen one is mostly a piece or a duplicate of it; one standing alone is the only
        view of what is there (a picture in two frames of the walk).
    min_object_points: objects with fewer points are dropped at the end.
    merge_overlap: final post-merge of two objects whose overlap exceeds this ...
    merge_overlap_cosine: ... and whose features' cosine exceeds this. Lower than
        ``merge_cosine``: two objects whose points lie on one another are one thing unless
        their features clearly disagree. The text embeddings of synonymous captions are often
        far apart ("range" / "cooker" 0.31, "throw pillow" / "cushion" 0.47 with the bundled
        encoder), and detections of one object split between such captions grew into two
        objects on the same points (ConceptGraphs asks 0.7 of both). Chosen with caption
        features; CLIP image features of unlike objects have higher cosines than text of unlike
        captions, so with ``detections.features: clip`` ConceptGraphs' 0.7 is the place to start.
    merge_overlap_volume_ratio: a pair alike only at that lower cosine (not above
        ``merge_cosine``) merges only where the smaller box holds at least this share of the
        larger one's volume (0: no such condition). An object standing on or in another (a
        cushion on a bed, a stove in its counter, a sink in its vanity) has all its points near
        the other's once one mask of both put some of them into the larger object, and "pillow"
        / "bed" (0.54) pass 0.3; its box fills 3-5 % of the larger one, while two pieces of one
        object under synonyms are of a size.
    merge_cosine: the cosine of the box merge (below).
    merge_box_overlap: then also alike pairs (cosine above ``merge_cosine``) whose boxes overlap
        by more than this share of the smaller box (0: off, ConceptGraphs' rule only).
    merge_box_iou: last, any pair whose boxes' 3D IoU exceeds this merges, whatever its features
        (0: off): two objects do not fill one space. The captions of one object's detections
        split into unlike words ("fridge" / "wardrobe" 0.31, "bathroom sink" / "washbasin"
        0.26), which kept such pairs apart, while an object on or in another (a cushion on a
        sofa, a sink in its vanity) meets it at a low IoU.
    box_range_ratio: an object's box is fitted to the points seen from within this multiple of
        its near range (the 5th percentile of the ranges its points were seen from; 0: every
        point). Depth noise grows with the square of the range, so a point seen from twice as
        far is four times as noisy: a picture filmed from across the room as well as from
        close up would get the far views' smear as thickness.
    box_outlier_std, box_outlier_neighbors: then open3d's statistical outlier removal (a point
        whose mean distance to its ``box_outlier_neighbors`` nearest points exceeds the mean by
        ``box_outlier_std`` standard deviations leaves the box; 0: off). The box is min/max
        of its points, so a few stray points set it otherwise. Both only shape the box: the
        object keeps all its points.
    box_flat_ratio: a box at most 15 cm tall whose points' central height spread (10th to 90th
        percentile) is under this multiple of its short side is a flat horizontal surface seen
        from above (a rug, a bath mat): its top is the points' median height and its underside
        their 2nd percentile, not their extremes (0: off). Depth noise at the grazing angles a
        floor is filmed at, and the feet of the furniture standing on a rug, made a rug 1 cm
        thick 6-9 cm tall, and a box of that height meets a 1 cm one at a 3D IoU under 0.2.
    box_base_share: an object reaching higher than 15 cm with at least this share of its
        points within 4 cm of its underside, that underside on a storey's floor, is a flat floor
        object that something stands on (a rug and the sofa on it, merged into one mask): its
        box is that layer's (0: off; needs the storeys, as a scene folder has them).
    box_skirt_m: an object reaching higher than 15 cm whose underside is on a storey's floor
        keeps, of the points within 10 cm of that underside, only those inside the footprint of
        the points above them grown by this much (m; 0: off): furniture is no wider at the
        floor than above it, while its masks bleed onto the floor round it and a rug it stands
        on joins it where one mask took both.
    depth_median_px: each frame's depth goes through a median filter of this window (px, odd;
        0 or 1: off) before anything reads it, as RGB-D mapping front ends smooth raw depth
        (KinectFusion's bilateral filter): the noise of far depth, which smears thin objects
        over tens of centimetres, falls while depth edges stay where they are. Missing depth
        stays missing.
    refine_poses: register each frame against the depth fused so far before lifting its masks
        (``questmaps.objects.odometry``: open3d point-to-plane ICP), to take out the tracker's
        drift. icp_voxel_m, icp_max_correspondence_m, icp_max_depth_m, icp_min_fitness,
        icp_max_step_m, icp_max_step_deg, icp_recapture_after: its ``refine_poses`` keyword
        arguments (``recapture_after``: registering to the scan, after this many frames in a row
        not registered, a frame the usual passes cannot register is searched again from as far
        as the pose may have moved by then; 0: off). icp_structure:
        each frame's heading is first lined up with the wall directions seen so far.
    register_to_scan: where the frames come with the building's registered scan (a scene
        folder's points), each frame is registered against that scan instead of against the
        frames before it, so drift cannot accumulate and the objects land in the scan's frame,
        the frame the rooms are segmented in.
    thin_backing_m: with the frames registered to the scan, a box thinner than this (m) is
        extended to the surface right behind it in the scan: a picture to its wall, a rug to
        the floor (``questmaps.objects.support``; 0: off). The frames see an object's front; a
        thin object's box of those points sits a centimetre or two in front of the object.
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
    min_detections_alone: int = 2
    min_object_points: int = 0
    merge_overlap: float = 0.7
    merge_cosine: float = 0.7
    merge_overlap_cosine: float = 0.3
    merge_box_overlap: float = 0.5
    merge_box_iou: float = 0.4
    merge_overlap_volume_ratio: float = 0.25
    box_range_ratio: float = 2.0
    box_flat_ratio: float = 0.1
    box_base_share: float = 0.5
    box_skirt_m: float = 0.05
    box_outlier_std: float = 2.0
    box_outlier_neighbors: int = 20
    depth_median_px: int = 5
    refine_poses: bool = True
    icp_voxel_m: float = 0.05
    icp_max_correspondence_m: float = 0.05
    icp_max_depth_m: float = 2.5
    icp_min_fitness: float = 0.3
    icp_max_step_m: float = 0.08
    icp_max_step_deg: float = 1.5
    icp_structure: bool = True
    icp_recapture_after: int = 3
    register_to_scan: bool = True
    thin_backing_m: float = 0.05

    def fuse_kwargs(self) -> dict:
        """The keyword arguments of ``fuse`` (every field but the pose refinement's and the
        boxes' backing)."""
        return {k: v for k, v in asdict(self).items()
                if k not in ("refine_poses", "depth_median_px", "register_to_scan", "thin_backing_m")
                and not k.startswith("icp_")}

    def odometry_kwargs(self) -> dict:
        """The keyword arguments of ``questmaps.objects.odometry.refine_poses``."""
        return {k.removeprefix("icp_"): v for k, v in asdict(self).items() if k.startswith("icp_")}

    def __post_init__(self) -> None:
        for key in ("voxel_m", "dbscan_eps", "spatial_radius_m"):
            if not getattr(self, key) > 0:
                raise InputError(f"object_map.{key} must be > 0, got {getattr(self, key)}")
        if self.depth_median_px < 0 or (self.depth_median_px > 1 and self.depth_median_px % 2 == 0):
            raise InputError(f"object_map.depth_median_px must be 0, 1 or an odd window, got {self.depth_median_px}")
        if not self.thin_backing_m >= 0:
            raise InputError(f"object_map.thin_backing_m must be >= 0 (0: off), got {self.thin_backing_m}")
        if self.max_depth_m is not None and not self.max_depth_m > 0:
            raise InputError(f"object_map.max_depth_m must be > 0 or null, got {self.max_depth_m}")
        if self.box_range_ratio != 0 and not self.box_range_ratio >= 1:
            raise InputError(f"object_map.box_range_ratio must be 0 (off) or >= 1, got {self.box_range_ratio}")
        if not 0 <= self.merge_overlap_volume_ratio <= 1:
            raise InputError("object_map.merge_overlap_volume_ratio must be in [0, 1] (0: off), got "
                             f"{self.merge_overlap_volume_ratio}")
        if not 0 <= self.merge_box_iou <= 1:
            raise InputError(f"object_map.merge_box_iou must be in [0, 1] (0: off), got {self.merge_box_iou}")
        if not self.box_flat_ratio >= 0:
            raise InputError(f"object_map.box_flat_ratio must be >= 0 (0: off), got {self.box_flat_ratio}")
        if not self.box_skirt_m >= 0:
            raise InputError(f"object_map.box_skirt_m must be >= 0 (0: off), got {self.box_skirt_m}")
        if not 0 <= self.box_base_share <= 1:
            raise InputError(f"object_map.box_base_share must be in [0, 1] (0: off), got {self.box_base_share}")
        if not self.box_outlier_std >= 0 or self.box_outlier_neighbors < 1:
            raise InputError("object_map.box_outlier_std must be >= 0 and box_outlier_neighbors >= 1, got "
                             f"{self.box_outlier_std} and {self.box_outlier_neighbors}")
        if self.icp_recapture_after < 0:
            raise InputError(f"object_map.icp_recapture_after must be >= 0 (0: off), got {self.icp_recapture_after}")
        if self.min_detections_alone < 0:
            raise InputError(f"object_map.min_detections_alone must be >= 0 (0: off), got {self.min_detections_alone}")
        if not -1.0 <= self.phys_bias <= 1.0:
            raise InputError(f"object_map.phys_bias must be in [-1, 1], got {self.phys_bias}")
