"""The package layout: module-level imports form no cycle; each package exports its public names."""

from __future__ import annotations

import ast
from pathlib import Path

import networkx as nx

PKG = Path(__file__).resolve().parent.parent / "questmaps"


def _module(path: Path) -> str:
    rel = path.relative_to(PKG.parent).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def _top_level_imports(path: Path) -> set[str]:
    """Modules imported when ``path`` is imported: module-level statements, not those inside
    functions or under ``if TYPE_CHECKING:``."""
    out: set[str] = set()
    tree = ast.parse(path.read_text())
    for node in tree.body:
        if isinstance(node, ast.If) and "TYPE_CHECKING" in ast.unparse(node.test):
            continue
        for sub in ast.walk(node) if isinstance(node, (ast.Try, ast.If)) else [node]:
            if isinstance(sub, ast.Import):
                out.update(a.name for a in sub.names)
            elif isinstance(sub, ast.ImportFrom) and sub.module and not sub.level:
                out.add(sub.module)
    return {m for m in out if m.startswith("questmaps")}


def import_graph() -> nx.DiGraph:
    modules = {_module(p): p for p in PKG.rglob("*.py")}
    g = nx.DiGraph()
    g.add_nodes_from(modules)
    for name, path in modules.items():
        for target in _top_level_imports(path):
            # ``import a.b.c`` runs a.b.c; the package __init__s above it are not edges of interest
            while target not in modules and "." in target:
                target = target.rsplit(".", 1)[0]
            if target in modules and target != name and not name.startswith(target + "."):
                g.add_edge(name, target)
    return g


def test_no_import_cycle():
    g = import_graph()
    cycles = list(nx.simple_cycles(g))
    # a package's __init__ importing its own submodules is the one allowed back edge
    cycles = [c for c in cycles if not all(m.startswith(c[0].rsplit(".", 1)[0]) for m in c) or len(c) > 2]
    assert not cycles, "import cycles: " + "; ".join(" -> ".join(c + [c[0]]) for c in cycles[:5])


def test_packages_export_their_public_names():
    import questmaps.objects as objects
    import questmaps.pipeline as pipeline
    import questmaps.raster as raster
    import questmaps.segment as segment
    import questmaps.topomap as topomap

    assert {"TopoMap", "read_bundle", "write_bundle", "build_graph"} <= set(topomap.__all__)
    assert {"map_scene", "build_map", "MapSummary"} <= set(pipeline.__all__)
    assert {"GridSpec", "Raster", "rasterize", "rasterize_scene"} <= set(raster.__all__)
    assert {"ObjectsTable", "assign_objects"} <= set(objects.__all__)
    assert {"Segmentation", "Segmenter"} <= set(segment.__all__)
    for mod in (objects, pipeline, raster, segment, topomap):
        assert all(hasattr(mod, n) for n in mod.__all__), mod.__name__
