"""The library's layers: no module imports one of a higher layer, no command another, and no import cycles.

Every import counts, at module level or inside a function, ``save`` methods included: an import
deferred to the call that needs it is a dependency all the same, and there is no exception. The
outputs (writing a result whole, drawing it, the report) know no study: they take plain data or
the result objects they are handed, so a study's result can save itself. The table is the README
tour's, bottom-up.
"""

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

LAYERS = (
    ("foundation", ("errors", "units", "inputs", "interrupt", "progress", "cache", "version")),
    ("model", ("model",)),
    ("data", ("data",)),
    ("engines", ("engines",)),
    ("optimisers", ("optim",)),
    ("outputs", ("output",)),
    ("identification", ("identification",)),
    ("studies", ("control", "velocity")),
    ("command line", ("cli",)),
    ("package", ("__main__", "")),
)
"""(layer, its packages or foundation modules of axial_jax) bottom-up; a module belongs to the layer of its
package; "" is the package itself (its ``__init__``, the public API)."""

COMMANDS = "cli"
SHARED = {"cli", "cli.common", "cli.formats", "cli.main", "cli.flags", "cli.flags.shared"}
"""The command line's package: a command (its module ``cli.NAME`` and its arguments ``cli.flags.NAME``) imports no
other command's, only what they share (``cli.common``, ``cli.formats``, ``cli.flags.shared``); ``cli.main`` finds
the commands by name."""

BENCHMARKS = "benchmarks"
"""On top of everything: the benchmark scripts use the library, never the command line's modules."""


def _modules() -> dict:
    """{dotted module name: file} of the package and the benchmark scripts."""
    out = {}
    for path in sorted((ROOT / "axial_jax").rglob("*.py")):
        parts = path.relative_to(ROOT).with_suffix("").parts
        out[".".join(parts[:-1] if parts[-1] == "__init__" else parts)] = path
    for path in sorted((ROOT / BENCHMARKS).glob("*.py")):
        out[f"{BENCHMARKS}.{path.stem}"] = path
    return out


MODULES = _modules()


def _layer(module: str):
    """(index, name) of a module's layer."""
    if module.startswith(f"{BENCHMARKS}."):
        return len(LAYERS), BENCHMARKS
    key = module.removeprefix("axial_jax").removeprefix(".")
    for i, (name, members) in enumerate(LAYERS):
        if key in members or key.partition(".")[0] in members:
            return i, name
    raise KeyError(module)


def _targets(module: str, node) -> list:
    """The modules of this repository an import statement of ``module`` loads."""
    package = module if MODULES[module].name == "__init__.py" else module.rpartition(".")[0]
    if isinstance(node, ast.Import):
        names = [alias.name for alias in node.names]
    else:
        base = node.module or ""
        if node.level:
            base = ".".join(filter(None, (package.rsplit(".", node.level - 1)[0], base)))
        elif module.startswith(f"{BENCHMARKS}.") and f"{BENCHMARKS}.{base}" in MODULES:
            base = f"{BENCHMARKS}.{base}"  # a script importing a sibling script
        names = [f"{base}.{alias.name}" if f"{base}.{alias.name}" in MODULES else base for alias in node.names]
    return [name for name in dict.fromkeys(names) if name in MODULES and name != module]


def _imports() -> list:
    """(importer, imported, file, line) for every import in the package and the benchmarks."""
    edges = []
    for module, path in MODULES.items():
        tree = ast.parse(path.read_text(), str(path))
        for node in ast.walk(tree):
            if isinstance(node, (ast.Import, ast.ImportFrom)):
                edges += [(module, target, path, node.lineno) for target in _targets(module, node)]
    return edges


def _command(module: str):
    """The command a module of the command line belongs to (its own or its arguments'), or None for a shared one."""
    key = module.removeprefix("axial_jax.")
    if not key.startswith(f"{COMMANDS}.") or key in SHARED:
        return None
    return key.rpartition(".")[2]


def _where(path, line) -> str:
    return f"{path.relative_to(ROOT)}:{line}"


def test_every_module_has_a_layer_and_every_layer_entry_a_module():
    for module in MODULES:
        try:
            _layer(module)
        except KeyError:
            raise AssertionError(f"{module} is in no layer: add it to LAYERS in tests/test_layers.py") from None
    listed = {("axial_jax." + m).rstrip(".") for _, members in LAYERS for m in members}
    assert listed <= set(MODULES), f"LAYERS names modules that do not exist: {sorted(listed - set(MODULES))}"


def test_no_module_imports_a_higher_layer_or_a_sibling_command():
    problems = []
    for importer, imported, path, line in _imports():
        (low, low_name), (high, high_name) = _layer(importer), _layer(imported)
        if high > low:
            problems.append(f"{_where(path, line)}: {importer} ({low_name}) imports {imported}, of the higher "
                            f"layer {high_name}")
        elif _command(importer) and _command(imported) and _command(importer) != _command(imported):
            problems.append(f"{_where(path, line)}: {importer} imports {imported}: one command imports no "
                            f"other (shared pieces go to cli/common or the library)")
    assert not problems, "imports against the layers:\n" + "\n".join(problems)


def test_benchmarks_use_the_library_not_the_command_line():
    problems = [f"{_where(path, line)}: {importer} imports {imported}" for importer, imported, path, line in _imports()
                if importer.startswith(f"{BENCHMARKS}.") and imported.startswith("axial_jax.cli")]
    assert not problems, "benchmarks importing the command line's modules:\n" + "\n".join(problems)


def test_no_import_cycles():
    graph = {module: set() for module in MODULES}
    for importer, imported, _, _ in _imports():
        graph[importer].add(imported)
    index, low, stack, on_stack, cycles = {}, {}, [], set(), []

    def visit(v):  # Tarjan's strongly connected components
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in sorted(graph[v]):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while not component or component[-1] != v:
                component.append(stack.pop())
                on_stack.discard(component[-1])
            if len(component) > 1:
                cycles.append(sorted(component))

    for module in sorted(graph):
        if module not in index:
            visit(module)
    assert not cycles, "import cycles: " + "; ".join(" <-> ".join(c) for c in cycles)


def test_the_check_sees_lazy_and_relative_imports():
    """The parser's own cases: an import inside a function, ``from package import module``, relative."""
    tree = ast.parse("def f():\n    from axial_jax.output import plots\nfrom . import signals\nfrom ..model.scene import Scene\n")
    nodes = [n for n in ast.walk(tree) if isinstance(n, ast.ImportFrom)]
    found = sorted(t for n in nodes for t in _targets("axial_jax.data.reference", n))
    assert found == ["axial_jax.data.signals", "axial_jax.model.scene", "axial_jax.output.plots"]
