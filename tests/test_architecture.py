"""Data flows one way: each stage imports only from the stages before it."""

import ast
import pathlib

import fvsolver

STAGES = ["errors", "case", "grid", "geometry", "linalg", "flow", "oxygen", "post", "io",
          "pipeline", "gallery", "validate", "bench", "cli"]
PKG = pathlib.Path(fvsolver.__file__).parent


def _stage(module: str) -> str:
    return module.split(".")[0]


def test_stages_import_only_earlier_stages():
    bad = []
    for path in PKG.rglob("*.py"):
        rel = path.relative_to(PKG).with_suffix("")
        parts = rel.parts
        if parts[0] in ("__init__", "__main__"):
            continue
        me = STAGES.index(parts[0])
        tree = ast.parse(path.read_text())
        for node in ast.walk(tree):
            if isinstance(node, ast.ImportFrom) and node.level > 0:
                base = list(parts[:-1])[: len(parts) - node.level]
                target = ".".join(base + ([node.module] if node.module else []))
                if not target:  # "from . import x" at the package root
                    names = [a.name for a in node.names]
                    targets = names
                else:
                    targets = [target]
                for t in targets:
                    st = _stage(t)
                    if st in STAGES and STAGES.index(st) > me:
                        bad.append(f"{rel} imports {t}")
    assert not bad, bad


def test_plotting_and_vtk_are_imported_lazily():
    for path in PKG.rglob("*.py"):
        tree = ast.parse(path.read_text())
        for node in tree.body:  # module level only
            if isinstance(node, (ast.Import, ast.ImportFrom)):
                names = [a.name for a in node.names] + [getattr(node, "module", "") or ""]
                assert not any(n.split(".")[0] in ("matplotlib", "pyvista", "trimesh")
                               for n in names), path
