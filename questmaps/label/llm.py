"""Zero-shot LLM baseline (paper Table II, after Chen et al. 2023): a local causal language model
scores "This room is a <label>." after a description of the room's objects.

Runs only when the user points to a local Hugging Face causal-LM folder (no download is tried:
``local_files_only``). Score of a label = mean log-probability of the tokens of " <label>." after
the prompt ``"A room containing X, Y and Z. This room is a"``; probs = softmax of the 23 scores.
Without a model the evaluation reports this variant as not run, with the reason; nothing is faked.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from questmaps.errors import CheckpointError
from questmaps.label.data import RoomObjects
from questmaps.label.labeler import LabelResult, label_prior_from, result_from_probs, softmax
from questmaps.label.room_types import ROOM_LABELS
from questmaps.label.sentence_mlp import room_sentence

NOT_RUN_REASON = "no local causal language model given (llm_path)"


def room_prompt(captions: list[str] | tuple[str, ...]) -> str:
    sentence = room_sentence(captions)
    return sentence[0].upper() + sentence[1:] + ". This room is a"


class ZeroShotLLMLabeler:
    variant = "llm"

    def __init__(self, *, model_dir: str | Path, max_objects_in_prompt: int = 30):
        model_dir = Path(model_dir)
        if not model_dir.is_dir():
            raise CheckpointError("language model folder not found", model_dir)
        try:
            from transformers import AutoModelForCausalLM, AutoTokenizer

            self.tokenizer = AutoTokenizer.from_pretrained(model_dir, local_files_only=True)
            self.model = AutoModelForCausalLM.from_pretrained(model_dir, local_files_only=True).eval()
        except (OSError, ValueError) as exc:
            raise CheckpointError(f"not a loadable causal language model ({str(exc)[:160]})", model_dir) from None
        self.name = model_dir.name
        self.max_objects_in_prompt = max_objects_in_prompt
        self.label_prior = label_prior_from([])

    def label_scores(self, prompt: str) -> np.ndarray:
        """float (23,) mean log-probability of each " <label>." continuation after ``prompt``."""
        import torch

        tok = self.tokenizer
        prompt_ids = tok(prompt, add_special_tokens=False)["input_ids"]
        conts = [tok(f" {label}.", add_special_tokens=False)["input_ids"] for label in ROOM_LABELS]
        seqs = [prompt_ids + c for c in conts]
        width = max(map(len, seqs))
        pad = tok.pad_token_id if tok.pad_token_id is not None else 0
        ids = torch.full((len(seqs), width), pad, dtype=torch.long)
        mask = torch.zeros_like(ids)
        for i, s in enumerate(seqs):
            ids[i, : len(s)] = torch.tensor(s)
            mask[i, : len(s)] = 1
        with torch.no_grad():
            logp = torch.log_softmax(self.model(input_ids=ids, attention_mask=mask).logits.float(), -1)
        out = np.zeros(len(ROOM_LABELS))
        for i, c in enumerate(conts):
            pos = torch.arange(len(prompt_ids) - 1, len(prompt_ids) - 1 + len(c))
            out[i] = float(logp[i, pos, torch.tensor(c)].mean())
        return out

    def predict_rooms(self, rooms: list[RoomObjects]) -> LabelResult:
        probs = np.zeros((len(rooms), len(ROOM_LABELS)))
        full = [i for i, room in enumerate(rooms) if len(room)]
        for i in full:
            probs[i] = softmax(self.label_scores(room_prompt(rooms[i].captions[: self.max_objects_in_prompt])))
        return result_from_probs(probs, rooms, full, self.label_prior)
