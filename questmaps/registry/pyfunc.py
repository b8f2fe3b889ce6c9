"""``CheckpointModel``: the pyfunc model a registered questmaps checkpoint is logged as.

Its artefact ``checkpoint`` is the library's own checkpoint file; ``load_context`` builds the
segmenter or labeler from it with the library's builders (params from ``load_config()``), and
``predict`` runs it (``load_model(uri, model_config={"tta": False, "align": False})`` turns
the segmenter's test-time augmentation / alignment off; the default follows the params):

- segmenter: a DataFrame with a ``path`` column (point-cloud files or scene folders; optional
  ``units``) -> one row per room and doorway: ``path, level, kind (room|transition), id, score,
  polygon_wkt`` (world XY metres), ``room_a, room_b`` (a doorway's rooms).
- labeler: a DataFrame with an ``objects`` column (each row a list of object captions in one
  room; optional ``area_m2``) -> ``label, score`` per row.
"""

from __future__ import annotations

from dataclasses import asdict
from pathlib import Path

import mlflow.pyfunc
import pandas as pd


def _frame(model_input) -> pd.DataFrame:
    if isinstance(model_input, pd.DataFrame):
        return model_input
    if isinstance(model_input, dict):
        return pd.DataFrame(model_input)
    return pd.DataFrame(list(model_input))


def segment_scene(segmenter, path: Path, *, raster: dict, units: str = "auto") -> list[dict]:
    """Rooms and doorways of every level of the scene at ``path`` as plain rows."""
    from questmaps.pipeline.inputs import load_scene, segment_rooms
    from questmaps.pipeline.map_scene import _with_levels
    from questmaps.raster.scenes import rasterize_scene

    scene = _with_levels(load_scene(path, units=units))
    rows = []
    for r in rasterize_scene(scene, **raster):
        seg = segment_rooms(segmenter, r)
        rows += [{"path": str(path), "level": seg.level, "kind": "room", "id": x.room_id, "score": float(x.score),
                  "polygon_wkt": x.polygon.wkt, "room_a": None, "room_b": None} for x in seg.rooms]
        rows += [{"path": str(path), "level": seg.level, "kind": "transition", "id": t.transition_id,
                  "score": float(t.score), "polygon_wkt": t.polygon.wkt, "room_a": t.room_a, "room_b": t.room_b}
                 for t in seg.transitions]
    return rows


def signature(kind: str):
    """The input and output columns of ``predict`` for ``kind`` (segmenter | labeler)."""
    from mlflow.models import ModelSignature
    from mlflow.types.schema import Array, ColSpec, DataType, Schema

    if kind == "labeler":
        return ModelSignature(
            inputs=Schema([ColSpec(Array(DataType.string), "objects"), ColSpec(DataType.double, "area_m2", required=False)]),
            outputs=Schema([ColSpec(DataType.string, "label"), ColSpec(DataType.double, "score")]),
        )
    return ModelSignature(
        inputs=Schema([ColSpec(DataType.string, "path"), ColSpec(DataType.string, "units", required=False)]),
        outputs=Schema([ColSpec(DataType.string, "path"), ColSpec(DataType.long, "level"),
                        ColSpec(DataType.string, "kind"), ColSpec(DataType.long, "id"),
                        ColSpec(DataType.double, "score"), ColSpec(DataType.string, "polygon_wkt"),
                        ColSpec(DataType.long, "room_a", required=False),
                        ColSpec(DataType.long, "room_b", required=False)]),
    )


class CheckpointModel(mlflow.pyfunc.PythonModel):
    """A questmaps segmenter or room labeler behind MLflow's pyfunc interface (module docstring)."""

    def load_context(self, context) -> None:
        from questmaps.config import load_config

        settings = context.model_config or {}
        self.kind = settings.get("kind", "segmenter")
        checkpoint = Path(context.artifacts["checkpoint"])
        config = load_config()
        if self.kind == "labeler":
            from questmaps.label.build import build_room_labeler

            built = build_room_labeler(config, checkpoint=checkpoint)
            self.labeler, self.embedder = built.labeler, built.embedder
        else:
            from questmaps.segment.build import build_segmenter

            # a registered segmenter is its own checkpoint: its doorways, not the shipped doorway network's
            self.segmenter = build_segmenter(config, name="maskrcnn", checkpoint=checkpoint,
                                             tta=settings.get("tta"), align=settings.get("align"),
                                             doorway_network=False)
            self.raster = asdict(config.raster)

    def predict(self, context, model_input: pd.DataFrame, params=None) -> pd.DataFrame:
        frame = _frame(model_input)
        if self.kind == "labeler":
            import numpy as np

            dim = self.labeler.dim
            groups = [np.asarray(self.embedder.encode(list(c)), np.float32).reshape(len(c), dim) if len(c)
                      else np.zeros((0, dim), np.float32) for c in frame["objects"]]
            areas = list(frame["area_m2"]) if "area_m2" in frame else [None] * len(groups)
            result = self.labeler.label_rooms(groups, areas_m2=areas)
            return pd.DataFrame({"label": [str(x) for x in result.labels],
                                 "score": [float(s) for s in result.scores]})
        units = frame["units"] if "units" in frame else ["auto"] * len(frame)
        rows = [row for p, u in zip(frame["path"], units, strict=True)
                for row in segment_scene(self.segmenter, Path(p), raster=self.raster, units=u)]
        columns = ["path", "level", "kind", "id", "score", "polygon_wkt", "room_a", "room_b"]
        return pd.DataFrame(rows, columns=columns)
