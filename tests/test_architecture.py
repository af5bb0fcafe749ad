"""The package's layering, checked on its source (docs/architecture.md).

Layers: ``shadowlab.vocab`` (0) -> ``shadowlab.core`` (1) -> ``shadowlab.measure`` (2) ->
front ends (3: everything else under shadowlab/, the package's ``__init__`` included).

Every module under shadowlab/ is parsed with :mod:`ast`; relative imports are resolved to
absolute module names (``from . import x`` names the submodule ``x`` when there is one,
else the package), and the rules below are checked on the resulting import graph. Each
test collects every violation of its rule and fails once, listing them all, each naming
the importing module, its file and line, and the offending import.
"""
from __future__ import annotations

import ast
import contextlib
import importlib
import io
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import pytest

PACKAGE = "shadowlab"
# The source tree next to tests/ (not imported: a package that fails to import is still checked).
PACKAGE_DIR = Path(__file__).resolve().parent.parent / PACKAGE
LAYERS = {"vocab": 0, "core": 1, "measure": 2}
LAYER_NAMES = {0: "vocab", 1: "core", 2: "measure", 3: "front end"}
MAX_LINES = 600
# vocab "may import only NumPy and Numba" besides the standard library and itself.
VOCAB_THIRD_PARTY = {"numpy", "numba"}


@dataclass(frozen=True)
class Import:
    """One import statement's edge: ``source`` imports ``target`` (absolute module names)."""

    source: str
    target: str
    path: Path
    line: int
    text: str
    nested: bool  # inside a def or class (a function-level import)

    def where(self) -> str:
        rel = self.path.relative_to(PACKAGE_DIR.parent)
        scope = "function-level" if self.nested else "module-level"
        return f"{self.source} ({rel}:{self.line}, {scope}) imports {self.target}: `{self.text}`"


def layer(module: str) -> int:
    parts = module.split(".")
    return LAYERS.get(parts[1], 3) if len(parts) > 1 else 3


def is_ours(module: str) -> bool:
    return module == PACKAGE or module.startswith(PACKAGE + ".")


def module_files() -> dict:
    """{absolute module name: (path, is_package)} of every .py file under shadowlab/."""
    out = {}
    for path in sorted(PACKAGE_DIR.rglob("*.py")):
        if "__pycache__" in path.parts:
            continue
        parts = list(path.relative_to(PACKAGE_DIR.parent).with_suffix("").parts)
        is_package = parts[-1] == "__init__"
        if is_package:
            parts = parts[:-1]
        out[".".join(parts)] = (path, is_package)
    return out


MODULES = module_files()


def _known(name: str) -> str:
    """``name`` if it is one of our modules, else its longest prefix that is (names of
    attributes or missing modules are charged to the module they would come from)."""
    parts = name.split(".")
    while parts and ".".join(parts) not in MODULES:
        parts.pop()
    return ".".join(parts) if parts else name


class _ImportCollector(ast.NodeVisitor):
    def __init__(self, module, path, is_package, lines):
        self.module, self.path, self.is_package, self.lines = module, path, is_package, lines
        self.depth = 0
        self.imports: list[Import] = []
        self.other: list[tuple[str, int, str, bool]] = []  # third-party (name, line, text, nested)
        self.errors: list[str] = []

    def _text(self, node):
        first = self.lines[node.lineno - 1].strip() if node.lineno - 1 < len(self.lines) else ""
        end = getattr(node, "end_lineno", node.lineno)
        return first + (" ..." if end != node.lineno else "")

    def _add(self, node, target, text=None):
        text = text or self._text(node)
        if is_ours(target):
            imp = Import(self.module, _known(target), self.path, node.lineno, text, self.depth > 0)
            if imp not in self.imports:  # one edge per statement and target
                self.imports.append(imp)
        else:
            self.other.append((target, node.lineno, text, self.depth > 0))

    def _scope(self, node):
        self.depth += 1
        self.generic_visit(node)
        self.depth -= 1

    visit_FunctionDef = visit_AsyncFunctionDef = visit_ClassDef = visit_Lambda = _scope

    def visit_Import(self, node):
        for alias in node.names:
            self._add(node, alias.name)

    def visit_ImportFrom(self, node):
        if node.level == 0:
            base = node.module or ""
        else:
            package = self.module.split(".") if self.is_package else self.module.split(".")[:-1]
            up = node.level - 1
            if up > len(package) - 1:
                self.errors.append(f"{self.module} ({self.path.name}:{node.lineno}): relative import beyond "
                                   f"the top-level package: `{self._text(node)}`")
                return
            package = package[:len(package) - up]
            base = ".".join(package + ([node.module] if node.module else []))
        for alias in node.names:
            sub = f"{base}.{alias.name}"
            self._add(node, sub if alias.name != "*" and sub in MODULES else base)

    def visit_Assign(self, node):
        # A module-level LAZY_IMPORTS = {name: "shadowlab.x", ...} lists modules the module
        # imports on first use (shadowlab/__init__.py, shadowlab/cli/__init__.py): checked
        # as its module-level imports.
        if self.depth == 0 and any(isinstance(t, ast.Name) and t.id == "LAZY_IMPORTS" for t in node.targets):
            values = node.value.values if isinstance(node.value, ast.Dict) else []
            for value in values:
                if isinstance(value, ast.Constant) and isinstance(value.value, str):
                    self._add(value, value.value, f"LAZY_IMPORTS[...] = {value.value!r}  [lazy]")
        self.generic_visit(node)

    def visit_Call(self, node):
        # importlib.import_module("shadowlab.x") / __import__("shadowlab.x"): imports too.
        func = node.func
        name = func.attr if isinstance(func, ast.Attribute) else func.id if isinstance(func, ast.Name) else None
        if name in ("import_module", "__import__") and node.args and isinstance(node.args[0], ast.Constant) \
                and isinstance(node.args[0].value, str) and is_ours(node.args[0].value):
            self._add(node, node.args[0].value, f"{self._text(node)}  [{name}]")
        self.generic_visit(node)


def _parse_all():
    imports, third_party, errors = [], {}, []
    for module, (path, is_package) in MODULES.items():
        try:
            source = path.read_text(encoding="utf-8")
            tree = ast.parse(source, filename=str(path))
        except (SyntaxError, UnicodeDecodeError) as exc:
            errors.append(f"{module} ({path}): cannot parse: {exc}")
            continue
        collector = _ImportCollector(module, path, is_package, source.splitlines())
        collector.visit(tree)
        imports.extend(collector.imports)
        third_party[module] = collector.other
        errors.extend(collector.errors)
    return imports, third_party, errors


IMPORTS, THIRD_PARTY, PARSE_ERRORS = _parse_all()


def _fail_if(violations, title):
    if violations:
        pytest.fail(f"{len(violations)} {title}:\n  " + "\n  ".join(violations), pytrace=False)


def strongly_connected_components(graph: dict) -> list:
    """Tarjan's algorithm (iterative): the SCCs of ``graph`` {node: set of successors}."""
    index, low, on_stack, stack, out = {}, {}, set(), [], []
    counter = 0
    for root in sorted(graph):
        if root in index:
            continue
        work = [(root, iter(sorted(graph.get(root, ()))))]
        index[root] = low[root] = counter
        counter += 1
        stack.append(root)
        on_stack.add(root)
        while work:
            node, successors = work[-1]
            advanced = False
            for nxt in successors:
                if nxt not in index:
                    index[nxt] = low[nxt] = counter
                    counter += 1
                    stack.append(nxt)
                    on_stack.add(nxt)
                    work.append((nxt, iter(sorted(graph.get(nxt, ())))))
                    advanced = True
                    break
                if nxt in on_stack:
                    low[node] = min(low[node], index[nxt])
            if advanced:
                continue
            work.pop()
            if work:
                low[work[-1][0]] = min(low[work[-1][0]], low[node])
            if low[node] == index[node]:
                component = []
                while True:
                    w = stack.pop()
                    on_stack.discard(w)
                    component.append(w)
                    if w == node:
                        break
                out.append(sorted(component))
    return out


def _a_cycle(component, graph):
    """One concrete cycle through the first module of a strongly connected component."""
    members = set(component)
    start = component[0]
    parents, frontier = {start: None}, [start]
    while frontier:
        nxt_frontier = []
        for node in frontier:
            for nxt in sorted(graph.get(node, ())):
                if nxt == start:
                    path = [node]
                    while parents[path[-1]] is not None:
                        path.append(parents[path[-1]])
                    return path[::-1] + [start]
                if nxt in members and nxt not in parents:
                    parents[nxt] = node
                    nxt_frontier.append(nxt)
        frontier = nxt_frontier
    return component


# ---------------------------------------------------------------------------------------
# The self-checks of the checker


def test_the_checker_sees_the_package():
    assert "shadowlab" in MODULES and "shadowlab.vocab.transforms" in MODULES
    assert "shadowlab.core.techniques" in MODULES and MODULES["shadowlab.core.techniques"][1]
    _fail_if(PARSE_ERRORS, "modules cannot be parsed")
    # Relative imports resolve to absolute names of modules that exist.
    targets = {imp.target for imp in IMPORTS}
    assert "shadowlab.vocab.errors" in targets
    unresolved = sorted(imp.where() for imp in IMPORTS if imp.target not in MODULES)
    _fail_if(unresolved, "imports name no module under shadowlab/")


def test_relative_import_resolution_and_sccs():
    """The resolver and the SCC finder on hand-made inputs."""
    tree = ast.parse("from . import errors\nfrom ..core import scene\nfrom .. import vocab\n"
                     "from ..core.scene import Scene\ndef f():\n    from ..measure import metrics\n")
    collector = _ImportCollector("shadowlab.vocab.params", PACKAGE_DIR / "vocab" / "params.py", False, [""] * 10)
    collector.visit(tree)
    got = [(imp.target, imp.nested) for imp in collector.imports]
    assert got == [("shadowlab.vocab.errors", False), ("shadowlab.core.scene", False), ("shadowlab.vocab", False),
                   ("shadowlab.core.scene", False), ("shadowlab.measure.metrics", True)]
    # In a package's __init__, "." is the package itself.
    collector = _ImportCollector("shadowlab.core.techniques", PACKAGE_DIR / "core" / "techniques" / "__init__.py",
                                 True, [""] * 10)
    collector.visit(ast.parse("from ..lightspace import x\nfrom ...vocab.params import y\n"))
    assert [imp.target for imp in collector.imports] == ["shadowlab.core.lightspace", "shadowlab.vocab.params"]
    # LAZY_IMPORTS values are module-level edges.
    collector = _ImportCollector("shadowlab.cli", PACKAGE_DIR / "cli" / "__init__.py", True, [""] * 10)
    collector.visit(ast.parse("LAZY_IMPORTS = {'x': 'shadowlab.measure.report', 'y': 'numpy'}\n"
                              "def f():\n    LAZY_IMPORTS = {'z': 'shadowlab.core.scene'}\n"))
    assert [(imp.target, imp.nested) for imp in collector.imports] == [("shadowlab.measure.report", False)]
    graph = {"a": {"b"}, "b": {"c"}, "c": {"a", "d"}, "d": set(), "e": {"e"}}
    components = strongly_connected_components(graph)
    assert sorted(map(tuple, components)) == [("a", "b", "c"), ("d",), ("e",)]
    assert _a_cycle(["a", "b", "c"], graph) == ["a", "b", "c", "a"]


# ---------------------------------------------------------------------------------------
# The rules


def layer_violations(imports):
    return [f"{imp.where()}  [layer {layer(imp.source)} {LAYER_NAMES[layer(imp.source)]} -> "
            f"layer {layer(imp.target)} {LAYER_NAMES[layer(imp.target)]}]"
            for imp in imports if layer(imp.target) > layer(imp.source)]


def cycle_violations(modules, imports):
    graph = {module: set() for module in modules}
    edges = {}
    for imp in imports:
        if imp.target != imp.source:
            graph.setdefault(imp.source, set()).add(imp.target)
            edges.setdefault((imp.source, imp.target), []).append(imp)
    violations = []
    for component in strongly_connected_components(graph):
        if len(component) < 2:
            continue
        members = set(component)
        cycle = _a_cycle(component, graph)
        lines = [f"cycle among {len(component)} modules {component}, e.g. {' -> '.join(cycle)}; its imports:"]
        for (src, dst), imps in sorted(edges.items()):
            if src in members and dst in members:
                lines += [f"      {imp.where()}" for imp in imps]
        violations.append("\n".join(lines))
    return violations


def nested_violations(imports):
    return [imp.where() for imp in imports if imp.nested]


def vocab_violations(imports):
    vocab = PACKAGE + ".vocab"
    return [imp.where() for imp in imports
            if layer(imp.source) == 0 and not (imp.target == vocab or imp.target.startswith(vocab + "."))]


def test_the_rules_flag_fabricated_violations():
    def imp(source, target, nested=False):
        return Import(source, target, PACKAGE_DIR / "x.py", 1, "import ...", nested)

    good = [imp("shadowlab.core.scene", "shadowlab.vocab.errors"), imp("shadowlab", "shadowlab.measure.report"),
            imp("shadowlab.measure.report", "shadowlab.core.techniques"), imp("shadowlab.vocab.params",
                                                                               "shadowlab.vocab.errors")]
    assert not layer_violations(good) and not nested_violations(good) and not vocab_violations(good)
    assert not cycle_violations([], good)
    up = [imp("shadowlab.core.buffers", "shadowlab.measure.metrics"), imp("shadowlab.measure.x", "shadowlab"),
          imp("shadowlab.vocab.params", "shadowlab.core.scene"), imp("shadowlab.core.x", "shadowlab.cli.common")]
    assert len(layer_violations(up)) == 4
    assert len(vocab_violations(up)) == 1 and "shadowlab.vocab.params" in vocab_violations(up)[0]
    assert len(nested_violations([imp("shadowlab.cli", "shadowlab.core.scene", nested=True)])) == 1
    ring = [imp("shadowlab.core.a", "shadowlab.core.b"), imp("shadowlab.core.b", "shadowlab.core.c"),
            imp("shadowlab.core.c", "shadowlab.core.a"), imp("shadowlab.core.a", "shadowlab.core.a")]
    (message,) = cycle_violations([], ring)
    assert "shadowlab.core.a -> shadowlab.core.b -> shadowlab.core.c -> shadowlab.core.a" in message
    assert not cycle_violations([], ring[3:])  # a module importing itself is no cycle


def test_no_import_of_a_higher_layer():
    _fail_if(layer_violations(IMPORTS), "imports of a higher layer")


def test_no_import_cycle():
    _fail_if(cycle_violations(MODULES, IMPORTS), "import cycles (module- and function-level imports)")


def test_no_function_level_import_of_shadowlab():
    _fail_if(nested_violations(IMPORTS), "function-level imports of shadowlab modules")


def test_vocab_imports_nothing_outside_vocab():
    _fail_if(vocab_violations(IMPORTS), "imports from shadowlab.vocab of shadowlab modules outside vocab")


def test_vocab_third_party_imports_are_numpy_and_numba_only():
    """vocab's docstring: 'only NumPy and Numba' besides the standard library."""
    stdlib = set(sys.stdlib_module_names) | {"__future__"}
    violations = []
    for module, others in THIRD_PARTY.items():
        if layer(module) != 0:
            continue
        for name, line, text, nested in others:
            top = name.split(".")[0]
            if top and top not in stdlib and top not in VOCAB_THIRD_PARTY:
                violations.append(f"{module} (line {line}) imports {name}: `{text}`")
    _fail_if(violations, "third-party imports in vocab other than NumPy and Numba")


def test_no_file_over_600_lines():
    violations = []
    for path in sorted(PACKAGE_DIR.rglob("*")):
        if not path.is_file() or "__pycache__" in path.parts or path.suffix in (".pyc", ".so", ".nbi", ".nbc"):
            continue
        try:
            n = len(path.read_text(encoding="utf-8").splitlines())
        except UnicodeDecodeError:
            continue
        if n > MAX_LINES:
            violations.append(f"{path.relative_to(PACKAGE_DIR.parent)}: {n} lines (limit {MAX_LINES})")
    _fail_if(violations, f"files under shadowlab/ over {MAX_LINES} lines")


def _import_main_module(name):
    """Import a ``__main__`` module (which runs its command) with ``--help``: success is exit 0."""
    saved = sys.argv
    sys.argv = [name, "--help"]
    try:
        with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
            importlib.import_module(name)
    except SystemExit as exc:
        if exc.code not in (0, None):
            raise RuntimeError(f"`--help` exited with status {exc.code}") from None
    finally:
        sys.argv = saved
        sys.modules.pop(name, None)


def test_every_module_imports():
    failures = []
    for name in MODULES:
        try:
            if name.rsplit(".", 1)[-1] == "__main__":
                _import_main_module(name)
            else:
                importlib.import_module(name)
        except BaseException as exc:  # noqa: BLE001 - report every failure, whatever it is
            failures.append(f"{name}: {type(exc).__name__}: {exc}".splitlines()[0])
    _fail_if(failures, "modules fail to import")


@pytest.mark.slow
def test_every_module_imports_first_in_a_fresh_interpreter():
    """Import order can hide a cycle: import each module first thing in its own interpreter."""
    failures = []
    for name in MODULES:
        code = (f"import sys; sys.argv = [{name!r}, '--help']\nimport importlib\n"
                f"try:\n    importlib.import_module({name!r})\nexcept SystemExit as e:\n"
                f"    sys.exit(0 if e.code in (0, None) else e.code)\n")
        result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300,
                                cwd=PACKAGE_DIR.parent)
        if result.returncode != 0:
            last = (result.stderr.strip().splitlines() or ["(no output)"])[-1]
            failures.append(f"{name}: exit {result.returncode}: {last}")
    _fail_if(failures, "modules fail to import first in a fresh interpreter")
