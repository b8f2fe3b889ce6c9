# One section per stage. Each dvc.yaml stage lists the keys it reads.
synth:
  out: data/scenes
  scenes: 100           # total scenes; split by seed range below
  seed: 0
  splits:               # fractions of scenes, in seed order
    train: 0.7
    val: 0.1
    test: 0.2
  min_rooms: 3
  max_rooms: 15
  two_storey_share: 0.15
  office_floor_share: 0.0  # share of office floors (questmaps.synth.office); 0 keeps the houses as they were
  # Generator styles kept out of training: tokens of questmaps.synth.style (curved_walls,
  # U_footprint, rotated, ...). Only the test split has them, in heldout_share of its scenes.
  heldout_styles: [curved_walls]
  heldout_share: 0.5
  threads: 0            # open3d ray-casting threads (0 = all cores)
  # Scan difficulty (questmaps.synth.generate.DEFAULT_DIFFICULTY): a number is fixed, a
  # [lo, hi] pair is drawn uniformly per scene (integers if both ends are integers).
  difficulty:
    points_target: 2000000          # rays per house (~ points returned)
    noise_sigma: [0.003, 0.015]     # m, range noise std (grows 10 %/m with range)
    outlier_share: [0.0, 0.01]      # points at a wrong range (a fifth float anywhere)
    mixed_pixel_share: [0.1, 0.6]   # depth-edge pixels interpolated between surfaces
    registration_sigma_m: [0.0, 0.01]    # m, per-station misalignment
    registration_sigma_deg: [0.0, 0.15]  # deg, per-station yaw misalignment
    window_return_share: [0.05, 0.4]     # rays that window glass returns
    max_range: [8.0, 20.0]          # m, scanner range (depth cameras ~8 m, lidars 20 m+)
    unscanned_room_share: 0.1       # probability that one room has no station
    ceiling_hole_share: 0.15        # probability of holes in the ceiling
    ceiling_holes: [1, 4]           # how many holes, when there are
    ceiling_hole_radius: [0.3, 1.2] # m, hole radius range
    scanners_per_room: [1, 2]       # stations per room (+1 in rooms over 40 m2)
    station_coverage: 0.9           # ... and more until this share of each room's floor is in sight, as survey crews plan (0: none; see questmaps.synth.stations)
    station_sight_m: 6.0            # ... within this distance (m) of a station

# More training houses for the segmenter (stage synth_extra): the synth settings above, seeds
# seed .. seed + scenes - 1 (after the benchmark's), every house in the train split.
synth_extra:
  out: data/scenes-extra
  scenes: 450
  seed: 100
  office_floors: 60         # office floors added to the extra training scenes (all plans but office_heldout)
  office_seed: 7000
  office_heldout: [ring_office]  # plans kept out of training: the held-out check on office floors

raster:
  cell: 0.05            # m per cell
  padding_m: 0.5        # margin around the scan's XY bounding box
  min_count: 1          # points needed to mark an occupancy cell (paper Eq. 1, see raster.py)
  ceiling_slice: [0.7, 0.9]
  floor_slice: [0.1, 0.3]
  default_height: 2.6   # used when a level has no ceiling
  image_size: 256       # segmenter input size, recorded in raster metadata (rasters keep the native cell)
  level_tilt: true      # level tilted scans (correct_tilt) when a scene has no given levels
  max_cells: 4000000    # largest level raster mapped (cells; 100 x 100 m at 5 cm): larger floors are refused

segmenter:
  profile: compact      # compact | paper (architectures below)
  mode: multi           # multi {D, O_ceiling, O_floor} | single (D only: the paper's ablation)
  image_size: 256       # px, square model input
  max_cell_m: 0.1       # coarsest model cell: larger rasters are tiled rather than shrunk further
  stitch_tiles: false   # instances cut by inner tile borders stitched across tiles (else dropped)
  epochs: 28            # ~165 s an epoch on one core for the 520 training houses: fits time_limit_s
  batch_size: 2
  lr: 0.001             # AdamW; the paper's 2e-4 learns too slowly from scratch on the CPU budget
  warmup_steps: 100
  seed: 0
  augment: true
  time_limit_s: 5400    # stop after the epoch that crosses this wall-clock budget (null: none)
  score_threshold: 0.5
  # Architecture overrides per profile (profile name -> ArchSpec fields): the profiles themselves
  # are questmaps.segment.maskrcnn.model.PROFILES; every checkpoint stores its resolved architecture.
  profiles: {}
  # Test-time augmentation (questmaps.segment.tta): the Mask R-CNN also sees mirrored / turned
  # rasters and the rooms found are voted. evaluate_tta measures it; map and hybrid use it when enabled.
  # Chosen on the validation houses (all 8 transforms, both classes voted: room AP 0.887 -> 0.906,
  # doorway AP 0.702 -> 0.802, room F1 0.896 -> 0.937, doorway F1 0.735 -> 0.744); with the model
  # now shipped: room AP 0.884 -> 0.906, doorway AP 0.711 -> 0.803 (benchmarks/tta_choice.py).
  # With levels turned onto their walls' axes (align below), the four quarter turns score as all
  # eight at half the passes (room / doorway AP 0.957 / 0.882 vs 0.958 / 0.885, F1 0.968 / 0.855
  # vs 0.968 / 0.848; benchmarks/align_choice.py), so the default runs four.
  tta:
    enabled: true
    transforms: [identity, rot90, rot180, rot270]
    classes: [room, transition]   # voted classes; the others come from the identity pass
    candidate_score: 0.3      # detections each pass contributes to the vote
    group_iou: 0.5            # mask IoU that makes two detections one instance
  # Each level turned onto its walls' axes before the Mask R-CNN sees it (questmaps.segment.align),
  # masks turned back: axis-aligned boxes fit rooms on the axes. Validation houses, shipped model
  # (benchmarks/align_choice.py): room / doorway AP 0.884 / 0.711 -> 0.966 / 0.842 without tta,
  # 0.906 / 0.803 -> 0.958 / 0.885 with all eight tta transforms, 0.887 / 0.787 -> 0.957 / 0.882
  # with the four of tta above (tta stays on: doorways gain 4 points, rooms lose 1).
  align:
    enabled: true
    min_angle_deg: 1.0        # levels closer than this to the axes go in as they are
    margin_m: 0.5             # the turned canvas reaches this far past the scanned cells
    max_directions: 1         # > 1: wings whose walls run in other directions each get a pass turned onto them (questmaps.segment.align)
    min_direction_share: 0.15 # ... a direction counts when this share of the wall cells follow it
    region_window_m: 3.0      # a cell belongs to the direction most walls within this follow
  # The training-free segmenter (questmaps.segment.geometric.segmenter); lengths in m, areas in m2.
  geometric:
    wall_gap_m: 0.4           # thickest wall: faces closer than this are one wall band
    line_m: 0.3               # slice occupancy counts on straight runs this long ...
    line_fill: 0.75           # ... and this full (drops scattered stray points)
    observed_window_m: 0.45   # window whose point count decides which cells were scanned
    neck_ratio: 0.7           # split at a neck narrower than this x the smaller room's inscribed radius
    max_opening_m: 2.5        # ... and no wider than this
    min_room_area_m2: 1.0
    door_width_m: [0.5, 2.5]  # length of a doorway with a lintel along its wall
    grow_m: 0.05              # rooms grow over the wall-face cells (GT rooms end at the face)
    door_margin_m: 0.15       # a transition reaches this far into both rooms (as the GT doorway regions)
  # Mask R-CNN + geometric fill-in (questmaps.segment.hybrid); chosen on the validation houses.
  hybrid:
    max_covered: 1.0          # a geometric room is considered when at most this share of it is in network rooms
    open_m: 0.3               # its unclaimed part, opened with a disk of this radius (no slivers; keeps 0.9 m hallways) ...
    min_room_m2: 3.0          # ... joins as a room when its largest piece has this much floor
    score_scale: 0.5          # joining instances rank below the network's
    add_doors: false          # geometric doorways too (raised transition AP on val, lowered F1)
  # Doorways from wall gaps (questmaps.segment.doorways): where two predicted rooms meet and the
  # floor slice shows a door-width gap in the wall between them, a doorway is added or a predicted
  # one confirmed, linked to exactly those two rooms.
  doorways:
    enabled: true
    add: true                 # add gaps no predicted doorway overlaps (scored add_score)
    confirm: true             # a predicted doorway on a gap scores at least confirm_score, linked to its two rooms
    room_score: 0.5           # rooms considered (an evaluation keeps low-score rooms for AP)
    add_score: 0.6
    confirm_score: 0.7
    confirm_iou: 0.3          # ... when its mask and the gap's overlap this much (IoU)
    one_per_pair: true        # add a gap only between rooms no doorway joins yet, the widest one
    band_m: 0.4               # a gap lies within this of both rooms
    min_width_m: 0.5          # gap seen along the wall (jambs and leaves narrow a 0.6 m door)
    max_width_m: 2.5
    min_floor_share: 0.5      # share of the gap with scan points (glass, unscanned walls show none)
    margin_m: 0.15            # the doorway mask reaches this far into each room (as the GT zone)
    flank_m: 0.3              # wall seen within this beyond both ends
    chance: 0.01              # the run of misses must be this unlikely for the wall's own hit rate ...
    window_m: 1.5             # ... read this far beside it
    max_lintel_share: 0.5     # at most this share of the gap with a lintel in the ceiling slice: doors
                              # with a lintel are the network's; gaps open floor to ceiling are not
    lone_rooms: true          # a room no doorway joins gets the network's best doorway candidate to a neighbour ...
    lone_min_score: 0.2       # ... scoring at least this (the network keeps candidates down to it) ...
    lone_score: 0.55          # ... and kept with this score
    corridor_rooms: true      # a room beside a corridor (an elongated room) that no doorway joins to it gets
    corridor_min_score: 0.1   # ... the network's best candidate between the two, scoring at least this ...
    corridor_score: 0.55      # ... kept with this score ...
    corridor_min_length_m: 7.5 # ... where the corridor's centre line is at least this long (not a short hallway)
    closed_doors: true        # closed doors from the scan: a door-wide stretch of wall whose face steps back (questmaps.segment.closed_doors) ...
    closed_min_step_m: 0.02   # ... by at least this (and 35 % of the wall's half-thickness) on every side seen ...
    closed_face_quantile: 0.35 # ... behind the face, read as this quantile of the wall's stretches (furniture stands in front)
  # Corridors the network saw in pieces (questmaps.segment.corridors): touching elongated room
  # detections, at least one of each two faint, joined into one room with its best piece's score.
  corridors:
    enabled: true
    min_score: 0.1            # pieces read down to this score (the network keeps them)
    contact_m: 1.0            # two pieces touch over at least this, with no wall between
    min_elongation: 3.0       # both at least this long for their width (area / widest inscribed diameter^2)
    # ... and corridors no kept room claims filled in from the scan: unclaimed scanned floor free of
    # walls, elongated, bordering rooms; joined to the elongated room it touches, else a room of its own
    fill: true
    fill_min_m2: 8.0          # at least this much floor
    fill_min_neighbours: 2    # kept rooms along it
    fill_hole_m2: 15.0        # unscanned patches under this inside it count as floor (shadows)
    fill_score: 0.6           # score of a corridor added on its own
  # Doorways from a second network fine-tuned at the raster's own cell size (questmaps.segment.twoscale):
  # the rooms stay the room network's. Used when enabled and the checkpoint file exists.
  doorway_network:
    enabled: true
    checkpoint: null          # null: models/segmenter-<profile>-<mode>-doorways.pt
    max_cell_m: 0.05          # the raster's own cell: large levels go through 256 px tiles
    tile_overlap: 0.5         # share of a tile its neighbour shares; 0.25 lost ring-floor doorway recall 0.692 -> 0.659
    stitch_tiles: false       # a doorway (<= 2.5 m, 50 px) is whole in some tile: stitching changed no figure, cost time
    tta: true                 # segmenter.tta's turns, doorways voted: without them doorway precision fell
                              # 0.896 -> 0.797 on the test houses, 0.872 -> 0.750 on 24 fresh houses
    transforms: null          # null: segmenter.tta.transforms; [identity, rot180] cost 4-5 points of doorway precision
                              # all eight (with the flips): doorway AP 0.907 -> 0.919 (test houses), 0.810 -> 0.818 (rings),
                              # F1 +0.4-0.6 points, and twice the doorway network's time (house10 segmentation 0.9-1.2 -> 1.8-2.1 s)
    proposals: null           # [before, after] the RPN's NMS per tile; null: the checkpoint's [500, 300]. [500, 150]:
                              # 12 % less network time, doorway AP 0.896 -> 0.886 (test houses), 0.699 -> 0.696 (rings)

labeler:
  variant: contrastive  # contrastive | logits | averaged | statistical | embedding | gnn (llm: evaluate only)
  variants: [contrastive, logits, averaged, statistical, embedding, gnn]  # the train_labeler matrix
  profile: compact      # compact (2 layers, trains on CPU) | paper (8 layers, 400 epochs, lr 1e-5)
  embedder: minilm      # minilm (bundled, 384-d) | clip (open_clip text tower, needs --clip-weights)
  clip_model: ViT-H-14
  epochs: null          # null: the profile's (compact 15, paper 400) / each baseline's own
  lr: null              # null: the profile's (compact 3e-4, paper 1e-5) / each baseline's own
  temperature: 0.5      # tau of the contrastive loss (paper)
  seed: 0               # data (tagger, furnished rooms) and model seed
  max_objects: 64       # more objects in a room are pooled (k-means) into this many tokens
  extra_rooms: 3000     # furnished training rooms added to the train-split scene rooms
  phrase_wording: auto  # auto (best averaged-baseline accuracy on val) | bare | article | photo | purpose
  furnished_test_rooms: 2000  # extra held-out furnished rooms (natural label frequencies) in evaluation
  tagger:               # questmaps.label.tagger: what the synthetic open-vocabulary tagger gets wrong
    miss_rate: 0.15
    wrong_rate: 0.07
    near_miss_rate: 0.15
    spurious_rate: 0.2
    duplicate_rate: 0.05
    attribute_rate: 0.35

map:
  segmenter: maskrcnn   # maskrcnn (models/segmenter-compact-multi.pt) | hybrid (+ geometric fill-in) | geometric | gt
  voxel_m: 0.05         # voxel size (m) of the cloud copy stored in the bundle (pictures, PLY)
  tagger_seed: 0        # synthetic scene folders: seed of the tagger that captions GT objects
  demo_seed: 7          # the house `questmaps demo` builds
  runtime: auto         # networks at map/query time: auto (ONNX Runtime if installed, else torch) | onnx | torch

frames:                 # questmaps.config.RenderConfig (questmaps.synth.render): posed RGB-D frames filmed in generated houses
  width: 320            # px
  height: 240
  fov_deg: 60.0         # horizontal field of view
  frames_per_room: 24
  camera_height_m: 1.45 # above the room's floor (hand-held)
  pitch_deg: -20.0      # mean downward tilt; +-12 deg as the walker looks round
  views_per_object: 3   # then frames of each object from directions spread round it (0: none)
  view_height_min_m: 1.0  # camera heights of those views above the floor
  view_height_max_m: 1.7
  depth_noise_sigma: 0.005  # m at 1 m, growing with depth squared
  missing_depth_share: 0.02 # pixels per frame with no depth (grazing surfaces first); glass, misses and > max_depth_m also none
  max_depth_m: 8.0
  depth_scale: 1000.0   # depth PNG units per metre (mm)
  pose_drift_m: 0.01    # reported-pose error std per sqrt(m walked): translation (z at a third)
  pose_drift_deg: 0.2   # ... rotation about the camera (yaw; roll/pitch at a quarter)
  seed: 0

# The 3D object map from posed RGB-D frames (questmaps.config.ObjectMapConfig):
# ConceptGraphs' mapping defaults (lengths in m); its 2D mask filters are the detect section's.
object_map:
  max_depth_m: null       # ignore depth beyond this (null: all depth)
  voxel_m: 0.025          # voxel size of every downsampling
  dbscan_eps: 0.1         # DBSCAN keeping the largest cluster of a detection / object
  dbscan_min_points: 10
  min_points: 16          # detections with fewer 3D points are dropped
  spatial_radius_m: 0.025 # a detection point overlaps an object with an object point this close
  phys_bias: 0.0          # score = (1 + bias) * spatial + (1 - bias) * visual
  sim_threshold: 1.2      # merge into the best object above this score, else a new object
  denoise_interval: 20    # frames between denoising passes (0: never)
  min_detections: 3       # final filter ...
  min_detections_alone: 2 # ... but objects seen this often are kept where their box meets no kept object's (0: off)
  min_object_points: 0
  merge_overlap: 0.7      # final post-merge: point overlap above this ...
  merge_cosine: 0.7       # ... and feature cosine above this (the box merge below)
  merge_overlap_cosine: 0.3 # the point-overlap merge's cosine (caption features; with clip features start from 0.7)
  merge_overlap_volume_ratio: 0.25 # ... where the cosine is under merge_cosine, the smaller box must hold this share of the larger's volume (0: off)
  merge_box_overlap: 0.5  # then alike pairs whose boxes overlap more than this share of the smaller (0: off)
  merge_box_iou: 0.4      # last, any pair whose boxes' 3D IoU exceeds this, whatever its features (0: off)
  box_range_ratio: 2.0    # boxes from the points seen within this x an object's near range (noise grows with range^2; 0: all)
  box_outlier_std: 2.0    # then open3d statistical outlier removal (std ratio; 0: off) ...
  box_outlier_neighbors: 20 # ... over this many neighbours
  box_flat_ratio: 0.1     # a box <= 15 cm tall whose points' central height spread is under this x its short side is a flat surface (a rug): median top, 2nd-percentile underside (0: off)
  box_base_share: 0.5     # an object taller than 15 cm with this share of its points within 4 cm of its underside is a rug with furniture on it (one mask): its box is that layer (0: off)
  box_skirt_m: 0.05       # an object taller than 15 cm on a floor keeps only the points of its bottom 10 cm inside the footprint of its points above, grown by this (m): mask bleed and a rug it stands on stay out of its box (0: off)
  depth_median_px: 5      # median filter of each frame's depth (px, odd; 0: off) before ICP and lifting
  refine_poses: true      # frame-to-model point-to-plane ICP (open3d) against the depth fused so far
  icp_voxel_m: 0.05       # its downsampling
  icp_max_correspondence_m: 0.05  # inlier distance (a first pass at twice it)
  icp_max_depth_m: 2.5    # farther depth left out (its noise grows with depth squared)
  icp_min_fitness: 0.3    # a registration explaining less of the frame is not taken ...
  icp_max_step_m: 0.08    # ... nor one moving the pose more than this
  icp_max_step_deg: 1.5
  icp_structure: true     # first line each frame's heading up with the wall directions seen so far
  icp_recapture_after: 3  # against the scan: after this many frames in a row not registered, search as far as the pose may have drifted (0: off)
  register_to_scan: true  # with a scene folder's scan: register each frame against the scan instead (no drift)
  thin_backing_m: 0.05    # ... and a box thinner than this reaches back to the scan's surface behind it (a picture to its wall; 0: off)

# Where the DAG's scenes come from (questmaps.datasets.importer.DatasetConfig): generated
# (source: synth, the synth section) or imported from a licensed dataset you hold.
dataset:
  source: synth         # synth | matterport3d | structured3d | scannet
  root: ""              # the dataset's folder (imports only), e.g. /data/matterport3d/v1/scans
  out: data/scenes      # scene folders + scenes.parquet (the same place synth writes)
  scenes: []            # scene ids to import (empty: all found under root)
  split: ""             # import only this split (empty: all)
  density: 500.0        # points per m2 sampled from meshes (Matterport3D)
  voxel_m: 0.02         # m, thinning of back-projected / supplied clouds (0: keep all)
  frames: true          # convert the posed RGB-D frames into each scene's frames/
  frame_stride: 10      # every n-th frame (Matterport3D, ScanNet)
  max_frames: 0         # at most this many frames per scene (0: no limit)
  annotations: data/annotations/matterport3d   # door annotations (<scan>.geojson), when there
  perspective_depth: z  # Structured3D perspective depth: z (along the optical axis) or ray (length)

# questmaps serve: the map viewer (questmaps.serve)
serve:
  host: 127.0.0.1         # loopback unless told otherwise (--host)
  port: 8000
  max_query_chars: 200    # longer queries: 422
  max_top_k: 50
  objects_per_room: 5
  cloud_max_points: 200000  # the 3D view's cloud is subsampled to this many points

detections:             # questmaps.config.DetectConfig: per-frame masks + features for the object map
  masks: render         # render (generated frames, with faults) | provided (instance PNGs) | sam (checkpoint file)
  features: caption     # caption (tagger captions -> bundled sentence encoder) | clip (open_clip crops, weights file)
  min_mask_px: 25       # ConceptGraphs' mask filters: fewer pixels (or valid-depth pixels) dropped
  max_box_frac: 1.0     # boxes over this share of the image dropped (1.0: off; ConceptGraphs' 0.5 drops close-ups)
  min_confidence: 0.25
  background: [wall, floor, ceiling]  # masks captioned so dropped (the clip vocabulary has them)
  render:               # faults of the render masks (rates per mask)
    seed: 0
    miss_small_rate: 0.3  # objects under small_px pixels missed
    small_px: 300
    partial_rate: 0.1     # only partial_keep of the mask kept
    partial_keep: [0.4, 0.8]
    split_rate: 0.08      # over-segmentation: split in two
    merge_rate: 0.05      # under-segmentation: merged with a touching neighbour
  provided:
    folder: null          # <frame id>.png instance images; null: the frames' own instances/
  sam:
    checkpoint: null      # e.g. sam_vit_h_4b8939.pth (user-supplied)
    model_type: vit_h
    device: cpu
    points_per_side: 32
    pred_iou_thresh: 0.88
    stability_score_thresh: 0.95
  caption:                # the synthetic tagger's confusion of generated objects' categories
    seed: 0
    wrong_rate: 0.07
    near_miss_rate: 0.15
    attribute_rate: 0.35
  clip:
    weights: null         # open_clip weights file (user-supplied), e.g. ViT-H-14 laion2b_s32b_b79k
    model_name: ViT-H-14
    pad_px: 20            # box crop padding (ConceptGraphs)
