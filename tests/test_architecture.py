"""The rules of docs/architecture.md as tests, read from the source with ``ast`` (nothing is imported).

Each rule is its own test; a failure lists one sentence per offence, naming the rule and the
offending ``file:line``:

(a) the layers of the "Layers" table: a module of ``refsim/`` imports only its own layer or below
    (the table is encoded below as :data:`LAYERS`; :func:`test_layers_table_is_the_documented_one`
    checks it against the page), module-level and function-local imports alike;
(b) no import cycles among the modules of ``refsim/`` and ``plugins/``, module-level and
    function-local imports alike;
(c) a plugin imports no other plugin (only ``refsim``, the standard library, third-party packages and
    itself);
(d) no module of ``refsim/`` imports a plugin package;
(e) no string literal equal to a built-in method's name in the code of ``refsim/`` (docstrings
    excluded: a string expression that is the first statement of a module, class or function).

Imports under ``if TYPE_CHECKING:`` never run: (a) and (b) do not count them (an annotation may name a
type of a higher layer); (c) and (d) do.

``python tests/test_architecture.py`` prints the state of the tree (:func:`report`): long modules,
the largest classes, cycles, cross-plugin edges, method-name literals and function-local imports.
"""
from __future__ import annotations

import ast
import re
import sys
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
CORE = ROOT / "refsim"
PLUGINS = ROOT / "plugins"
ARCHITECTURE = ROOT / "docs" / "architecture.md"

#: The "Layers" table of docs/architecture.md, top first: (layer, module patterns).  A pattern is a
#: module name, or ``name.*`` for the modules of a package.  A module of refsim/ imports only modules
#: of its own layer or of a layer below.  Modules the page does not name yet are marked "not in the
#: table": the table should list them where they stand here.
LAYERS = [
    ("entry points", ["refsim.cli", "refsim.cli.*", "refsim.__main__",
                      "refsim"]),                          # the package's face: the API a user imports
    ("studies and tools", ["refsim.reproduce", "refsim.bench", "refsim.against_reference",
                           "refsim.correlation", "refsim.export", "refsim.testing", "refsim.oracle"]),
    ("many runs", ["refsim.sweep", "refsim.summary", "refsim.plots",
                   "refsim.animate"]),                     # not in the table: a run's frames, like plots
    ("one run", ["refsim.runner", "refsim.runner.*",       # the package loop, contract, stopping, report, resume
                 "refsim.checkpoint", "refsim.api"]),
    ("planning and registry", ["refsim.plan", "refsim.registry",
                               "refsim.builtin"]),         # not in the table: the core's own registrations
    ("the engine", ["refsim.simulation", "refsim.forces", "refsim.pairs", "refsim.kernels",
                    "refsim.compiled", "refsim.channel", "refsim.observers", "refsim.analysis",
                    "refsim.result", "refsim.storage",
                    "refsim.thermostat"]),                 # not in the table: the stripe thermostat (16)
    ("foundations", ["refsim.interfaces", "refsim.hookspecs", "refsim.theory", "refsim.scene",
                     "refsim.box", "refsim.state", "refsim.rigid", "refsim.machine",
                     "refsim.version",                     # not in the table: the version string
                     "refsim.presets"]),                   # not in the table: what a plugin's presets hook returns
]
#: height of each layer: foundations 0 ... entry points 6
HEIGHT = {name: len(LAYERS) - 1 - k for k, (name, _) in enumerate(LAYERS)}


# --------------------------------------------------------------------------- the source, parsed
@dataclass(frozen=True)
class Import:
    source: str          # importing module
    target: str          # imported module: one of ours, or the top-level name of an external one
    line: int
    local: bool          # inside a function (or lambda)
    type_checking: bool  # under ``if TYPE_CHECKING:`` (never executed)
    ours: bool           # target is a module of refsim/ or plugins/


@dataclass
class Module:
    name: str
    path: Path
    tree: ast.Module
    lines: int

    @property
    def rel(self) -> str:
        return self.path.relative_to(ROOT).as_posix()

    @property
    def is_package(self) -> bool:
        return self.path.name == "__init__.py"

    @property
    def top(self) -> str:
        return self.name.split(".")[0]


def _module_files():
    """``(dotted name, path)`` of every module of refsim/ and of the plugin packages in plugins/
    (their tests and conftest files are not modules of the code)."""
    roots = [(CORE, ROOT)] + [(p, PLUGINS) for p in sorted(PLUGINS.iterdir()) if (p / "__init__.py").is_file()]
    for pkg, base in roots:
        for path in sorted(pkg.rglob("*.py")):
            parts = path.relative_to(base).with_suffix("").parts
            if "__pycache__" in parts or "tests" in parts or path.name == "conftest.py":
                continue
            if parts[-1] == "__init__":
                parts = parts[:-1]
            yield ".".join(parts), path


@lru_cache(maxsize=1)
def modules() -> dict[str, Module]:
    out = {}
    for name, path in _module_files():
        text = path.read_text()
        out[name] = Module(name, path, ast.parse(text, filename=str(path)), len(text.splitlines()))
    return out


def plugin_packages() -> set[str]:
    """The top-level packages in plugins/."""
    return {m.top for m in modules().values() if m.path.is_relative_to(PLUGINS)}


def _is_type_checking(test: ast.expr) -> bool:
    return (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING") or \
        (isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING")


def _resolve(name: str, known) -> tuple[str, bool]:
    """The module an import of ``name`` binds: the longest prefix of it that is one of ours, else the
    top-level name of an external package."""
    parts = name.split(".")
    for k in range(len(parts), 0, -1):
        cand = ".".join(parts[:k])
        if cand in known:
            return cand, True
    return parts[0], False


@dataclass
class Scan:
    """What one pass over a module's tree finds."""
    imports: list            # [Import]
    strings: list            # [(value, line)] of the string constants that are not docstrings
    classes: list            # [(lines, name, line)] of every class, nested ones too


def _scan(mod: Module, known) -> Scan:
    """One ``ast.walk``: imports (inside a function: within a def's or lambda's lines; under
    ``if TYPE_CHECKING:``: within that block's lines), string constants but docstrings, classes."""
    package = mod.name if mod.is_package else mod.name.rpartition(".")[0]
    found, consts, classes, functions, guarded, docs = [], [], [], [], [], set()
    for node in ast.walk(mod.tree):
        if isinstance(node, (ast.Import, ast.ImportFrom)):
            found.append(node)
        elif isinstance(node, ast.Constant):
            if isinstance(node.value, str):
                consts.append(node)
        elif isinstance(node, ast.If) and _is_type_checking(node.test):
            guarded.append((node.body[0].lineno, node.body[-1].end_lineno))
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda)):
            functions.append((node.lineno, node.end_lineno))
        if isinstance(node, ast.ClassDef):
            classes.append((node.end_lineno - node.lineno + 1, node.name, node.lineno))
        if isinstance(node, (ast.Module, ast.ClassDef, ast.FunctionDef, ast.AsyncFunctionDef)) and node.body:
            st = node.body[0]                       # the docstring, if the first statement is a string
            if isinstance(st, ast.Expr) and isinstance(st.value, ast.Constant) and isinstance(st.value.value, str):
                docs.add(id(st.value))

    def within(line, spans):
        return any(a <= line <= b for a, b in spans)

    imps = []
    for node in sorted(found, key=lambda n: (n.lineno, n.col_offset)):
        local, tc = within(node.lineno, functions), within(node.lineno, guarded)
        if isinstance(node, ast.Import):
            targets = [alias.name for alias in node.names]
        else:
            if node.level:
                base = package.split(".")
                base = base[:len(base) - (node.level - 1)]
                stem = ".".join(base + ([node.module] if node.module else []))
            else:
                stem = node.module
            targets = [f"{stem}.{a.name}" if f"{stem}.{a.name}" in known else stem for a in node.names]
        for target in targets:
            t, ours = _resolve(target, known)
            imps.append(Import(mod.name, t, node.lineno, local, tc, ours))
    strings = [(c.value, c.lineno) for c in consts if id(c) not in docs]
    return Scan(imps, strings, classes)


@lru_cache(maxsize=1)
def scans() -> dict[str, Scan]:
    known = modules()
    return {name: _scan(mod, known) for name, mod in known.items()}


def imports() -> list[Import]:
    return [imp for sc in scans().values() for imp in sc.imports]


def _where(imp: Import) -> str:
    return f"{modules()[imp.source].rel}:{imp.line}"


def layer_of(name: str) -> str | None:
    for layer, patterns in LAYERS:
        for p in patterns:
            if name == p or (p.endswith(".*") and name.startswith(p[:-1])):
                return layer
    return None


# --------------------------------------------------------------------------- the findings
def layer_violations() -> list[str]:
    out = []
    for imp in imports():
        if imp.type_checking or not (imp.ours and imp.source.split(".")[0] == "refsim"
                                     and imp.target.split(".")[0] == "refsim"):
            continue
        src, dst = layer_of(imp.source), layer_of(imp.target)
        if src and dst and HEIGHT[dst] > HEIGHT[src]:
            out.append(f"Rule (a), a module imports only its own layer or below: {_where(imp)} "
                       f"({imp.source}, {src}) imports {imp.target} ({dst}).")
    return out


def unlayered() -> list[str]:
    return [f"Rule (a), every module of refsim/ has a layer: {m.rel}:1 ({m.name}) is in no row of "
            f"the Layers table." for m in modules().values() if m.top == "refsim" and layer_of(m.name) is None]


def import_graph(counted=lambda imp: not imp.type_checking) -> dict[str, dict[str, Import]]:
    """``{module: {imported module: first such import}}`` over our modules."""
    graph: dict[str, dict[str, Import]] = {name: {} for name in modules()}
    for imp in imports():
        if imp.ours and counted(imp):
            graph[imp.source].setdefault(imp.target, imp)
    return graph


def strongly_connected(graph) -> list[list[str]]:
    """Tarjan's strongly connected components (iterative), those that hold a cycle."""
    index, low, stack, on, comps = {}, {}, [], set(), []
    counter = 0
    for root in sorted(graph):
        if root in index:
            continue
        work = [(root, iter(sorted(graph[root])))]
        index[root] = low[root] = counter
        counter += 1
        stack.append(root)
        on.add(root)
        while work:
            v, children = work[-1]
            w = next(children, None)
            if w is not None:
                if w not in index:
                    index[w] = low[w] = counter
                    counter += 1
                    stack.append(w)
                    on.add(w)
                    work.append((w, iter(sorted(graph[w]))))
                elif w in on:
                    low[v] = min(low[v], index[w])
                continue
            work.pop()
            if work:
                low[work[-1][0]] = min(low[work[-1][0]], low[v])
            if low[v] == index[v]:
                comp = []
                while True:
                    w = stack.pop()
                    on.discard(w)
                    comp.append(w)
                    if w == v:
                        break
                if len(comp) > 1 or v in graph[v]:
                    comps.append(sorted(comp))
    return sorted(comps)


def _cycle_through(graph, comp: list[str]) -> list[str]:
    """A shortest cycle through the first module of ``comp`` inside ``comp`` (breadth first)."""
    start, members = comp[0], set(comp)
    prev, frontier = {}, [start]
    while frontier:
        nxt = []
        for v in frontier:
            for w in sorted(graph[v]):
                if w == start:
                    path = [v]
                    while path[-1] != start:
                        path.append(prev[path[-1]])
                    return [start] + path[::-1][1:] + [start] if v != start else [start, start]
                if w in members and w not in prev and w != start:
                    prev[w] = v
                    nxt.append(w)
        frontier = nxt
    return [start, start]


def import_cycles() -> list[str]:
    graph, out = import_graph(), []
    for comp in strongly_connected(graph):
        path = _cycle_through(graph, comp)
        steps = " -> ".join(f"{b} ({_where(graph[a][b])}{', in a function' if graph[a][b].local else ''})"
                            for a, b in zip(path, path[1:]))
        more = f" (the cycle's component: {', '.join(comp)})" if len(comp) > len(set(path)) else ""
        out.append(f"Rule (b), no import cycles: {path[0]} -> {steps}{more}.")
    return out


def cross_plugin_edges() -> list[str]:
    plugins = plugin_packages()
    return [f"Rule (c), a plugin imports no other plugin: {_where(imp)} ({imp.source}) imports {imp.target}."
            for imp in imports()
            if imp.source.split(".")[0] in plugins and imp.target.split(".")[0] in plugins
            and imp.target.split(".")[0] != imp.source.split(".")[0]]


def core_to_plugin_edges() -> list[str]:
    plugins = plugin_packages()
    return [f"Rule (d), no module of refsim/ imports a plugin: {_where(imp)} ({imp.source}) imports {imp.target}."
            for imp in imports()
            if imp.source.split(".")[0] == "refsim" and imp.target.split(".")[0] in plugins]


def builtin_method_names() -> set[str]:
    """``name`` of every Method subclass of the plugins in plugins/ (``name = "pd"`` in the class body
    of a module-level class)."""
    names, plugins = set(), plugin_packages()
    for m in modules().values():
        if m.top not in plugins:
            continue
        for node in m.tree.body:
            if isinstance(node, ast.ClassDef) and any(
                    (isinstance(b, ast.Name) and b.id == "Method") or (isinstance(b, ast.Attribute) and b.attr == "Method")
                    for b in node.bases):
                for st in node.body:
                    if isinstance(st, ast.Assign) and isinstance(st.value, ast.Constant) and \
                            isinstance(st.value.value, str) and any(isinstance(t, ast.Name) and t.id == "name"
                                                                    for t in st.targets):
                        names.add(st.value.value)
    return names


def method_name_literals() -> list[str]:
    names, mods = builtin_method_names(), modules()
    found = sorted((mods[name].rel, line, value) for name, sc in scans().items() if mods[name].top == "refsim"
                   for value, line in sc.strings if value in names)
    return [f"Rule (e), the core names no built-in method: {rel}:{line} has the literal {value!r}."
            for rel, line, value in found]


def function_local_imports(top: str) -> int:
    """Function-local import statements in refsim/ (``top="refsim"``) or plugins/ (``"plugins"``)."""
    plugins = plugin_packages()
    seen = {(i.source, i.line) for i in imports() if i.local
            and ((i.source.split(".")[0] == "refsim") == (top == "refsim"))
            and (top == "refsim" or i.source.split(".")[0] in plugins)}
    return len(seen)


def largest_classes(k: int = 5) -> list[tuple[int, str, str]]:
    mods = modules()
    sizes = [(n, f"{name}.{cls}", f"{mods[name].rel}:{line}") for name, sc in scans().items()
             for n, cls, line in sc.classes]
    return sorted(sizes, reverse=True)[:k]


def report(out=sys.stdout) -> None:
    """Print the state of the tree against the rules (run ``python tests/test_architecture.py``)."""
    def section(title, rows):
        print(f"\n## {title} ({len(rows)})", file=out)
        for r in rows or ["(none)"]:
            print(f"  {r}", file=out)

    mods = modules()
    section("modules over 400 lines", [f"{m.lines:5d}  {m.rel}" for m in
                                       sorted(mods.values(), key=lambda m: -m.lines) if m.lines > 400])
    section("largest classes (lines)", [f"{n:5d}  {name}  ({where})" for n, name, where in largest_classes()])
    section("import cycles (module-level and function-local)", import_cycles())
    section("cross-plugin edges", cross_plugin_edges())
    section("core -> plugin edges", core_to_plugin_edges())
    section("layer violations", layer_violations() + unlayered())
    section(f"method-name literals {sorted(builtin_method_names())} in refsim/", method_name_literals())
    print(f"\n## function-local imports: refsim/ {function_local_imports('refsim')}, "
          f"plugins/ {function_local_imports('plugins')}", file=out)


# --------------------------------------------------------------------------- the rules
def _check(offences):
    assert not offences, "\n".join(offences)


def test_layers_table_is_the_documented_one():
    """:data:`LAYERS` is the page's table: the same rows in the same order, every module the page
    names in its row (the data may name more: modules the page does not list yet)."""
    text = ARCHITECTURE.read_text()
    section = text[text.index("## Layers"):]
    section = section[:section.index("\n## ", 1)]
    rows = [r for r in section.splitlines()
            if r.startswith("| ") and not r.startswith("| layer") and not r.startswith("| ---")]
    documented = []
    for row in rows:
        layer, names = [c.strip() for c in row.strip("|").split("|")][:2]
        while re.search(r"\([^()]*\)", names):        # drop the parenthesised remarks, nested ones too
            names = re.sub(r"\([^()]*\)", "", names)
        mods = []
        for n in re.findall(r"`([^`]+)`", names):
            n = n.rstrip("/").removesuffix(".py").replace("/", ".")
            mods.append(n if n.startswith("refsim") else f"refsim.{n}")
        documented.append((layer, mods))
    assert [layer for layer, _ in documented] == [layer for layer, _ in LAYERS], \
        "Rule (a), the layers are the documented ones: the rows of docs/architecture.md's Layers table " \
        "differ from tests/test_architecture.py's LAYERS."
    wrong = [f"Rule (a), the layers are the documented ones: docs/architecture.md puts {n} in layer "
             f"{layer!r}, tests/test_architecture.py's LAYERS in {layer_of(n)!r}."
             for layer, mods in documented for n in mods if layer_of(n) != layer]
    _check(wrong)


def test_every_core_module_has_a_layer():
    _check(unlayered())


def test_modules_import_only_their_layer_or_below():
    _check(layer_violations())


def test_no_import_cycles():
    _check(import_cycles())


def test_no_plugin_imports_another_plugin():
    _check(cross_plugin_edges())


def test_the_core_imports_no_plugin():
    _check(core_to_plugin_edges())


def test_the_core_names_no_builtin_method():
    assert {"pd", "sph", "analytic"} <= builtin_method_names(), \
        "Rule (e), the built-in method names are found: the plugins' Method classes were not read."
    _check(method_name_literals())


#: lines above which a module says at the top of its docstring why it is one piece ("Size: ...")
MAX_LINES = 400


def test_a_long_module_says_why_it_is_one_piece():
    """Rule (f): a module over :data:`MAX_LINES` lines carries a sentence beginning "Size:" in its
    docstring, the reason it is not split (one idea, one room)."""
    offences = []
    for m in modules().values():
        if m.lines > MAX_LINES:
            doc = ast.get_docstring(ast.parse((ROOT / m.rel).read_text())) or ""
            if "Size:" not in doc:
                offences.append(f"Rule (f), a module over {MAX_LINES} lines says why it is one piece: {m.rel}:1 "
                                f"has {m.lines} lines and no 'Size:' sentence in its docstring.")
    _check(offences)


#: Core modules with behaviour but no test file of their own name, and where that behaviour is tested
#: (the files must exist; a module that gets its own test file leaves this table).  The aim is one
#: test file per module; this table is the map of what is not yet so.
TESTED_IN = {
    "refsim": ["test_newcomer.py"],                       # the face: names a newcomer imports
    "refsim.against_reference": ["test_bench.py"],
    "refsim.api": ["test_trust.py", "test_plan.py", "test_newcomer.py"],
    "refsim.channel": ["test_scene.py", "test_verification.py", "plugins/refsim_pd/tests/test_pd.py"],
    "refsim.cli": ["test_newcomer.py", "test_hostile.py", "test_trust.py"],
    "refsim.cli.common": ["test_newcomer.py"],
    "refsim.cli.fit": ["test_correlation.py"],
    "refsim.cli.methods": ["test_plugins.py"],
    "refsim.cli.plot": ["test_hostile.py"],
    "refsim.cli.run": ["test_newcomer.py", "test_trust.py"],
    "refsim.export": ["test_correlation.py"],
    "refsim.forces": ["test_kit.py", "test_compiled.py", "plugins/refsim_pd/tests/test_pd.py"],
    "refsim.interfaces": ["test_runner.py", "test_plugins.py"],
    "refsim.kernels": ["test_compiled.py"],
    "refsim.machine": ["test_bench.py"],
    "refsim.plots": ["test_newcomer.py", "test_hostile.py"],
    "refsim.registry": ["test_plugins.py", "test_presets.py"],
    "refsim.result": ["test_trust.py", "test_storage.py"],
    "refsim.runner.contract": ["test_runner.py", "test_newcomer.py"],
    "refsim.runner.loop": ["test_runner.py", "test_kill_resume.py"],
    "refsim.runner.resume": ["test_checkpoint.py", "test_kill_resume.py"],
    "refsim.runner.stopping": ["test_runner.py", "test_verification.py"],
    "refsim.summary": ["test_sweep.py", "test_resolution.py"],
    "refsim.testing": ["test_kit.py", "test_example_plugin.py"],
}
#: core modules without behaviour of their own (a declaration, a constant, an entry point's shim)
NO_BEHAVIOUR = {"refsim.version", "refsim.cli.__main__", "refsim.builtin", "refsim.hookspecs"}


def test_every_core_module_has_its_tests():
    """Rule (g): a module of refsim/ has a test file of its name (tests/test_<module>.py or beside a
    plugin), or :data:`TESTED_IN` says where it is tested, or it has no behaviour."""
    names = {p.stem[len("test_"):] for p in ROOT.glob("tests/test_*.py")} | \
        {p.stem[len("test_"):] for p in PLUGINS.glob("*/tests/test_*.py")}
    offences = []
    for m in modules().values():
        if m.top != "refsim" or m.name in NO_BEHAVIOUR:
            continue
        stem = m.name.rsplit(".", 1)[-1]
        own = stem in names
        if own and m.name in TESTED_IN:
            offences.append(f"Rule (g), every core module has its tests: {m.rel}:1 has its own test file now; "
                            f"remove it from TESTED_IN.")
        elif not own and m.name not in TESTED_IN:
            offences.append(f"Rule (g), every core module has its tests: {m.rel}:1 has no tests/test_{stem}.py "
                            "and no entry in TESTED_IN saying where it is tested.")
        for f in TESTED_IN.get(m.name, []):
            if not (ROOT / ("" if f.startswith("plugins/") else "tests") / f).is_file():
                offences.append(f"Rule (g), every core module has its tests: TESTED_IN names {f} for {m.rel}, "
                                "which does not exist.")
    _check(offences)


def test_the_checks_see_what_they_check():
    """The parser finds what the rules are about: modules of every package, imports of both kinds."""
    assert {"refsim", "refsim.registry", "refsim_pd", "refsim_sph", "refsim_analytic"} <= set(modules())
    assert plugin_packages() >= {"refsim_pd", "refsim_sph", "refsim_analytic"}
    assert any(i.local for i in imports()) and any(not i.local for i in imports())
    graph = {"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"d"}, "e": {"a"}}
    assert strongly_connected(graph) == [["a", "b", "c"], ["d"]]
    assert _cycle_through(graph, ["a", "b", "c"]) == ["a", "b", "c", "a"]


if __name__ == "__main__":
    report()
