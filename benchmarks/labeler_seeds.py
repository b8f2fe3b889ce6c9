"""Run-to-run spread of the labeler comparison: the close variants retrained with other seeds.

    python benchmarks/labeler_seeds.py [--seeds 1 2] [--variants contrastive logits embedding]

Each seed changes the training data draw (tagger captions, furnished rooms) and the model's
initialisation; every run is scored on the same test rooms as ``dvc repro evaluate_labeler``
(params.yaml ``labeler`` settings, evaluation seed 0). Seed 0 is read from metrics/labeler.json.
Writes out/labeler_seeds.json and prints mean and spread of F1 per variant.
"""

from __future__ import annotations

import argparse
import json
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--variants", nargs="+", default=["contrastive", "logits", "embedding"])
    ap.add_argument("--scenes", type=Path, default=ROOT / "data" / "scenes")
    ap.add_argument("--out", type=Path, default=ROOT / "out" / "labeler_seeds.json")
    args = ap.parse_args()
    import torch

    torch.set_num_threads(2)
    from questmaps.config import load_config, to_plain
    from questmaps.embed.text import build_text_embedder
    from questmaps.io.atomic import atomic_path
    from questmaps.label.evaluate import evaluate_labeler
    from questmaps.label.train import build_training_rooms, train_labeler

    cfg = to_plain(load_config(ROOT / "params.yaml").labeler)
    emb = build_text_embedder(cfg["embedder"])
    base = json.loads((ROOT / "metrics" / "labeler.json").read_text())
    runs: dict[str, dict[str, list[float]]] = {
        v: {"f1": [base[v]["f1"]], "furnished_f1": [base["furnished_test"][v]["f1"]]} for v in args.variants}
    with tempfile.TemporaryDirectory() as tmp:
        for seed in args.seeds:
            rooms = build_training_rooms(scenes_dir=args.scenes, embedder=emb, extra_rooms=int(cfg["extra_rooms"]),
                                         seed=seed, tagger=cfg["tagger"])
            paths = [train_labeler(variant=v, scenes_dir=args.scenes, out=Path(tmp) / f"{v}-{seed}.pt",
                                   profile=cfg["profile"], seed=seed, tagger=cfg["tagger"],
                                   temperature=float(cfg["temperature"]),
                                   max_objects=int(cfg["max_objects"]), text_embedder=emb,
                                   training_rooms=rooms, track=False) for v in args.variants]
            res = evaluate_labeler(checkpoints=paths, scenes_dir=args.scenes, out_metrics=Path(tmp) / f"m{seed}.json",
                                   out_dir=Path(tmp) / f"r{seed}", seed=int(cfg["seed"]),
                                   furnished_test_rooms=int(cfg["furnished_test_rooms"]),
                                   tagger=cfg["tagger"], text_embedder=emb, track=False)
            for v in args.variants:
                runs[v]["f1"].append(res[v]["f1"])
                runs[v]["furnished_f1"].append(res["furnished_test"][v]["f1"])
            print(f"seed {seed}: " + ", ".join(f"{v} {res[v]['f1']:.3f}" for v in args.variants), flush=True)
    report = {"seeds": [0, *args.seeds], "runs": runs,
              "summary": {v: {k: {"mean": float(np.mean(x)), "min": float(np.min(x)), "max": float(np.max(x))}
                              for k, x in r.items()} for v, r in runs.items()}}
    with atomic_path(args.out) as p:
        p.write_text(json.dumps(report, indent=2))
    for v, s in report["summary"].items():
        print(f"{v:12s} F1 mean {s['f1']['mean']:.3f} [{s['f1']['min']:.3f}, {s['f1']['max']:.3f}]  "
              f"furnished {s['furnished_f1']['mean']:.3f} [{s['furnished_f1']['min']:.3f}, {s['furnished_f1']['max']:.3f}]")
    print(f"written to {args.out}")


if __name__ == "__main__":
    main()
