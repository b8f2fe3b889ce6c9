# The benchmark DAG. Each stage runs one Prefect flow and lists the params.yaml keys it reads.
stages:
  synth:
    cmd: python -m flows.synth --out data/scenes
    deps:
      - flows/synth.py
      - questmaps/synth
      - questmaps/data
    params:
      - synth
    outs:
      - data/scenes

  synth_extra:
    cmd: python -m flows.synth --extra --out data/scenes-extra
    deps:
      - flows/synth.py
      - questmaps/synth
      - questmaps/data
    params:
      - synth
      - synth_extra
    outs:
      - data/scenes-extra

  rasterize:
    cmd: python -m flows.rasterize --scenes data/scenes --out data/rasters
    deps:
      - flows/rasterize.py
      - data/scenes
      - questmaps/raster/grid.py
      - questmaps/levels.py
      - questmaps/raster/scenes.py
    params:
      - raster
    outs:
      - data/rasters

  train_segmenter:
    matrix:
      mode: [multi, single]
    cmd: python -m flows.train_segmenter --scenes data/scenes --extra-scenes data/scenes-extra --mode ${item.mode} --threads 1 --out models/segmenter-compact-${item.mode}.pt
    deps:
      - flows/train_segmenter.py
      - data/scenes
      - data/scenes-extra
      - questmaps/segment/maskrcnn/model.py
      - questmaps/segment/maskrcnn/dataset.py
      - questmaps/segment/maskrcnn/train.py
      - questmaps/segment/maskrcnn/checkpoint.py
      - questmaps/segment/maskrcnn/predict.py
      - questmaps/segment/polygons.py
      - questmaps/segment/types.py
      - questmaps/metrics/segmentation.py
      - questmaps/raster/grid.py
      - questmaps/levels.py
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
    cmd: python -m flows.evaluate_segmenter --scenes data/scenes --segmenter ${item.mode} --out metrics/segmenter-${item.mode}.json --plots plots/segmenter-${item.mode}
    deps:
      - flows/evaluate_segmenter.py
      - data/scenes
      - models/segmenter-compact-${item.mode}.pt
      - questmaps/segment/maskrcnn/predict.py
      - questmaps/segment/maskrcnn/dataset.py
      - questmaps/segment/polygons.py
      - questmaps/segment/align.py
      - questmaps/segment/geometric/channels.py
      - questmaps/segment/evaluate.py
      - questmaps/metrics/segmentation.py
      - questmaps/raster/scenes.py
    params:
      - raster
      - segmenter.score_threshold
      - segmenter.align
    metrics:
      - metrics/segmenter-${item.mode}.json:
          cache: false
    outs:
      - plots/segmenter-${item.mode}

  evaluate_geometric:
    cmd: python -m flows.evaluate_segmenter --scenes data/scenes --segmenter geometric --out metrics/segmenter-geometric.json --plots plots/segmenter-geometric
    deps:
      - flows/evaluate_segmenter.py
      - data/scenes
      - questmaps/segment/geometric/segmenter.py
      - questmaps/segment/geometric/channels.py
      - questmaps/segment/geometric/necks.py
      - questmaps/segment/polygons.py
      - questmaps/segment/evaluate.py
      - questmaps/metrics/segmentation.py
      - questmaps/raster/scenes.py
    params:
      - raster
      - segmenter.geometric
    metrics:
      - metrics/segmenter-geometric.json:
          cache: false
    outs:
      - plots/segmenter-geometric

  evaluate_hybrid:
    cmd: python -m flows.evaluate_segmenter --scenes data/scenes --segmenter hybrid --out metrics/segmenter-hybrid.json --plots plots/segmenter-hybrid
    deps:
      - flows/evaluate_segmenter.py
      - data/scenes
      - models/segmenter-compact-multi.pt
      - questmaps/segment/hybrid.py
      - questmaps/segment/tta.py
      - questmaps/segment/align.py
      - questmaps/segment/registry.py
      - questmaps/segment/maskrcnn/predict.py
      - questmaps/segment/geometric/segmenter.py
      - questmaps/segment/geometric/channels.py
      - questmaps/segment/geometric/necks.py
      - questmaps/segment/polygons.py
      - questmaps/segment/evaluate.py
      - questmaps/metrics/segmentation.py
      - questmaps/raster/scenes.py
    params:
      - raster
      - segmenter.score_threshold
      - segmenter.geometric
      - segmenter.hybrid
      - segmenter.tta
      - segmenter.align
    metrics:
      - metrics/segmenter-hybrid.json:
          cache: false
    outs:
      - plots/segmenter-hybrid

  evaluate_tta:
    cmd: python -m flows.evaluate_segmenter --scenes data/scenes --segmenter tta --out metrics/segmenter-tta.json --plots plots/segmenter-tta
    deps:
      - flows/evaluate_segmenter.py
      - data/scenes
      - models/segmenter-compact-multi.pt
      - questmaps/segment/tta.py
      - questmaps/segment/align.py
      - questmaps/segment/geometric/channels.py
      - questmaps/segment/maskrcnn/predict.py
      - questmaps/segment/polygons.py
      - questmaps/segment/evaluate.py
      - questmaps/metrics/segmentation.py
      - questmaps/raster/scenes.py
    params:
      - raster
      - segmenter.score_threshold
      - segmenter.tta
      - segmenter.align
    metrics:
      - metrics/segmenter-tta.json:
          cache: false
    outs:
      - plots/segmenter-tta

  # The alignment ablation: the default segmenter with the levels left as scanned.
  evaluate_unaligned:
    cmd: python -m flows.evaluate_segmenter --scenes data/scenes --segmenter tta --no-align --out metrics/segmenter-tta-unaligned.json --plots plots/segmenter-tta-unaligned
    deps:
      - flows/evaluate_segmenter.py
      - data/scenes
      - models/segmenter-compact-multi.pt
      - questmaps/segment/tta.py
      - questmaps/segment/align.py
      - questmaps/segment/maskrcnn/predict.py
      - questmaps/segment/polygons.py
      - questmaps/segment/evaluate.py
      - questmaps/metrics/segmentation.py
      - questmaps/raster/scenes.py
    params:
      - raster
      - segmenter.score_threshold
      - segmenter.tta
    metrics:
      - metrics/segmenter-tta-unaligned.json:
          cache: false
    outs:
      - plots/segmenter-tta-unaligned

  train_labeler:
    matrix:
      variant: [contrastive, logits, averaged, statistical, embedding, gnn]
    cmd: python -m flows.train_labeler --scenes data/scenes --variant ${item.variant} --out models/trained/labeler-${item.variant}.pt
    deps:
      - flows/train_labeler.py
      - data/scenes
      - questmaps/label
      - questmaps/embed
    params:
      - labeler
    outs:
      - models/trained/labeler-${item.variant}.pt

  evaluate_labeler:
    cmd: python -m flows.evaluate_labeler --scenes data/scenes --models models/trained --out metrics/labeler.json --plots plots/labeler
    deps:
      - flows/evaluate_labeler.py
      - data/scenes
      - models/trained/labeler-contrastive.pt
      - models/trained/labeler-logits.pt
      - models/trained/labeler-averaged.pt
      - models/trained/labeler-statistical.pt
      - models/trained/labeler-embedding.pt
      - models/trained/labeler-gnn.pt
      - questmaps/label
      - questmaps/metrics/labeling.py
    params:
      - labeler
    metrics:
      - metrics/labeler.json:
          cache: false
    outs:
      - plots/labeler

  ship_models:
    cmd: python -m flows.ship_models
    deps:
      - flows/ship_models.py
      - models/trained/labeler-contrastive.pt
      - models/segmenter-compact-multi.pt
      - models/segmenter-compact-single.pt
      - metrics/labeler.json
      - metrics/segmenter-multi.json
      - metrics/segmenter-single.json
      - metrics/segmenter-tta.json
      - metrics/segmenter-tta-unaligned.json
      - questmaps/label/model_card.py
      - questmaps/segment/maskrcnn/card.py
      - questmaps/cards.py
    outs:
      - models/labeler-compact-contrastive.pt:
          cache: false
      - models/labeler-compact-contrastive.md:
          cache: false
      - models/segmenter-compact-multi.md:
          cache: false
      - models/segmenter-compact-single.md:
          cache: false
