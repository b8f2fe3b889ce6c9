"""Paraphrased queries -> the right room: top-1 accuracy of `TopoMap.query` on synthetic houses.

    python benchmarks/paraphrases.py [--houses 8] [--first-seed 500] [--out out/paraphrases.json]

The queries are ``questmaps/data/paraphrases.csv`` (query, expected room type), written by hand
without looking at any model output. Two numbers:

* text only: the paraphrase's nearest of the 23 room phrases (``questmaps.embed.room_phrases``),
  which bounds what any room embedding aligned with those phrases can reach;
* maps: each house is mapped with its ground-truth rooms (``--segmenter gt``, so segmentation
  errors do not blur the language question) and the shipped labeler (or the untrained averaged one
  when it is missing; the report names it). A paraphrase counts for a house when the house has a
  room of the expected type; it is a hit when the top-ranked room is of that type (ground truth).
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import tempfile
import time
from collections import defaultdict
from importlib import resources
from pathlib import Path

import numpy as np


def paraphrases() -> list[tuple[str, str]]:
    text = resources.files("questmaps.data").joinpath("paraphrases.csv").read_text()
    return [(r["query"], r["expected_label"]) for r in csv.DictReader(text.splitlines())]


def text_only_accuracy(embedder, pairs) -> dict:
    """Top-1 of the nearest room phrase, for every phrase wording (``top1``: the best wording)."""
    from questmaps.embed import phrase_wordings, room_phrase_embeddings
    from questmaps.label.room_types import ROOM_LABELS

    q = embedder.encode([p for p, _ in pairs])
    by_wording = {}
    for wording in phrase_wordings():
        best = np.argmax(q @ room_phrase_embeddings(embedder, wording).T, axis=1)
        by_wording[wording] = float(np.mean([ROOM_LABELS[b] == lab for b, (_, lab) in zip(best, pairs)]))
    return {"top1": max(by_wording.values()), "by_wording": by_wording, "n": len(pairs)}


def map_accuracy(pairs, *, houses: int, first_seed: int, points: int, work: Path) -> dict:
    from questmaps.io.scene_folder import write_scene
    from questmaps.pipeline.map_scene import map_scene
    from questmaps.synth.generate import generate_scene
    from questmaps.topomap.query import TopoMap

    per_label = defaultdict(lambda: [0, 0])
    weights = (0.0, 0.25, 0.5, 0.75, 1.0)
    mixed = {w: [0, 0, 0, 0] for w in weights}  # hits/n on even-numbered, hits/n on odd-numbered paraphrases
    labeler, embedder = "", None
    for k in range(houses):
        seed = first_seed + k
        scene = generate_scene(
            seed, min_rooms=5, max_rooms=12, difficulty={"points_target": points}
        )
        folder = write_scene(scene, work / f"scene_{seed}")
        summary = map_scene(
            folder, out=work / f"bundle_{seed}", segmenter="gt", progress=False, pictures=False
        )
        labeler = summary.labeler
        gt = {r.room_id: r.label for r in scene.rooms}
        tm = TopoMap.load(work / f"bundle_{seed}", embedder=embedder)
        embedder = tm.embedder  # loaded once, reused for every house
        present = set(gt.values())
        for query, label in pairs:
            if label not in present:
                continue
            top = tm.query(query, top_k=1)[0]
            per_label[label][0] += int(gt[top.room_id] == label)
            per_label[label][1] += 1
        _object_evidence(tm, pairs, gt, mixed)
    hits = sum(h for h, _ in per_label.values())
    n = sum(c for _, c in per_label.values())
    return {
        "top1": hits / n if n else float("nan"),
        "n": n,
        "object_weight_study": {
            str(w): {"even_top1": v[0] / max(v[1], 1), "odd_top1": v[2] / max(v[3], 1), "n": v[1] + v[3]}
            for w, v in mixed.items()
        },
        "labeler": labeler,
        "per_label": {k: {"hits": h, "n": c} for k, (h, c) in sorted(per_label.items())},
    }


def _object_evidence(tm, pairs, gt, mixed) -> None:
    """Top-1 when a room's score is (1 - w) x cosine(query, room embedding) + w x the best cosine
    of the query to one of the room's objects, for each weight w; counted separately on the
    even- and odd-numbered paraphrases, so a weight picked on one half can be checked on the other."""
    rooms = tm._room_ids
    if len(rooms) == 0:
        return
    emb = tm.bundle.objects.embeddings
    q = tm.embedder.encode([p for p, _ in pairs])
    room_sim = q @ tm._room_matrix.T  # (Q, R)
    obj_sim = np.full_like(room_sim, -1.0)
    for j, r in enumerate(rooms):
        idx = tm._objects_by_room[int(r)]
        if len(idx):
            obj_sim[:, j] = (q @ emb[idx].T).max(1)
    present = set(gt.values())
    for i, (_, label) in enumerate(pairs):
        if label not in present:
            continue
        for w, v in mixed.items():
            best = int(rooms[np.argmax((1 - w) * room_sim[i] + w * obj_sim[i])])
            k = 0 if i % 2 == 0 else 2
            v[k] += int(gt[best] == label)
            v[k + 1] += 1


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--houses", type=int, default=8)
    ap.add_argument("--first-seed", type=int, default=500)
    ap.add_argument(
        "--points", type=int, default=300_000, help="scan size per house (GT rooms: small is fine)"
    )
    ap.add_argument("--out", type=Path, default=Path("out/paraphrases.json"))
    args = ap.parse_args()
    os.environ.setdefault("HF_HUB_OFFLINE", "1")
    import torch

    torch.set_num_threads(1)
    from transformers.utils import logging as hf_logging

    hf_logging.disable_progress_bar()  # one line per model load otherwise
    from questmaps.embed import build_text_embedder
    from questmaps.io.atomic import atomic_path

    t0 = time.perf_counter()
    pairs = paraphrases()
    report = {
        "paraphrases": len(pairs),
        "text_only": text_only_accuracy(build_text_embedder("minilm"), pairs),
    }
    with tempfile.TemporaryDirectory() as tmp:
        report["maps"] = map_accuracy(
            pairs,
            houses=args.houses,
            first_seed=args.first_seed,
            points=args.points,
            work=Path(tmp),
        )
    report["houses"], report["first_seed"], report["seconds"] = (
        args.houses,
        args.first_seed,
        round(time.perf_counter() - t0, 1),
    )
    with atomic_path(args.out) as p:
        p.write_text(json.dumps(report, indent=2))
    t = report["text_only"]
    print(f"text only (nearest room phrase), top-1 over {t['n']} paraphrases: "
          + ", ".join(f"{w} {a:.3f}" for w, a in t["by_wording"].items()))
    m = report["maps"]
    print(
        f"maps ({args.houses} houses, labeler: {m['labeler']}): "
        f"top-1 {m['top1']:.3f} over {m['n']} (query, house) pairs"
    )
    for w, v in m["object_weight_study"].items():
        print(f"  object weight {w}: top-1 {v['even_top1']:.3f} (even-numbered) / {v['odd_top1']:.3f} (odd-numbered)")
    for lab, v in m["per_label"].items():
        print(f"  {lab:<16} {v['hits']:>3}/{v['n']}")
    print(f"written to {args.out}")


if __name__ == "__main__":
    main()
