"""The repository files a module runs: its import closure (``flows.closure.import_closure``).

Every ``import`` statement counts, function-local ones included (they run when the code does),
plus ``questmaps/data`` where a module reads packaged data files. The DVC contract test checks
dvc.yaml's deps against it; the per-scene work caches hash it, so changed code is never answered
from work the old code did.
"""

from __future__ import annotations

import ast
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
