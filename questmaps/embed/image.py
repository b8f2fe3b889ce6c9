"""Image embedder: open_clip's visual tower with user weights, for object crops of the object map.

The crops' embeddings live in the same space as ``OpenClipTextEmbedder`` of the same model, which
is what lets a labeler trained on caption embeddings of that model read image-crop embeddings.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from questmaps.embed.text import load_open_clip
from questmaps.errors import InputError


class OpenClipImageEmbedder:
    """RGB crops -> float32 (n, D) unit vectors (``name`` ``"open_clip:<model>"``, like the text tower)."""

    def __init__(self, *, weights: Path, model_name: str = "ViT-H-14", batch_size: int = 16, model=None):
        import open_clip

        self._model = model if model is not None else load_open_clip(weights=weights, model_name=model_name)
        cfg = open_clip.get_model_config(model_name) or {}
        size = cfg.get("vision_cfg", {}).get("image_size", 224)
        self._preprocess = open_clip.image_transform(size, is_train=False)
        self._batch_size = batch_size
        self.name = f"open_clip:{model_name}"
        self.dim = int(cfg.get("embed_dim", 0)) or None

    def encode(self, images: list[np.ndarray]) -> np.ndarray:
        """images: uint8 (H, W, 3) RGB crops. Returns float32 (n, D), rows L2-normalised."""
        import torch
        from PIL import Image

        rows = []
        for img in images:
            if not (isinstance(img, np.ndarray) and img.ndim == 3 and img.shape[2] == 3 and img.size):
                shape = getattr(img, "shape", None)
                raise InputError(f"image crops must be uint8 (H, W, 3) RGB arrays, got shape {shape}")
            rows.append(self._preprocess(Image.fromarray(np.asarray(img, np.uint8))))
        if not rows:
            return np.zeros((0, self.dim or 0), np.float32)
        out = []
        with torch.no_grad():
            for i in range(0, len(rows), self._batch_size):
                out.append(self._model.encode_image(torch.stack(rows[i : i + self._batch_size])).float())
        vecs = torch.cat(out).numpy()
        self.dim = vecs.shape[1]
        return (vecs / np.maximum(np.linalg.norm(vecs, axis=1, keepdims=True), 1e-12)).astype(np.float32)
