"""DVC stage ``report``: one Markdown page of the benchmark's figures, from the metrics files.

    python -m flows.report --metrics metrics --out reports/benchmark.md

Segmentation (room / doorway AP@0.5 and F1 of every evaluated segmenter), room labeling with
ground-truth and with fused objects (paper Table II, the gap between them), the complete
pipeline (paper Table III) and the object maps' own figures where the stages wrote them. A
metrics file that is missing is listed as not run, never filled in.
"""

from __future__ import annotations

import json
from pathlib import Path

from flows.common import run_stage, stage_args
from questmaps.io.atomic import atomic_path

SEGMENTERS = (("multi", "segmenter-multi.json"), ("single", "segmenter-single.json"),
              ("tta", "segmenter-tta.json"), ("tta, levels as scanned", "segmenter-tta-unaligned.json"),
              ("hybrid", "segmenter-hybrid.json"), ("geometric", "segmenter-geometric.json"))


def _load(folder: Path, name: str) -> dict | None:
    path = folder / name
    return json.loads(path.read_text()) if path.is_file() else None


def _pct(v) -> str:
    return "-" if not isinstance(v, (int, float)) else f"{100 * v:.1f}"


def segmentation_section(folder: Path) -> list[str]:
    lines = ["## Rooms and doorways (AP@0.5, F1 at the operating threshold, %)", "",
             "| segmenter | room AP | room F1 | doorway AP | doorway F1 | levels |", "|---|---|---|---|---|---|"]
    for title, name in SEGMENTERS:
        m = _load(folder, name)
        if m is None:
            lines.append(f"| {title} | not run | | | | |")
            continue
        lines.append(f"| {title} | {_pct(m.get('room_ap50'))} | {_pct(m.get('room_f1'))} | "
                     f"{_pct(m.get('transition_ap50'))} | {_pct(m.get('transition_f1'))} | {m.get('n_levels', '-')} |")
    return lines + [""]


def labeling_section(folder: Path) -> list[str]:
    lines = ["## Room labeling with ground-truth rooms (Table II, %)", ""]
    for title, name in (("trained on GT objects", "labeler.json"), ("trained on fused objects", "labeler-fused.json")):
        m = _load(folder, name)
        lines.append(f"### Labelers {title}")
        lines.append("")
        if m is None:
            lines += ["not run", ""]
            continue
        fused = m.get("fused_objects", {})
        lines += ["| variant | P | R | F1 | mAP | F1, fused objects | gap (F1 points) |", "|---|---|---|---|---|---|---|"]
        for v in m.get("variants", []):
            s = m.get(v, {})
            if "f1" not in s:
                lines.append(f"| {v} | {s.get('status', 'not run')} | | | | | |")
                continue
            f = fused.get(v, {})
            gap = m.get("fused_gap", {}).get(v)
            lines.append(f"| {v} | {_pct(s['precision'])} | {_pct(s['recall'])} | {_pct(s['f1'])} | {_pct(s['map'])} | "
                         f"{_pct(f.get('f1'))} | {'-' if gap is None else f'{100 * gap:.1f}'} |")
        lines.append("")
    return lines


def end_to_end_section(folder: Path) -> list[str]:
    from questmaps.metrics.end_to_end import results_table

    m = _load(folder, "end_to_end.json")
    head = ["## The complete pipeline (Table III: labelled room mAP@0.5, %)", ""]
    if m is None:
        return head + ["not run", ""]
    return head + [f"{m['n_scenes']} test scenes, {m['n_levels']} levels; {m['protocol']}", "",
                   results_table(m), ""]


def build_report(folder: Path) -> str:
    return "\n".join(["# questmaps benchmark", "", ("Figures from the metrics files of `dvc repro`; "
                                                    "`dvc metrics show` lists them all."), ""]
                     + segmentation_section(folder) + labeling_section(folder) + end_to_end_section(folder))


def main() -> None:
    p = stage_args(__doc__.splitlines()[0])
    p.add_argument("--metrics", type=Path, default=Path("metrics"))
    p.add_argument("--out", type=Path, required=True)
    args = p.parse_args()
    text = build_report(args.metrics)
    with atomic_path(args.out) as tmp:
        tmp.write_text(text)
    print(f"report: {args.out}")


if __name__ == "__main__":
    run_stage(main)
