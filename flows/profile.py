"""A named set of params overrides (``profiles/<name>.yaml``) as ``dvc exp run`` arguments.

    dvc exp run $(python -m flows.profile quick)    # the whole DAG on 2 CPU cores
    dvc exp run $(python -m flows.profile paper)    # the paper's sizes, for a GPU

Each key is checked against params.yaml's sections (``questmaps.config``) before anything runs,
so a misspelt key is an error here, not a silent no-op; the printed ``-S key=value`` pairs go to
``dvc exp run``, which records them with the experiment (``dvc exp show`` compares them).
"""

from __future__ import annotations

import sys
from pathlib import Path

import yaml

ROOT = Path(__file__).resolve().parent.parent
PROFILES = ROOT / "profiles"


def overrides(name: str) -> dict[str, object]:
    """The profile's ``{dotted key: value}``, each key checked against the config's sections."""
    from questmaps.config import load_config
    from questmaps.errors import InputError

    path = PROFILES / f"{name}.yaml"
    if not path.is_file():
        known = ", ".join(sorted(p.stem for p in PROFILES.glob("*.yaml")))
        raise InputError(f"no profile {name!r} (known: {known})", path)
    doc = yaml.safe_load(path.read_text()) or {}
    base = yaml.safe_load((ROOT / "params.yaml").read_text())
    for key, value in doc.items():
        cur = base
        for part in key.split(".")[:-1]:
            cur = cur.setdefault(part, {})
        if key.split(".")[-1] not in cur:
            raise InputError(f"{key}: not a params.yaml key", path)
        cur[key.split(".")[-1]] = value
    tmp = path.with_name(f".{name}.check.yaml")
    try:
        tmp.write_text(yaml.safe_dump(base, sort_keys=False))
        load_config(tmp)  # types and choices checked as params.yaml's are
    finally:
        tmp.unlink(missing_ok=True)
    return doc


def dvc_args(name: str) -> list[str]:
    return [a for k, v in overrides(name).items() for a in ("-S", f"{k}={yaml.safe_dump(v).strip().removesuffix('...').strip()}")]


def main() -> None:
    from questmaps.errors import QuestmapsError

    if len(sys.argv) != 2:
        sys.exit("usage: python -m flows.profile NAME   (profiles/NAME.yaml)")
    try:
        print(" ".join(dvc_args(sys.argv[1])))
    except QuestmapsError as exc:
        sys.exit(f"error: {exc}")


if __name__ == "__main__":
    main()
