"""What a DVC stage's command really depends on, derived from the code (for ``test_dvc_contract``).

- code: the stage module's import closure inside this repository (``questmaps``, ``flows``), from
  every ``import`` statement, function-local ones included (they run when the stage runs), plus
  ``questmaps/data`` where a module reads packaged data files;
- params: the config keys the closure reads: ``config.<section>.<key>`` (or ``load_config(...)
  .<section>.<key>``) names one key, a section used whole (``config.raster`` handed on) names the
  section.
"""

from __future__ import annotations

import ast
from dataclasses import fields
from pathlib import Path

from flows.closure import ROOT, data_files, import_closure

__all__ = ["ROOT", "data_files", "import_closure", "params_read", "stage_problems"]


def _config_reads(tree: ast.AST) -> set[tuple[str, str | None]]:
    """(section, key or None) for every ``config.<section>[.<key>]`` / ``load_config(...).<section>
    [.<key>]`` in the code (docstrings and comments do not count)."""
    parents = {child: node for node in ast.walk(tree) for child in ast.iter_child_nodes(node)}
    out = set()
    for node in ast.walk(tree):
        if not isinstance(node, ast.Attribute):
            continue
        base = node.value
        is_config = (isinstance(base, ast.Name) and base.id == "config") or (
            isinstance(base, ast.Call) and getattr(base.func, "id", None) == "load_config")
        if is_config:
            up = parents.get(node)
            out.add((node.attr, up.attr if isinstance(up, ast.Attribute) and up.value is node else None))
    return out


def params_read(closure: set[Path]) -> set[str]:
    """The config keys the closure reads (``section`` or ``section.key``)."""
    from questmaps.config import SECTIONS

    sections = SECTIONS
    keys: set[str] = set()
    for p in closure:
        for sec, key in _config_reads(ast.parse(p.read_text())):
            if sec not in sections:
                continue
            names = {f.name for f in fields(sections[sec])}
            keys.add(f"{sec}.{key}" if key in names else sec)
    return keys




def covered(path: Path, deps: list[str]) -> bool:
    rel = path.relative_to(ROOT).as_posix()
    return any(rel == d or rel.startswith(d.rstrip("/") + "/") for d in deps)


def key_covered(key: str, params: list[str]) -> bool:
    return any(key == p or key.startswith(p + ".") for p in params)


def stage_problems(name: str, stage: dict) -> list[str]:
    """What ``stage`` (a dvc.yaml stage, matrix items expanded) fails to declare."""
    module = stage["cmd"].split("python -m ", 1)[1].split()[0]
    closure = import_closure(module)
    deps = [str(d) for d in stage.get("deps", [])]
    params = [p if isinstance(p, str) else next(iter(p)) for p in stage.get("params", [])]
    problems = []
    for f in sorted(closure | data_files(closure)):
        if f.name == "__init__.py" and f.parent == ROOT / "flows":
            continue  # an empty namespace marker
        if not covered(f, deps):
            problems.append(f"{name}: runs {f.relative_to(ROOT).as_posix()}, not in deps")
    for key in sorted(params_read(closure)):
        if not key_covered(key, params):
            problems.append(f"{name}: reads params {key}, not in params")
    return problems
