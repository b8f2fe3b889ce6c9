"""Text (and image) embedders behind one interface; room phrase embeddings.

``build_text_embedder("minilm")`` is the bundled 384-d sentence encoder; ``build_text_embedder(
"clip", weights=..., model_name="ViT-H-14")`` is open_clip's text tower with the user's weights.
"""

from questmaps.embed.phrases import phrase_wordings, room_phrase_embeddings, room_phrases
from questmaps.embed.text import (
    MINILM_NAME,
    MiniLMTextEmbedder,
    OpenClipTextEmbedder,
    TextEmbedder,
    build_text_embedder,
)

__all__ = [
    "MINILM_NAME",
    "MiniLMTextEmbedder",
    "OpenClipTextEmbedder",
    "TextEmbedder",
    "build_text_embedder",
    "phrase_wordings",
    "room_phrase_embeddings",
    "room_phrases",
]
