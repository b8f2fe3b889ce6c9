# One section per stage. Each dvc.yaml stage lists the keys it reads.
synth:
  out: data/scenes
  scenes: 60            # total scenes; split by seed range below
  seed: 0
  splits:               # fractions of scenes, in seed order
    train: 0.7
    val: 0.1
    test: 0.2
  min_rooms: 3
  max_rooms: 15
  two_storey_share: 0.15
  # Generator styles kept out of training (held-out test on them): see questmaps.synth docs.
  heldout_styles: [curved_walls]
  difficulty:
    points_target: 2000000      # approximate points per house
    noise_sigma: [0.003, 0.015] # m, range sampled per house
    outlier_share: [0.0, 0.01]
    unscanned_room_share: 0.1   # share of scenes with one room never scanned
    ceiling_hole_share: 0.15    # share of scenes with holes in the ceiling
    scanners_per_room: [1, 2]

raster:
  cell: 0.05            # m per cell
  padding_m: 0.5        # margin around the scan's XY bounding box
  min_count: 1          # points needed to mark an occupancy cell (paper Eq. 1, see raster.py)
  ceiling_slice: [0.7, 0.9]
  floor_slice: [0.1, 0.3]
  default_height: 2.6   # used when a level has no ceiling

segmenter:
  name: maskrcnn        # maskrcnn | geometric
  profile: compact      # compact | paper
  mode: multi           # multi | single
  image_size: 256
  epochs: 30
  batch_size: 2
  lr: 0.0002
  seed: 0
  score_threshold: 0.5
  nms: 0.5

labeler:
  variant: contrastive  # contrastive | logits | averaged | statistical | embedding | gnn | llm
  profile: compact      # compact | paper
  embedder: minilm      # minilm | clip (needs a weights file)
  epochs: 60
  lr: 0.0003
  temperature: 0.5
  seed: 0
  max_objects: 64

map:
  segmenter: maskrcnn
