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

ROOT = Path(__file__).resolve().parent.parent
PACKAGES = ("questmaps", "flows")


def module_file(name: str) -> Path | None:
    base = ROOT / name.replace(".", "/")
    if (base / "__init__.py").is_file():
        return base / "__init__.py"
    if base.with_suffix(".py").is_file():
        return base.with_suffix(".py")
    return None


def _imports(path: Path) -> set[str]:
    tree = ast.parse(path.read_text(), filename=str(path))
    out: set[str] = set()
    pkg = ".".join(path.relative_to(ROOT).with_suffix("").parts)
    if path.name == "__init__.py":
        pkg = pkg.rsplit(".", 1)[0] if "." in pkg else pkg
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = pkg.split(".")
                base = base[: len(base) - node.level + (1 if path.name == "__init__.py" else 0)]
                mod = ".".join(base + ([node.module] if node.module else []))
            else:
                mod = node.module or ""
            out.add(mod)
            out.update(f"{mod}.{a.name}" for a in node.names)  # ``from pkg import module``
    return {m for m in out if m.split(".")[0] in PACKAGES}


def import_closure(module: str) -> set[Path]:
    """Every repository file that running ``python -m module`` may import."""
    seen: set[Path] = set()
    todo = [module]
    while todo:
        name = todo.pop()
        parts = name.split(".")
        # importing a.b.c runs a/__init__, a/b/__init__ too
        for i in range(1, len(parts) + 1):
            f = module_file(".".join(parts[:i]))
            if f is not None and f not in seen:
                seen.add(f)
                todo.extend(_imports(f))
    return seen


def data_files(closure: set[Path]) -> set[Path]:
    """``questmaps/data`` when a module of the closure reads packaged data."""
    uses = any('files("questmaps.data")' in p.read_text() for p in closure)
    return {ROOT / "questmaps" / "data"} if uses else set()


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
