"""dvc.yaml declares what each stage's code really runs and reads (``dvc_contract``)."""

from __future__ import annotations

import copy

import yaml
from dvc_contract import ROOT, import_closure, stage_problems


def _expanded_stages() -> dict[str, dict]:
    doc = yaml.safe_load((ROOT / "dvc.yaml").read_text())["stages"]
    out = {}
    for name, stage in doc.items():
        matrix = stage.get("matrix") or {}
        if not matrix:
            out[name] = stage
            continue
        (key, values), = matrix.items()
        for v in values:
            text = yaml.safe_dump({k: s for k, s in stage.items() if k != "matrix"})
            out[f"{name}@{v}"] = yaml.safe_load(text.replace(f"${{item.{key}}}", str(v)))
    return out


def test_every_stage_declares_its_code_and_params():
    problems = [p for name, stage in _expanded_stages().items() for p in stage_problems(name, stage)]
    assert not problems, "\n".join(problems)


def test_the_check_fails_when_a_dep_or_a_param_is_removed():
    stages = _expanded_stages()
    stage = copy.deepcopy(stages["evaluate_segmenter@multi"])
    stage["deps"] = [d for d in stage["deps"] if d != "questmaps/segment/build.py"]
    assert any("questmaps/segment/build.py" in p for p in stage_problems("x", stage))
    stage = copy.deepcopy(stages["rasterize"])
    stage["params"] = []
    assert any("reads params raster" in p for p in stage_problems("x", stage))


def test_the_closure_follows_function_local_imports():
    closure = {p.relative_to(ROOT).as_posix() for p in import_closure("flows.evaluate_segmenter")}
    # build_segmenter imports the Mask R-CNN and the hybrid only inside the function
    assert {"questmaps/segment/maskrcnn/predict.py", "questmaps/segment/hybrid.py"} <= closure
