# The benchmark DAG. Each stage runs one Prefect flow and lists the params.yaml keys it reads.
stages:
  synth:
    cmd: python -m flows.synth --out data/scenes
    deps:
      - flows/closure.py
      - flows/common.py
      - flows/synth.py
      - questmaps/__init__.py
      - questmaps/config
      - questmaps/data
      - questmaps/datasets
      - questmaps/embed/__init__.py
      - questmaps/embed/minibert.py
      - questmaps/embed/phrases.py
      - questmaps/embed/text.py
      - questmaps/errors.py
      - questmaps/io
      - questmaps/label/__init__.py
      - questmaps/label/checkpoint.py
      - questmaps/label/data.py
      - questmaps/label/fit.py
      - questmaps/label/gnn.py
      - questmaps/label/labeler.py
      - questmaps/label/model.py
      - questmaps/label/registry.py
      - questmaps/label/room_types.py
      - questmaps/label/sentence_mlp.py
      - questmaps/label/statistical.py
      - questmaps/label/tagger.py
      - questmaps/levels.py
      - questmaps/o3d.py
      - questmaps/objects/__init__.py
      - questmaps/objects/assign.py
      - questmaps/objects/detections.py
      - questmaps/objects/table.py
      - questmaps/raster
      - questmaps/runtime.py
      - questmaps/scaleout.py
      - questmaps/scene.py
      - questmaps/segment/__init__.py
      - questmaps/segment/types.py
      - questmaps/synth/__init__.py
      - questmaps/synth/build.py
      - questmaps/synth/colors.py
      - questmaps/synth/difficulty.py
      - questmaps/synth/doors.py
      - questmaps/synth/footprint.py
      - questmaps/synth/furnish.py
      - questmaps/synth/generate.py
      - questmaps/synth/geom.py
      - questmaps/synth/house.py
      - questmaps/synth/layout.py
      - questmaps/synth/mesh.py
      - questmaps/synth/office.py
      - questmaps/synth/partition.py
      - questmaps/synth/priors.py
      - questmaps/synth/program.py
      - questmaps/synth/scan.py
      - questmaps/synth/scan_effects.py
      - questmaps/synth/stairs.py
      - questmaps/synth/stations.py
      - questmaps/synth/storey.py
      - questmaps/synth/style.py
      - questmaps/viz/__init__.py
      - questmaps/viz/raster_preview.py
    params:
      - synth
      - synth_extra
      - dataset
    outs:
      - data/scenes

  synth_extra:
    cmd: python -m flows.synth --extra --out data/scenes-extra
    deps:
      - flows/closure.py
      - flows/common.py
      - flows/synth.py
      - questmaps/__init__.py
      - questmaps/config
      - questmaps/data
      - questmaps/datasets
      - questmaps/embed/__init__.py
      - questmaps/embed/minibert.py
      - questmaps/embed/phrases.py
      - questmaps/embed/text.py
      - questmaps/errors.py
      - questmaps/io
      - questmaps/label/__init__.py
      - questmaps/label/checkpoint.py
      - questmaps/label/data.py
      - questmaps/label/fit.py
      - questmaps/label/gnn.py
      - questmaps/label/labeler.py
      - questmaps/label/model.py
      - questmaps/label/registry.py
      - questmaps/label/room_types.py
      - questmaps/label/sentence_mlp.py
      - questmaps/label/statistical.py
      - questmaps/label/tagger.py
      - questmaps/levels.py
      - questmaps/o3d.py
      - questmaps/objects/__init__.py
      - questmaps/objects/assign.py
      - questmaps/objects/detections.py
      - questmaps/objects/table.py
      - questmaps/raster
      - questmaps/runtime.py
      - questmaps/scaleout.py
      - questmaps/scene.py
      - questmaps/segment/__init__.py
      - questmaps/segment/types.py
      - questmaps/synth/__init__.py
      - questmaps/synth/build.py
      - questmaps/synth/colors.py
      - questmaps/synth/difficulty.py
      - questmaps/synth/doors.py
      - questmaps/synth/footprint.py
      - questmaps/synth/furnish.py
      - questmaps/synth/generate.py
      - questmaps/synth/geom.py
      - questmaps/synth/house.py
      - questmaps/synth/layout.py
      - questmaps/synth/mesh.py
      - questmaps/synth/office.py
      - questmaps/synth/partition.py
      - questmaps/synth/priors.py
      - questmaps/synth/program.py
      - questmaps/synth/scan.py
      - questmaps/synth/scan_effects.py
      - questmaps/synth/stairs.py
      - questmaps/synth/stations.py
      - questmaps/synth/storey.py
      - questmaps/synth/style.py
      - questmaps/viz/__init__.py
      - questmaps/viz/raster_preview.py
    params:
      - synth
      - synth_extra
      - dataset
    outs:
      - data/scenes-extra

  rasterize:
    cmd: python -m flows.rasterize --scenes data/scenes --out data/rasters && python -m flows.rasterize --scenes data/scenes-extra --out data/rasters-extra
    deps:
      - data/scenes
      - data/scenes-extra
      - flows/closure.py
      - flows/common.py
      - flows/rasterize.py
      - questmaps/__init__.py
      - questmaps/config
      - questmaps/data
      - questmaps/errors.py
      - questmaps/io/__init__.py
      - questmaps/io/atomic.py
      - questmaps/io/scene_folder.py
      - questmaps/io/schema.py
      - questmaps/levels.py
      - questmaps/raster
      - questmaps/scaleout.py
      - questmaps/scene.py
      - questmaps/viz/__init__.py
      - questmaps/viz/raster_preview.py
    params:
      - raster
    outs:
      - data/rasters
      - data/rasters-extra

  train_segmenter:
    matrix:
      mode: [multi, single]
    cmd: python -m flows.train_segmenter --scenes data/scenes --rasters data/rasters --extra-scenes data/scenes-extra --extra-rasters data/rasters-extra --mode ${item.mode} --threads 1 --out models/segmenter-compact-${item.mode}.pt
    deps:
      - data/rasters
      - data/rasters-extra
      - data/scenes
      - data/scenes-extra
      - flows/closure.py
      - flows/common.py
      - flows/train_segmenter.py
      - questmaps/__init__.py
      - questmaps/config
      - questmaps/data
      - questmaps/errors.py
      - questmaps/io/__init__.py
      - questmaps/io/atomic.py
      - questmaps/io/scene_folder.py
      - questmaps/io/schema.py
      - questmaps/levels.py
      - questmaps/metrics/__init__.py
      - questmaps/metrics/segmentation.py
      - questmaps/raster
      - questmaps/runtime.py
      - questmaps/scene.py
      - questmaps/segment/__init__.py
      - questmaps/segment/maskrcnn/__init__.py
      - questmaps/segment/maskrcnn/checkpoint.py
      - questmaps/segment/maskrcnn/dataset.py
      - questmaps/segment/maskrcnn/distributed.py
      - questmaps/segment/maskrcnn/export.py
      - questmaps/segment/maskrcnn/model.py
      - questmaps/segment/maskrcnn/crops.py
      - questmaps/segment/maskrcnn/predict.py
      - questmaps/segment/maskrcnn/spec.py
      - questmaps/segment/maskrcnn/stitch.py
      - questmaps/segment/maskrcnn/train.py
      - questmaps/segment/maskrcnn/vision.py
      - questmaps/segment/polygons.py
      - questmaps/segment/types.py
      - questmaps/tracking.py
      - questmaps/viz/__init__.py
      - questmaps/viz/raster_preview.py
    params:
      - raster
      - segmenter.profile
      - segmenter.image_size
      - segmenter.max_cell_m
      - segmenter.epochs
      - segmenter.batch_size
      - segmenter.lr
      - segmenter.warmup_steps
      - segmenter.seed
      - segmenter.augment
      - segmenter.time_limit_s
      - segmenter.score_threshold
      - segmenter.profiles
    outs:
      - models/segmenter-compact-${item.mode}.pt:
          cache: false

  evaluate_segmenter:
    matrix:
      mode: [multi, single]
    cmd: python -m flows.evaluate_segmenter --scenes data/scenes --rasters data/rasters --segmenter ${item.mode} --out metrics/segmenter-${item.mode}.json --plots plots/segmenter-${item.mode}
    deps:
      - data/rasters
      - data/scenes
      - flows/closure.py
      - flows/common.py
      - flows/evaluate_segmenter.py
      - models/segmenter-compact-${item.mode}.pt
      - questmaps/__init__.py
      - questmaps/config
      - questmaps/data
      - questmaps/errors.py
      - questmaps/io/__init__.py
      - questmaps/io/atomic.py
      - questmaps/io/scene_folder.py
      - questmaps/io/schema.py
      - questmaps/levels.py
      - questmaps/metrics/__init__.py
      - questmaps/metrics/segmentation.py
      - questmaps/raster
      - questmaps/runtime.py
      - questmaps/scene.py
      - questmaps/segment/__init__.py
      - questmaps/segment/align.py
      - questmaps/segment/build.py
      - questmaps/segment/closed_doors.py
      - questmaps/segment/corridors.py
      - questmaps/segment/doorways.py
      - questmaps/segment/evaluate.py
      - questmaps/segment/geometric
      - questmaps/segment/gt.py
      - questmaps/segment/hybrid.py
      - questmaps/segment/maskrcnn/__init__.py
      - questmaps/segment/maskrcnn/checkpoint.py
      - questmaps/segment/maskrcnn/dataset.py
      - questmaps/segment/maskrcnn/export.py
      - questmaps/segment/maskrcnn/model.py
      - questmaps/segment/maskrcnn/crops.py
      - questmaps/segment/maskrcnn/predict.py
      - questmaps/segment/maskrcnn/spec.py
      - questmaps/segment/maskrcnn/stitch.py
      - questmaps/segment/maskrcnn/vision.py
      - questmaps/segment/polygons.py
      - questmaps/segment/tta.py
      - questmaps/segment/twoscale.py
      - questmaps/segment/types.py
      - questmaps/segment/wall_pairs.py
      - questmaps/tracking.py
      - questmaps/viz/__init__.py
      - questmaps/viz/raster_preview.py
      - questmaps/viz/segmentation.py
    params:
      - raster
      - segmenter
      - map.segmenter
      - map.runtime
    metrics:
      - metrics/segmenter-${item.mode}.json:
          cache: false
    plots:
      - plots/segmenter-${item.mode}

  evaluate_geometric:
    cmd: python -m flows.evaluate_segmenter --scenes data/scenes --rasters data/rasters --segmenter geometric --out metrics/segmenter-geometric.json --plots plots/segmenter-geometric
    deps:
      - data/rasters
      - data/scenes
      - flows/closure.py
      - flows/common.py
      - flows/evaluate_segmenter.py
      - questmaps/__init__.py
      - questmaps/config
      - questmaps/data
      - questmaps/errors.py
      - questmaps/io/__init__.py
      - questmaps/io/atomic.py
      - questmaps/io/scene_folder.py
      - questmaps/io/schema.py
      - questmaps/levels.py
      - questmaps/metrics/__init__.py
      - questmaps/metrics/segmentation.py
      - questmaps/raster
      - questmaps/runtime.py
      - questmaps/scene.py
      - questmaps/segment/__init__.py
      - questmaps/segment/align.py
      - questmaps/segment/build.py
      - questmaps/segment/closed_doors.py
      - questmaps/segment/corridors.py
      - questmaps/segment/doorways.py
      - questmaps/segment/evaluate.py
      - questmaps/segment/geometric
      - questmaps/segment/gt.py
      - questmaps/segment/hybrid.py
      - questmaps/segment/maskrcnn/__init__.py
      - questmaps/segment/maskrcnn/checkpoint.py
      - questmaps/segment/maskrcnn/dataset.py
      - questmaps/segment/maskrcnn/export.py
      - questmaps/segment/maskrcnn/model.py
      - questmaps/segment/maskrcnn/crops.py
      - questmaps/segment/maskrcnn/predict.py
      - questmaps/segment/maskrcnn/spec.py
      - questmaps/segment/maskrcnn/stitch.py
      - questmaps/segment/maskrcnn/vision.py
      - questmaps/segment/polygons.py
      - questmaps/segment/tta.py
      - questmaps/segment/twoscale.py
      - questmaps/segment/types.py
      - questmaps/segment/wall_pairs.py
      - questmaps/tracking.py
      - questmaps/viz/__init__.py
      - questmaps/viz/raster_preview.py
      - questmaps/viz/segmentation.py
    params:
      - raster
      - segmenter
      - map.segmenter
      - map.runtime
    metrics:
      - metrics/segmenter-geometric.json:
          cache: false
    plots:
      - plots/segmenter-geometric

  evaluate_hybrid:
    cmd: python -m flows.evaluate_segmenter --scenes data/scenes --rasters data/rasters --segmenter hybrid --out metrics/segmenter-hybrid.json --plots plots/segmenter-hybrid
    deps:
      - data/rasters
      - data/scenes
      - flows/closure.py
      - flows/common.py
      - flows/evaluate_segmenter.py
      - models/segmenter-compact-multi-doorways.pt
      - models/segmenter-compact-multi.pt
      - questmaps/__init__.py
      - questmaps/config
      - questmaps/data
      - questmaps/errors.py
      - questmaps/io/__init__.py
      - questmaps/io/atomic.py
      - questmaps/io/scene_folder.py
      - questmaps/io/schema.py
      - questmaps/levels.py
      - questmaps/metrics/__init__.py
      - questmaps/metrics/segmentation.py
      - questmaps/raster
      - questmaps/runtime.py
      - questmaps/scene.py
      - questmaps/segment/__init__.py
      - questmaps/segment/align.py
      - questmaps/segment/build.py
      - questmaps/segment/closed_doors.py
      - questmaps/segment/corridors.py
      - questmaps/segment/doorways.py
      - questmaps/segment/evaluate.py
      - questmaps/segment/geometric
      - questmaps/segment/gt.py
      - questmaps/segment/hybrid.py
      - questmaps/segment/maskrcnn/__init__.py
      - questmaps/segment/maskrcnn/checkpoint.py
      - questmaps/segment/maskrcnn/dataset.py
      - questmaps/segment/maskrcnn/export.py
      - questmaps/segment/maskrcnn/model.py
      - questmaps/segment/maskrcnn/crops.py
      - questmaps/segment/maskrcnn/predict.py
      - questmaps/segment/maskrcnn/spec.py
      - questmaps/segment/maskrcnn/stitch.py
      - questmaps/segment/maskrcnn/vision.py
      - questmaps/segment/polygons.py
      - questmaps/segment/tta.py
      - questmaps/segment/twoscale.py
      - questmaps/segment/types.py
      - questmaps/segment/wall_pairs.py
      - questmaps/tracking.py
      - questmaps/viz/__init__.py
      - questmaps/viz/raster_preview.py
      - questmaps/viz/segmentation.py
    params:
      - raster
      - segmenter
      - map.segmenter
      - map.runtime
    metrics:
      - metrics/segmenter-hybrid.json:
          cache: false
    plots:
      - plots/segmenter-hybrid

  evaluate_tta:
    cmd: python -m flows.evaluate_segmenter --scenes data/scenes --rasters data/rasters --segmenter tta --out metrics/segmenter-tta.json --plots plots/segmenter-tta
    deps:
      - data/rasters
      - data/scenes
      - flows/closure.py
      - flows/common.py
      - flows/evaluate_segmenter.py
      - models/segmenter-compact-multi.pt
      - questmaps/__init__.py
      - questmaps/config
      - questmaps/data
      - questmaps/errors.py
      - questmaps/io/__init__.py
      - questmaps/io/atomic.py
      - questmaps/io/scene_folder.py
      - questmaps/io/schema.py
      - questmaps/levels.py
      - questmaps/metrics/__init__.py
      - questmaps/metrics/segmentation.py
      - questmaps/raster
      - questmaps/runtime.py
      - questmaps/scene.py
      - questmaps/segment/__init__.py
      - questmaps/segment/align.py
      - questmaps/segment/build.py
      - questmaps/segment/closed_doors.py
      - questmaps/segment/corridors.py
      - questmaps/segment/doorways.py
      - questmaps/segment/evaluate.py
      - questmaps/segment/geometric
      - questmaps/segment/gt.py
      - questmaps/segment/hybrid.py
      - questmaps/segment/maskrcnn/__init__.py
      - questmaps/segment/maskrcnn/checkpoint.py
      - questmaps/segment/maskrcnn/dataset.py
      - questmaps/segment/maskrcnn/export.py
      - questmaps/segment/maskrcnn/model.py
      - questmaps/segment/maskrcnn/crops.py
      - questmaps/segment/maskrcnn/predict.py
      - questmaps/segment/maskrcnn/spec.py
      - questmaps/segment/maskrcnn/stitch.py
      - questmaps/segment/maskrcnn/vision.py
      - questmaps/segment/polygons.py
      - questmaps/segment/tta.py
      - questmaps/segment/twoscale.py
      - questmaps/segment/types.py
      - questmaps/segment/wall_pairs.py
      - questmaps/tracking.py
      - questmaps/viz/__init__.py
      - questmaps/viz/raster_preview.py
      - questmaps/viz/segmentation.py
    params:
      - raster
      - segmenter
      - map.segmenter
      - map.runtime
    metrics:
      - metrics/segmenter-tta.json:
          cache: false
    plots:
      - plots/segmenter-tta

  # The alignment ablation: the default segmenter with the levels left as scanned.
  evaluate_unaligned:
    cmd: python -m flows.evaluate_segmenter --scenes data/scenes --rasters data/rasters --segmenter tta --no-align --out metrics/segmenter-tta-unaligned.json --plots plots/segmenter-tta-unaligned
    deps:
      - data/rasters
      - data/scenes
      - flows/closure.py
      - flows/common.py
      - flows/evaluate_segmenter.py
      - models/segmenter-compact-multi.pt
      - questmaps/__init__.py
      - questmaps/config
      - questmaps/data
      - questmaps/errors.py
      - questmaps/io/__init__.py
      - questmaps/io/atomic.py
      - questmaps/io/scene_folder.py
      - questmaps/io/schema.py
      - questmaps/levels.py
      - questmaps/metrics/__init__.py
      - questmaps/metrics/segmentation.py
      - questmaps/raster
      - questmaps/runtime.py
      - questmaps/scene.py
      - questmaps/segment/__init__.py
      - questmaps/segment/align.py
      - questmaps/segment/build.py
      - questmaps/segment/closed_doors.py
      - questmaps/segment/corridors.py
      - questmaps/segment/doorways.py
      - questmaps/segment/evaluate.py
      - questmaps/segment/geometric
      - questmaps/segment/gt.py
      - questmaps/segment/hybrid.py
      - questmaps/segment/maskrcnn/__init__.py
      - questmaps/segment/maskrcnn/checkpoint.py
      - questmaps/segment/maskrcnn/dataset.py
      - questmaps/segment/maskrcnn/export.py
      - questmaps/segment/maskrcnn/model.py
      - questmaps/segment/maskrcnn/crops.py
      - questmaps/segment/maskrcnn/predict.py
      - questmaps/segment/maskrcnn/spec.py
      - questmaps/segment/maskrcnn/stitch.py
      - questmaps/segment/maskrcnn/vision.py
      - questmaps/segment/polygons.py
      - questmaps/segment/tta.py
      - questmaps/segment/twoscale.py
      - questmaps/segment/types.py
      - questmaps/segment/wall_pairs.py
      - questmaps/tracking.py
      - questmaps/viz/__init__.py
      - questmaps/viz/raster_preview.py
      - questmaps/viz/segmentation.py
    params:
      - raster
      - segmenter
      - map.segmenter
      - map.runtime
    metrics:
      - metrics/segmenter-tta-unaligned.json:
          cache: false
    plots:
      - plots/segmenter-tta-unaligned

  train_labeler:
    matrix:
      variant: [contrastive, logits, averaged, statistical, embedding, gnn]
    cmd: python -m flows.train_labeler --scenes data/scenes --variant ${item.variant} --out models/trained/labeler-${item.variant}.pt
    deps:
      - data/scenes
      - flows/closure.py
      - flows/common.py
      - flows/train_labeler.py
      - questmaps/__init__.py
      - questmaps/config
      - questmaps/data
      - questmaps/embed/__init__.py
      - questmaps/embed/minibert.py
      - questmaps/embed/phrases.py
      - questmaps/embed/text.py
      - questmaps/errors.py
      - questmaps/io/__init__.py
      - questmaps/io/atomic.py
      - questmaps/io/scene_folder.py
      - questmaps/io/schema.py
      - questmaps/label/__init__.py
      - questmaps/label/checkpoint.py
      - questmaps/label/data.py
      - questmaps/label/encoder_fit.py
      - questmaps/label/fit.py
      - questmaps/label/gnn.py
      - questmaps/label/labeler.py
      - questmaps/label/model.py
      - questmaps/label/pooling.py
      - questmaps/label/registry.py
      - questmaps/label/room_types.py
      - questmaps/label/sentence_mlp.py
      - questmaps/label/statistical.py
      - questmaps/label/tagger.py
      - questmaps/label/train.py
      - questmaps/levels.py
      - questmaps/objects/__init__.py
      - questmaps/objects/assign.py
      - questmaps/objects/detections.py
      - questmaps/objects/table.py
      - questmaps/raster
      - questmaps/runtime.py
      - questmaps/scene.py
      - questmaps/segment/__init__.py
      - questmaps/segment/types.py
      - questmaps/synth/__init__.py
      - questmaps/synth/furnish.py
      - questmaps/synth/priors.py
      - questmaps/tracking.py
      - questmaps/viz/__init__.py
      - questmaps/viz/raster_preview.py
    params:
      - labeler
    outs:
      - models/trained/labeler-${item.variant}.pt

  evaluate_labeler:
    cmd: python -m flows.evaluate_labeler --scenes data/scenes --objects data/objects --models models/trained --out metrics/labeler.json --plots plots/labeler
    deps:
      - data/objects
      - data/scenes
      - flows/closure.py
      - flows/common.py
      - flows/evaluate_labeler.py
      - models/trained/labeler-averaged.pt
      - models/trained/labeler-contrastive.pt
      - models/trained/labeler-embedding.pt
      - models/trained/labeler-gnn.pt
      - models/trained/labeler-logits.pt
      - models/trained/labeler-statistical.pt
      - questmaps/__init__.py
      - questmaps/config
      - questmaps/data
      - questmaps/embed/__init__.py
      - questmaps/embed/minibert.py
      - questmaps/embed/phrases.py
      - questmaps/embed/text.py
      - questmaps/errors.py
      - questmaps/io/__init__.py
      - questmaps/io/atomic.py
      - questmaps/io/scene_folder.py
      - questmaps/io/schema.py
      - questmaps/label/__init__.py
      - questmaps/label/checkpoint.py
      - questmaps/label/data.py
      - questmaps/label/evaluate.py
      - questmaps/label/fit.py
      - questmaps/label/gnn.py
      - questmaps/label/labeler.py
      - questmaps/label/llm.py
      - questmaps/label/model.py
      - questmaps/label/pooling.py
      - questmaps/label/registry.py
      - questmaps/label/room_types.py
      - questmaps/label/sentence_mlp.py
      - questmaps/label/statistical.py
      - questmaps/label/tagger.py
      - questmaps/levels.py
      - questmaps/metrics/__init__.py
      - questmaps/metrics/labeling.py
      - questmaps/objects/__init__.py
      - questmaps/objects/assign.py
      - questmaps/objects/detections.py
      - questmaps/objects/table.py
      - questmaps/raster
      - questmaps/runtime.py
      - questmaps/scene.py
      - questmaps/segment/__init__.py
      - questmaps/segment/types.py
      - questmaps/synth/__init__.py
      - questmaps/synth/furnish.py
      - questmaps/synth/priors.py
      - questmaps/tracking.py
      - questmaps/viz/__init__.py
      - questmaps/viz/raster_preview.py
    params:
      - labeler
    metrics:
      - metrics/labeler.json:
          cache: false
    plots:
      - plots/labeler

  object_map:
    cmd: python -m flows.object_map --scenes data/scenes --out data/objects --splits train val test
    deps:
      - data/scenes
      - flows/closure.py
      - flows/common.py
      - flows/object_map.py
      - questmaps/__init__.py
      - questmaps/config
      - questmaps/data
      - questmaps/embed
      - questmaps/errors.py
      - questmaps/io/__init__.py
      - questmaps/io/atomic.py
      - questmaps/io/frames.py
      - questmaps/io/frames_index.py
      - questmaps/io/scene_folder.py
      - questmaps/io/schema.py
      - questmaps/label/__init__.py
      - questmaps/label/checkpoint.py
      - questmaps/label/data.py
      - questmaps/label/fit.py
      - questmaps/label/gnn.py
      - questmaps/label/labeler.py
      - questmaps/label/model.py
      - questmaps/label/registry.py
      - questmaps/label/room_types.py
      - questmaps/label/sentence_mlp.py
      - questmaps/label/statistical.py
      - questmaps/label/tagger.py
      - questmaps/levels.py
      - questmaps/o3d.py
      - questmaps/objects/__init__.py
      - questmaps/objects/assign.py
      - questmaps/objects/boxes.py
      - questmaps/objects/detect.py
      - questmaps/objects/detect_config.py
      - questmaps/objects/detections.py
      - questmaps/objects/export.py
      - questmaps/objects/features.py
      - questmaps/objects/fusion.py
      - questmaps/objects/lift.py
      - questmaps/objects/masks.py
      - questmaps/objects/odometry.py
      - questmaps/objects/records.py
      - questmaps/objects/support.py
      - questmaps/objects/table.py
      - questmaps/raster
      - questmaps/runtime.py
      - questmaps/scaleout.py
      - questmaps/scene.py
      - questmaps/segment/__init__.py
      - questmaps/segment/types.py
      - questmaps/synth/__init__.py
      - questmaps/synth/build.py
      - questmaps/synth/colors.py
      - questmaps/synth/doors.py
      - questmaps/synth/footprint.py
      - questmaps/synth/furnish.py
      - questmaps/synth/geom.py
      - questmaps/synth/house.py
      - questmaps/synth/layout.py
      - questmaps/synth/mesh.py
      - questmaps/synth/office.py
      - questmaps/synth/partition.py
      - questmaps/synth/priors.py
      - questmaps/synth/program.py
      - questmaps/synth/render.py
      - questmaps/synth/render_folders.py
      - questmaps/synth/scan.py
      - questmaps/synth/scan_effects.py
      - questmaps/synth/stairs.py
      - questmaps/synth/storey.py
      - questmaps/synth/style.py
      - questmaps/synth/views.py
      - questmaps/synth/walk.py
      - questmaps/viz/__init__.py
      - questmaps/viz/raster_preview.py
    params:
      - frames
      - detections
      - object_map
      - map.runtime
    outs:
      - data/objects

  evaluate_end_to_end:
    cmd: python -m flows.evaluate_end_to_end --scenes data/scenes --rasters data/rasters --objects data/objects --models models/trained --out metrics/end_to_end.json --plots plots/end_to_end
    deps:
      - data/objects
      - data/rasters
      - data/scenes
      - flows/closure.py
      - flows/common.py
      - flows/evaluate_end_to_end.py
      - flows/evaluate_labeler.py
      - models/segmenter-compact-multi-doorways.pt
      - models/segmenter-compact-multi.pt
      - models/segmenter-compact-single.pt
      - models/trained/labeler-averaged.pt
      - models/trained/labeler-contrastive.pt
      - models/trained/labeler-embedding.pt
      - models/trained/labeler-gnn.pt
      - models/trained/labeler-logits.pt
      - models/trained/labeler-statistical.pt
      - questmaps/__init__.py
      - questmaps/config
      - questmaps/data
      - questmaps/embed
      - questmaps/errors.py
      - questmaps/io
      - questmaps/label/__init__.py
      - questmaps/label/build.py
      - questmaps/label/checkpoint.py
      - questmaps/label/data.py
      - questmaps/label/evaluate.py
      - questmaps/label/fit.py
      - questmaps/label/gnn.py
      - questmaps/label/labeler.py
      - questmaps/label/llm.py
      - questmaps/label/model.py
      - questmaps/label/onnx_labeler.py
      - questmaps/label/pooling.py
      - questmaps/label/registry.py
      - questmaps/label/room_types.py
      - questmaps/label/sentence_mlp.py
      - questmaps/label/statistical.py
      - questmaps/label/tagger.py
      - questmaps/levels.py
      - questmaps/metrics
      - questmaps/o3d.py
      - questmaps/objects/__init__.py
      - questmaps/objects/assign.py
      - questmaps/objects/boxes.py
      - questmaps/objects/detect.py
      - questmaps/objects/detect_config.py
      - questmaps/objects/detections.py
      - questmaps/objects/export.py
      - questmaps/objects/features.py
      - questmaps/objects/fusion.py
      - questmaps/objects/lift.py
      - questmaps/objects/masks.py
      - questmaps/objects/odometry.py
      - questmaps/objects/records.py
      - questmaps/objects/support.py
      - questmaps/objects/table.py
      - questmaps/pipeline/__init__.py
      - questmaps/pipeline/cloud.py
      - questmaps/pipeline/evaluate.py
      - questmaps/pipeline/inputs.py
      - questmaps/pipeline/map_scene.py
      - questmaps/pipeline/progress.py
      - questmaps/pipeline/summary.py
      - questmaps/raster
      - questmaps/runtime.py
      - questmaps/scene.py
      - questmaps/segment/__init__.py
      - questmaps/segment/align.py
      - questmaps/segment/build.py
      - questmaps/segment/closed_doors.py
      - questmaps/segment/corridors.py
      - questmaps/segment/doorways.py
      - questmaps/segment/evaluate.py
      - questmaps/segment/geometric
      - questmaps/segment/gt.py
      - questmaps/segment/hybrid.py
      - questmaps/segment/maskrcnn/__init__.py
      - questmaps/segment/maskrcnn/checkpoint.py
      - questmaps/segment/maskrcnn/dataset.py
      - questmaps/segment/maskrcnn/export.py
      - questmaps/segment/maskrcnn/model.py
      - questmaps/segment/maskrcnn/crops.py
      - questmaps/segment/maskrcnn/predict.py
      - questmaps/segment/maskrcnn/spec.py
      - questmaps/segment/maskrcnn/stitch.py
      - questmaps/segment/maskrcnn/vision.py
      - questmaps/segment/polygons.py
      - questmaps/segment/tta.py
      - questmaps/segment/twoscale.py
      - questmaps/segment/types.py
      - questmaps/segment/wall_pairs.py
      - questmaps/synth/__init__.py
      - questmaps/synth/furnish.py
      - questmaps/synth/priors.py
      - questmaps/topomap
      - questmaps/tracking.py
      - questmaps/viz
    params:
      - raster
      - segmenter
      - map
      - labeler
      - detections
      - object_map
    metrics:
      - metrics/end_to_end.json:
          cache: false
    plots:
      - plots/end_to_end

  train_labeler_fused:
    matrix:
      variant: [contrastive, logits, averaged, statistical, embedding, gnn]
    cmd: python -m flows.train_labeler --scenes data/scenes --objects data/objects --variant ${item.variant} --out models/trained-fused/labeler-${item.variant}.pt
    deps:
      - data/objects
      - data/scenes
      - flows/closure.py
      - flows/common.py
      - flows/train_labeler.py
      - questmaps/__init__.py
      - questmaps/config
      - questmaps/data
      - questmaps/embed/__init__.py
      - questmaps/embed/minibert.py
      - questmaps/embed/phrases.py
      - questmaps/embed/text.py
      - questmaps/errors.py
      - questmaps/io/__init__.py
      - questmaps/io/atomic.py
      - questmaps/io/scene_folder.py
      - questmaps/io/schema.py
      - questmaps/label/__init__.py
      - questmaps/label/checkpoint.py
      - questmaps/label/data.py
      - questmaps/label/encoder_fit.py
      - questmaps/label/fit.py
      - questmaps/label/gnn.py
      - questmaps/label/labeler.py
      - questmaps/label/model.py
      - questmaps/label/pooling.py
      - questmaps/label/registry.py
      - questmaps/label/room_types.py
      - questmaps/label/sentence_mlp.py
      - questmaps/label/statistical.py
      - questmaps/label/tagger.py
      - questmaps/label/train.py
      - questmaps/levels.py
      - questmaps/objects/__init__.py
      - questmaps/objects/assign.py
      - questmaps/objects/detections.py
      - questmaps/objects/table.py
      - questmaps/raster
      - questmaps/runtime.py
      - questmaps/scene.py
      - questmaps/segment/__init__.py
      - questmaps/segment/types.py
      - questmaps/synth/__init__.py
      - questmaps/synth/furnish.py
      - questmaps/synth/priors.py
      - questmaps/tracking.py
      - questmaps/viz/__init__.py
      - questmaps/viz/raster_preview.py
    params:
      - labeler
    outs:
      - models/trained-fused/labeler-${item.variant}.pt

  evaluate_labeler_fused:
    cmd: python -m flows.evaluate_labeler --scenes data/scenes --objects data/objects --models models/trained-fused --out metrics/labeler-fused.json --plots plots/labeler-fused
    deps:
      - data/objects
      - data/scenes
      - flows/closure.py
      - flows/common.py
      - flows/evaluate_labeler.py
      - models/trained-fused/labeler-averaged.pt
      - models/trained-fused/labeler-contrastive.pt
      - models/trained-fused/labeler-embedding.pt
      - models/trained-fused/labeler-gnn.pt
      - models/trained-fused/labeler-logits.pt
      - models/trained-fused/labeler-statistical.pt
      - questmaps/__init__.py
      - questmaps/config
      - questmaps/data
      - questmaps/embed/__init__.py
      - questmaps/embed/minibert.py
      - questmaps/embed/phrases.py
      - questmaps/embed/text.py
      - questmaps/errors.py
      - questmaps/io/__init__.py
      - questmaps/io/atomic.py
      - questmaps/io/scene_folder.py
      - questmaps/io/schema.py
      - questmaps/label/__init__.py
      - questmaps/label/checkpoint.py
      - questmaps/label/data.py
      - questmaps/label/evaluate.py
      - questmaps/label/fit.py
      - questmaps/label/gnn.py
      - questmaps/label/labeler.py
      - questmaps/label/llm.py
      - questmaps/label/model.py
      - questmaps/label/pooling.py
      - questmaps/label/registry.py
      - questmaps/label/room_types.py
      - questmaps/label/sentence_mlp.py
      - questmaps/label/statistical.py
      - questmaps/label/tagger.py
      - questmaps/levels.py
      - questmaps/metrics/__init__.py
      - questmaps/metrics/labeling.py
      - questmaps/objects/__init__.py
      - questmaps/objects/assign.py
      - questmaps/objects/detections.py
      - questmaps/objects/table.py
      - questmaps/raster
      - questmaps/runtime.py
      - questmaps/scene.py
      - questmaps/segment/__init__.py
      - questmaps/segment/types.py
      - questmaps/synth/__init__.py
      - questmaps/synth/furnish.py
      - questmaps/synth/priors.py
      - questmaps/tracking.py
      - questmaps/viz/__init__.py
      - questmaps/viz/raster_preview.py
    params:
      - labeler
    metrics:
      - metrics/labeler-fused.json:
          cache: false
    plots:
      - plots/labeler-fused

  ship_models:
    cmd: python -m flows.ship_models
    deps:
      - flows/closure.py
      - flows/common.py
      - flows/ship_models.py
      - metrics/labeler.json
      - metrics/segmenter-multi.json
      - metrics/segmenter-single.json
      - metrics/segmenter-tta-unaligned.json
      - metrics/segmenter-tta.json
      - models/segmenter-compact-multi.pt
      - models/segmenter-compact-single.pt
      - models/trained/labeler-contrastive.pt
      - questmaps/__init__.py
      - questmaps/cards.py
      - questmaps/config
      - questmaps/data
      - questmaps/embed/__init__.py
      - questmaps/embed/minibert.py
      - questmaps/embed/phrases.py
      - questmaps/embed/text.py
      - questmaps/errors.py
      - questmaps/io/__init__.py
      - questmaps/io/atomic.py
      - questmaps/io/scene_folder.py
      - questmaps/io/schema.py
      - questmaps/label/__init__.py
      - questmaps/label/checkpoint.py
      - questmaps/label/data.py
      - questmaps/label/fit.py
      - questmaps/label/gnn.py
      - questmaps/label/labeler.py
      - questmaps/label/model.py
      - questmaps/label/model_card.py
      - questmaps/label/registry.py
      - questmaps/label/room_types.py
      - questmaps/label/sentence_mlp.py
      - questmaps/label/statistical.py
      - questmaps/label/tagger.py
      - questmaps/levels.py
      - questmaps/objects/__init__.py
      - questmaps/objects/assign.py
      - questmaps/objects/detections.py
      - questmaps/objects/table.py
      - questmaps/raster
      - questmaps/scene.py
      - questmaps/segment/__init__.py
      - questmaps/segment/maskrcnn/__init__.py
      - questmaps/segment/maskrcnn/card.py
      - questmaps/segment/maskrcnn/checkpoint.py
      - questmaps/segment/maskrcnn/model.py
      - questmaps/segment/maskrcnn/spec.py
      - questmaps/segment/maskrcnn/vision.py
      - questmaps/segment/types.py
      - questmaps/synth/__init__.py
      - questmaps/synth/furnish.py
      - questmaps/synth/priors.py
      - questmaps/viz/__init__.py
      - questmaps/viz/raster_preview.py
    outs:
      - models/labeler-compact-contrastive.pt:
          cache: false
      - models/labeler-compact-contrastive.md:
          cache: false
      - models/segmenter-compact-multi.md:
          cache: false
      - models/segmenter-compact-single.md:
          cache: false

  report:
    cmd: python -m flows.report --metrics metrics --out reports/benchmark.md
    deps:
      - metrics/segmenter-multi.json
      - metrics/segmenter-single.json
      - metrics/segmenter-tta.json
      - metrics/segmenter-tta-unaligned.json
      - metrics/segmenter-hybrid.json
      - metrics/segmenter-geometric.json
      - metrics/labeler.json
      - metrics/labeler-fused.json
      - metrics/end_to_end.json
      - flows/closure.py
      - flows/common.py
      - flows/report.py
      - questmaps/__init__.py
      - questmaps/config
      - questmaps/data
      - questmaps/embed/__init__.py
      - questmaps/embed/minibert.py
      - questmaps/embed/phrases.py
      - questmaps/embed/text.py
      - questmaps/errors.py
      - questmaps/io/__init__.py
      - questmaps/io/atomic.py
      - questmaps/io/scene_folder.py
      - questmaps/io/schema.py
      - questmaps/label/__init__.py
      - questmaps/label/checkpoint.py
      - questmaps/label/data.py
      - questmaps/label/fit.py
      - questmaps/label/gnn.py
      - questmaps/label/labeler.py
      - questmaps/label/model.py
      - questmaps/label/registry.py
      - questmaps/label/room_types.py
      - questmaps/label/sentence_mlp.py
      - questmaps/label/statistical.py
      - questmaps/label/tagger.py
      - questmaps/levels.py
      - questmaps/metrics/__init__.py
      - questmaps/metrics/end_to_end.py
      - questmaps/metrics/segmentation.py
      - questmaps/objects/__init__.py
      - questmaps/objects/assign.py
      - questmaps/objects/detections.py
      - questmaps/objects/table.py
      - questmaps/raster
      - questmaps/scene.py
      - questmaps/segment/__init__.py
      - questmaps/segment/polygons.py
      - questmaps/segment/types.py
      - questmaps/synth/__init__.py
      - questmaps/synth/furnish.py
      - questmaps/synth/priors.py
      - questmaps/viz/__init__.py
      - questmaps/viz/raster_preview.py
    outs:
      - reports/benchmark.md:
          cache: false
