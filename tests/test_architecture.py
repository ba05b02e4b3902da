"""The package's shape: stages import only earlier stages, no module imports itself back
through others, no module outgrows 400 lines, and only the geometry stage knows kind names."""

import ast
import pathlib

import fvsolver
from fvsolver.geometry import VESSELS

# The design, in order: the case (its schema reads the registries the stages fill, and
# imports no stage), then the physics stages geometry -> flow -> oxygen -> post, then io
# and the run's result, then the backends (serial: scipy, petsc_backend) beside the stages
# they implement, the pipeline that runs them by the backends' registry, and what drives
# the pipeline (studies, the optimiser, the loop, validation, benchmarks, the CLI).  Every
# module imports only from its own stage or earlier ones.
STAGES = [
    # foundations: errors, the key machinery, the registries the schema reads
    "errors", "params", "registries", "backends",
    # the case
    "sections", "case_toml", "case", "resources",
    # the physics stages
    "grid", "geometry", "linalg", "result", "flow", "oxygen", "post", "axisymmetric",
    "walllayer",
    # io and the run's result
    "io", "summary",
    # the backends beside the stages they implement
    "serial", "petsc_backend",
    # the forward pass, and what drives it
    "pipeline", "study_files", "cluster", "forked", "study", "placement", "optimize", "loop",
    "gallery",
    "design", "network",
    "validate", "bench", "cli_report", "cli"]
PKG = pathlib.Path(fvsolver.__file__).parent


def _modules():
    """{dotted module name: parsed tree} of every module of the package."""
    out = {}
    for path in PKG.rglob("*.py"):
        parts = list(path.relative_to(PKG.parent).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts = parts[:-1]
        out[".".join(parts)] = (path, ast.parse(path.read_text()))
    return out


def _imports(name, path, tree, modules):
    """Dotted names of the package modules that ``name`` imports, anywhere in its body."""
    package = name if path.name == "__init__.py" else name.rsplit(".", 1)[0]
    found = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[:len(base) - node.level + 1]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            for alias in node.names:
                sub = f"{target}.{alias.name}"
                found.add(sub if sub in modules else target)
        elif isinstance(node, ast.Import):
            found.update(a.name for a in node.names)
    return {m for m in found if m in modules and m != name}


def _graph():
    modules = _modules()
    return {name: _imports(name, path, tree, modules) for name, (path, tree) in modules.items()}


def _stage(module: str) -> str | None:
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else None


def test_stages_import_only_earlier_stages():
    bad = []
    for name, targets in _graph().items():
        me = _stage(name)
        if me in (None, "__main__"):
            continue
        for t in targets:
            st = _stage(t)
            if st in STAGES and STAGES.index(st) > STAGES.index(me):
                bad.append(f"{name} imports {t}")
    assert not bad, bad


def _backend_packages() -> set[str]:
    """The modules the backends' registry names (fvsolver.serial, fvsolver.petsc_backend),
    as their stage names."""
    from fvsolver.backends import BACKENDS

    return {_stage(path.split(":")[0]) for b in BACKENDS.values() for path in b.modes.values()}


def test_no_module_imports_a_backend():
    """A backend is reached through the registry only (the pipeline asks it for the stages):
    no module outside a backend imports one, summary and io included."""
    backends = _backend_packages()
    assert backends == {"serial", "petsc_backend"}
    bad = [f"{name} imports {t}" for name, targets in _graph().items()
           if _stage(name) not in backends for t in targets if _stage(t) in backends]
    assert not bad, bad


def test_no_import_cycles():
    """Tarjan's strongly connected components of the module graph (function-level imports
    included): every component must be a single module."""
    graph = _graph()
    index, low, stack, on, cycles = {}, {}, [], set(), []

    def visit(v):
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in graph[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                cycles.append(sorted(comp))

    for v in graph:
        if v not in index:
            visit(v)
    assert not cycles, cycles


def test_the_cycle_test_sees_a_cycle(tmp_path):
    a = ast.parse("from .b import x\n")
    b = ast.parse("def f():\n    from .a import y\n")
    mods = {"p.a": (tmp_path / "a.py", a), "p.b": (tmp_path / "b.py", b)}
    assert _imports("p.a", tmp_path / "a.py", a, mods) == {"p.b"}
    assert _imports("p.b", tmp_path / "b.py", b, mods) == {"p.a"}


def test_no_module_over_400_lines():
    long = {str(p.relative_to(PKG)): n for p in PKG.rglob("*.py")
            if (n := len(p.read_text().splitlines())) > 400}
    assert not long, long


def _kind_comparisons(tree):
    """Comparisons (==, !=, in, not in) with a registered kind name as an operand."""
    kinds = set(VESSELS)

    def names(node):
        if isinstance(node, ast.Constant) and node.value in kinds:
            return {node.value}
        if isinstance(node, (ast.Tuple, ast.List, ast.Set)):
            return set().union(*(names(e) for e in node.elts)) if node.elts else set()
        return set()

    for node in ast.walk(tree):
        if isinstance(node, ast.Compare):
            hit = names(node.left).union(*(names(c) for c in node.comparators))
            if hit:
                yield node.lineno, sorted(hit)


def test_only_the_geometry_stage_compares_kind_names():
    bad = [f"{name}:{line} {hit}" for name, (path, tree) in _modules().items()
           if _stage(name) != "geometry" for line, hit in _kind_comparisons(tree)]
    assert not bad, bad
    # and the check itself sees such a comparison
    assert list(_kind_comparisons(ast.parse('if g.kind in ("y_vein", "stl"): pass')))


def test_plotting_and_vtk_are_imported_lazily():
    for path in PKG.rglob("*.py"):
        tree = ast.parse(path.read_text())
        for node in tree.body:  # module level only
            if isinstance(node, (ast.Import, ast.ImportFrom)):
                names = [a.name for a in node.names] + [getattr(node, "module", "") or ""]
                assert not any(n.split(".")[0] in ("matplotlib", "pyvista", "trimesh")
                               for n in names), path
