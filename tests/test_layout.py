"""The package's layout rules (issue 9): no import cycles, short modules, internal imports at the top."""

from __future__ import annotations

import ast
from pathlib import Path

import viewvote
from viewvote.aggregate.votes import AGGREGATIONS
from viewvote.settings import LAYOUTS, RUNTIMES

PACKAGE = Path(viewvote.__file__).parent
MAX_CODE_LINES = 600

# Function-level imports of viewvote modules are kept only where the module needs an optional extra.
LAZY_FOR_AN_EXTRA = {("viewvote.app", "viewvote.app.server")}  # FastAPI and uvicorn: extra [app]


def _modules() -> dict[str, Path]:
    modules = {}
    for path in PACKAGE.rglob("*.py"):
        parts = list(path.relative_to(PACKAGE.parent).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts = parts[:-1]
        modules[".".join(parts)] = path
    return modules


MODULES = _modules()


def _imports(name: str, path: Path, source: str | None = None) -> list[tuple[str, bool]]:
    """(imported viewvote module, whether the import sits inside a function) for each import of ``name``."""
    package = name.split(".") if path.name == "__init__.py" else name.split(".")[:-1]
    tree = ast.parse(path.read_text() if source is None else source)
    in_function = {
        id(node) for fn in ast.walk(tree) if isinstance(fn, ast.FunctionDef | ast.AsyncFunctionDef) for node in ast.walk(fn)
    }
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom):
            parent = package[: len(package) - node.level + 1] if node.level else []
            base = ".".join([*parent, node.module] if node.module else parent)
            targets = [f"{base}.{a.name}" if f"{base}.{a.name}" in MODULES else base for a in node.names]
        elif isinstance(node, ast.Import):
            targets = [a.name for a in node.names]
        else:
            continue
        for target in targets:
            while target and target not in MODULES:
                target = target.rpartition(".")[0]
            if target and target != name:
                found.append((target, id(node) in in_function))
    return found


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components with more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in graph[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                found.append(sorted(component))

    for v in graph:
        if v not in index:
            visit(v)
    return found


def test_the_cycle_finder_finds_a_cycle():
    assert _cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]


def test_no_import_cycles_lazy_imports_included():
    graph = {name: {target for target, _ in _imports(name, path)} for name, path in MODULES.items()}
    assert _cycles(graph) == []


def test_internal_modules_import_each_other_at_the_top():
    lazy = {(name, target) for name, path in MODULES.items() for target, inside in _imports(name, path) if inside}
    assert lazy <= LAZY_FOR_AN_EXTRA


def _code_lines(path: Path) -> int:
    return sum(1 for line in path.read_text().splitlines() if line.strip() and not line.strip().startswith("#"))


def test_no_module_is_over_600_lines_of_code():
    long = {name: n for name, path in MODULES.items() if (n := _code_lines(path)) > MAX_CODE_LINES}
    assert long == {}


# -- one home per idea (issue 24) ------------------------------------------------------------------

ROOT_MODULES = {name.rpartition(".")[2] for name, path in MODULES.items() if path.parent == PACKAGE and name != "viewvote"}

PER_PACKAGE = {"settings", "errors"}
"""Root module names a package may reuse for its own part of the same idea (its settings, its errors)."""

PER_PACKAGE_ROLES = PER_PACKAGE | {"result", "report", "spec", "simulate", "references"}
"""Module names that several packages share, each for that package's own: what it returns (``result``), reports,
its file's spec, what it simulates, and how it uses reference libraries. Any other shared name is two ideas."""


def _base(name: str) -> str:
    return name.rpartition(".")[2]


ROOT_ALLOWED = {"__main__", "settings", "errors", "views"}
"""The only public modules at the package root besides ``__init__``: shared defaults, errors and the view sphere
(which every stage takes); every stage of the flow is a folder, and private helpers start with ``_``."""


def test_every_stage_is_a_folder():
    loose = {base for base in ROOT_MODULES if not base.startswith("_") and base not in ROOT_ALLOWED}
    assert loose == set()


def test_no_root_module_name_is_reused_inside_a_package():
    reused = {name for name, path in MODULES.items() if path.parent != PACKAGE and _base(name) in ROOT_MODULES - PER_PACKAGE}
    assert reused == set()


def test_modules_share_a_name_only_for_a_per_package_role():
    homes: dict[str, list[str]] = {}
    for name, path in MODULES.items():
        if path.name != "__init__.py":
            homes.setdefault(_base(name), []).append(name)
    shared = {base: sorted(names) for base, names in homes.items() if len(names) > 1 and base not in PER_PACKAGE_ROLES}
    assert shared == {}


def _package(name: str, path: Path) -> str:
    return name if path.name == "__init__.py" else name.rpartition(".")[0]


def _inside(package: str, owner: str) -> bool:
    return package == owner or package.startswith(owner + ".")


def _private_imports(name: str, path: Path, source: str | None = None) -> list[str]:
    """Each private module or private name that module ``name`` imports from another package."""
    source = path.read_text() if source is None else source
    importer = _package(name, path)
    found = [
        f"{name} imports the private module {target}"
        for target, _ in _imports(name, path, source)
        if _base(target).startswith("_") and not _inside(importer, target.rpartition(".")[0])
    ]
    package = name.split(".") if path.name == "__init__.py" else name.split(".")[:-1]
    for node in ast.walk(ast.parse(source)):
        if not isinstance(node, ast.ImportFrom) or not (node.module or node.level):
            continue
        parent = package[: len(package) - node.level + 1] if node.level else []
        origin = ".".join([*parent, node.module] if node.module else parent)
        if origin not in MODULES:
            continue
        private = [a.name for a in node.names if a.name.startswith("_") and not a.name.startswith("__")]
        if private and not _inside(importer, _package(origin, MODULES[origin])):
            found.append(f"{name} imports {', '.join(private)} from {origin}")
    return found


def test_no_private_module_or_name_is_imported_from_another_package():
    assert [line for name, path in MODULES.items() for line in _private_imports(name, path)] == []


def test_the_private_import_check_finds_both_kinds():
    segment = MODULES["viewvote.scene.segment"]
    code = "from ..scans import o3d\nfrom ..report.figures import _axes\nfrom .._files import atomic_path\nfrom .box import _x\n"
    assert _private_imports("viewvote.scene.segment", segment, code) == [
        "viewvote.scene.segment imports _axes from viewvote.report.figures",
    ]
    before = "from ..reconstruct._open3d import to_o3d\n"  # what scene/ did before the scans/ package
    MODULES["viewvote.reconstruct._open3d"] = MODULES["viewvote.scans.o3d"]
    try:
        found = _private_imports("viewvote.scene.segment", segment, before)
    finally:
        del MODULES["viewvote.reconstruct._open3d"]
    assert found == ["viewvote.scene.segment imports the private module viewvote.reconstruct._open3d"]


def _registry_names() -> dict[str, str]:
    return {n: "aggregation" for n in AGGREGATIONS} | {n: "runtime" for n in RUNTIMES} | {n: "layout" for n in LAYOUTS}


OTHER_MEANINGS = {
    ("viewvote.aggregate.stopping", "checks"): "stop reasons: 'confident' is a reason to stop, not the aggregation",
    ("viewvote.networks.card_runners", "self.card.format"): "a card's file format",
    ("viewvote.networks.card_runners", "card.format"): "a card's file format",
    ("viewvote.networks.formats", "FORMATS"): "file formats",
    ("viewvote.networks.formats", "CACHED_FORMATS"): "file formats",
    ("viewvote.networks.keras_backend", "backend"): "the Keras backend",
    ("viewvote.networks.keras_backend", "active"): "the Keras backend",
    ("viewvote.networks.runtimes.artifacts", "versions"): "package names",
    ("viewvote.networks.runtimes.prepared", "libraries"): "package names",
    ("viewvote.networks.zoo.keras", "mode"): "a Keras model's preprocessing mode",
    ("viewvote.networks.zoo.keras", "entry.mode"): "a Keras model's preprocessing mode",
    ("viewvote.store.records", "_VERSIONED_PACKAGES"): "package names",
    ("viewvote.scene.settings", "SUPPORTS"): "the scene's support ('auto': found automatically)",
    ("viewvote.scene.support", "settings.support"): "the scene's support ('auto': found automatically)",
}
"""(module, the expression a literal is compared with or assigned to) where a registry's word means something else."""

DEFINED_IN = {"viewvote.settings"}
"""Where the names of aggregations, runtimes and layouts are written (``AggregationName``, ``RuntimeName``, ``LayoutName``)."""


def _strings(node: ast.AST | None) -> list[ast.Constant]:
    if isinstance(node, ast.Constant) and isinstance(node.value, str):
        return [node]
    if isinstance(node, ast.Tuple | ast.List | ast.Set):
        return [c for e in node.elts for c in _strings(e)]
    return []


LOOKUPS = ("get", "pop")


def _uses(tree: ast.AST) -> list[tuple[str, ast.Constant]]:
    """(subject, literal) for every string used where a name is compared, looked up, chosen or assigned."""
    found: list[tuple[str, ast.Constant]] = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Compare):
            sides = [node.left, *node.comparators]
            subject = " ".join(ast.unparse(s) for s in sides if not _strings(s))
            found += [(subject, c) for s in sides for c in _strings(s)]
        elif isinstance(node, ast.Subscript):
            found += [(ast.unparse(node.value), c) for c in _strings(node.slice)]
        elif (
            isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute) and node.func.attr in ("get", "pop") and node.args
        ):
            found += [(ast.unparse(node.func.value), c) for c in _strings(node.args[0])]
        elif isinstance(node, ast.Assign | ast.AnnAssign) and node.value is not None:
            targets = node.targets if isinstance(node, ast.Assign) else [node.target]
            found += [(" ".join(ast.unparse(t) for t in targets), c) for c in _strings(node.value)]
        elif isinstance(node, ast.For | ast.comprehension):
            found += [(ast.unparse(node.target), c) for c in _strings(node.iter)]
        elif isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
            found += [(node.name, c) for d in [*node.args.defaults, *node.args.kw_defaults] for c in _strings(d)]
        elif isinstance(node, ast.keyword) and node.arg in ("runtime", "layout", "aggregation"):
            found += [(node.arg, c) for c in _strings(node.value)]
    return found


def _retyped(name: str, tree: ast.AST, names: dict[str, str]) -> list[str]:
    return [
        f"{name}:{c.lineno}: {c.value!r} ({names[c.value]}, {subject})"
        for subject, c in _uses(tree)
        if c.value in names and (name, subject) not in OTHER_MEANINGS
    ]


def test_registry_names_are_never_retyped_as_literals():
    names = _registry_names()
    found = [
        line
        for name, path in MODULES.items()
        if name not in DEFINED_IN
        for line in _retyped(name, ast.parse(path.read_text()), names)
    ]
    assert found == []


def test_the_retyping_check_finds_a_retyped_name():
    code = 'if args.layout == "grid":\n    best = votes["majority"]\nfor r in ("onnx", "torch"):\n    pass\n'
    found = _retyped("viewvote.example", ast.parse(code), _registry_names())
    assert sorted(line.split(": ", 1)[1] for line in found) == [
        "'grid' (layout, args.layout)",
        "'majority' (aggregation, votes)",
        "'onnx' (runtime, r)",
        "'torch' (runtime, r)",
    ]
