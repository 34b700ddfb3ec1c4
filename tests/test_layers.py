"""The house's layers hold (docs/architecture.md): every module of warpose imports, at module top,
only modules of the layers its layer may import, and the import graph has no cycle.

The layers are read from docs/architecture.md itself (its table "layer | modules | may import",
the list of heavy optional packages and the table of oversized modules), so the doc and this
test are one table; the imports are read from the source (the AST of every file), so a lazy
import cannot hide an edge:

* every module of the package is named by the table (a module or a package ``name/``), and
  every name of the table is a module: a module the table does not name is an error;
* warpose's own modules are imported at module top, never inside a function (the one exception:
  the package's lazy face, ``warpose.__getattr__``); inside a function only the heavy optional
  packages are imported (and Warp's private modules, behind a version guard);
* ``importlib.import_module`` (and ``__import__``) calls are edges of the graph too: of the
  module they name, or, with a computed name, of every warpose module named in the function;
* each module imports only the layers its layer may import; the graph of warpose's own imports
  is acyclic, and every module imports;
* the modules below Warp (skeletons, geometry, files, results, metrics, pictures, USD) run where
  Warp is not even imported;
* ``warpose.kernels`` is an ordinary package of the source tree: the top-level ``kernels/``
  folder, through the ``warpose/kernels`` link, with no ``__path__`` trick; every kernel module
  declares ``__all__``;
* no module passes :data:`LINE_BOUND` lines unless its docstring says it is "one cohesive
  thing" (any case) or the doc's table of oversized modules names it (and a module named there
  is still over the bound).
"""

from __future__ import annotations

import ast
import importlib
import os
import re
import sys
from pathlib import Path

import pytest
from faultkit import run as scaled_run  # noqa: E402  (waits scaled by WARPOSE_TEST_TIMEOUT_SCALE)

ROOT = Path(__file__).resolve().parents[1]
PKG = ROOT / "warpose"
DOC = ROOT / "docs" / "architecture.md"
DOC_TEXT = DOC.read_text()

#: Warp's private modules, read behind a guard against other Warp versions (warpose.device, .kernel_cache).
LAZY_OK_PREFIXES = ("warp._src",)
#: Modules that must run without Warp.
WARP_FREE = ("warpose.skeleton", "warpose.geometry64", "warpose.io", "warpose.clean", "warpose.result",
             "warpose.dataset", "warpose.metrics", "warpose.plot", "warpose.usd", "warpose.view", "warpose.models",
             "warpose.camera")
#: The line bound of the doc's "File size" rule (about 500 lines), and the words that lift it.
LINE_BOUND = 550
COHESIVE = "one cohesive thing"
#: Functions that may compute the name they import (their warpose modules named as strings in them).
DYNAMIC_IMPORTERS = {("warpose.kernel_cache", "_kernel_modules")}


# --------------------------------------------------------------------------- the doc's tables


def _cells(line: str) -> list[str]:
    line = line.strip()
    return [c.strip() for c in line.strip("|").split("|")] if line.startswith("|") else []


def doc_table(*header: str) -> list[list[str]]:
    """The rows (lists of cells) of the table of docs/architecture.md whose header row begins
    with the cells ``header``."""
    lines = DOC_TEXT.splitlines()
    for i, line in enumerate(lines[:-1]):
        if _cells(line)[: len(header)] == list(header) and set(lines[i + 1]) <= set("|-: "):
            rows = []
            for row in lines[i + 2:]:
                if not _cells(row):
                    break
                rows.append(_cells(row))
            assert rows, f"{DOC.name}: the table {header} is empty"
            return rows
    raise AssertionError(f"{DOC.name} has no table headed {' | '.join(header)}")


def _names(cell: str) -> list[str]:
    """The comma-separated names of a cell, remarks in parentheses and backticks dropped."""
    plain = re.sub(r"\([^)]*\)", "", cell).replace("`", "")
    return [n.strip() for n in plain.split(",") if n.strip()]


def _module_name(entry: str) -> str:
    """``warpose.x.y`` of a table entry ``x/y`` or ``x/``; ``__init__`` is the package."""
    if entry == "__init__":
        return "warpose"
    return "warpose." + entry.rstrip("/").replace("/", ".")


def _layer_table() -> tuple[dict, dict]:
    """(entry -> (layer, is a package), layer -> the layers it may import) of the doc's table."""
    rows = doc_table("layer", "modules", "may import")
    entries, allowed = {}, {}
    for row in rows:
        assert len(row) == 3, f"{DOC.name}: a row of the layer table has {len(row)} cells: {row}"
        layer, modules, may = row
        assert layer not in allowed, f"{DOC.name}: layer {layer} has two rows"
        for e in _names(modules):
            name = _module_name(e)
            assert name not in entries, f"{DOC.name}: {e} is in two layers ({entries[name][0]}, {layer})"
            entries[name] = (layer, e.endswith("/"))
        allowed[layer] = may
    layers = list(allowed)
    may_import = {}
    for layer, may in allowed.items():
        words = re.sub(r"\([^)]*\)", "", may).replace("`", "").strip()
        if words == "all":
            got = set(layers)
        elif words.startswith("all but "):
            but = {w.strip() for w in re.split(r",| and ", words[len("all but "):]) if w.strip()}
            assert but <= set(layers), f"{DOC.name}: layer {layer}: no layer {sorted(but - set(layers))}"
            got = set(layers) - but
        else:
            got = set(_names(words))
            assert got <= set(layers), f"{DOC.name}: layer {layer} may import unknown layers {sorted(got - set(layers))}"
        may_import[layer] = got
    return entries, may_import


def _heavy_packages() -> set[str]:
    """The doc's list "Heavy optional packages (...)"."""
    m = re.search(r"Heavy optional packages \(([^)]*)\)", DOC_TEXT)
    assert m, f"{DOC.name} lists no heavy optional packages"
    return set(_names(" ".join(m.group(1).split())))


ENTRIES, MAY_IMPORT = _layer_table()
#: What a function may import (the heavy optional packages, at the top of the function that needs them).
LAZY_OK = _heavy_packages()


def _modules() -> dict[str, Path]:
    """Module name -> file, for every module of the package (the kernels through their link)."""
    out = {}
    for dirpath, _, files in os.walk(PKG, followlinks=True):
        for f in files:
            if f.endswith(".py"):
                p = Path(dirpath) / f
                parts = p.relative_to(ROOT).with_suffix("").parts
                name = ".".join(parts[:-1] if parts[-1] == "__init__" else parts)
                out[name] = p
    return out


MODULES = _modules()


def _layer(name: str) -> str | None:
    """The layer of a module: its own entry of the table, else its nearest package entry
    (``name/``); None where the table names neither."""
    hits = [k for k, (_, package) in ENTRIES.items() if name == k or (package and name.startswith(k + "."))]
    return ENTRIES[max(hits, key=len)][0] if hits else None


def _resolve(module: str, node: ast.ImportFrom | ast.Import) -> list[str]:
    """The warpose modules an import statement of ``module`` names."""
    if isinstance(node, ast.Import):
        return [a.name for a in node.names if a.name.split(".")[0] == "warpose"]
    if node.level == 0:
        base = node.module or ""
        if base.split(".")[0] != "warpose":
            return []
    else:
        pkg = module if MODULES[module].name == "__init__.py" else module.rsplit(".", 1)[0]
        parts = pkg.split(".")
        parts = parts[: len(parts) - (node.level - 1)]
        base = ".".join(parts + ([node.module] if node.module else []))
    out = []
    for a in node.names:  # ``from . import step`` names a module
        sub = f"{base}.{a.name}"
        out.append(sub if sub in MODULES else base)
    return out


def _package_of(module: str) -> str:
    return module if MODULES[module].name == "__init__.py" else module.rsplit(".", 1)[0]


def _dynamic(module: str, tree: ast.Module) -> tuple[set, list]:
    """(the edges of ``module``'s ``importlib.import_module`` and ``__import__`` calls, the
    calls whose modules cannot be told) (the package's lazy face, ``warpose.__getattr__``,
    aside). A call with a constant name is an edge to that module (a relative name resolved
    against the module's package); a call with a computed name, in a function of
    :data:`DYNAMIC_IMPORTERS`, is an edge to every warpose module that function names in a
    string; anywhere else it is a call that cannot be told."""
    edges, unknown = set(), []
    scopes = [(n.name, n) for n in tree.body if isinstance(n, (ast.FunctionDef, ast.AsyncFunctionDef))]
    scopes += [(f"{c.name}.{n.name}", n) for c in tree.body if isinstance(c, ast.ClassDef) for n in c.body
               if isinstance(n, (ast.FunctionDef, ast.AsyncFunctionDef))]
    scopes.append(("<module>", tree))
    seen = set()
    for fn, scope in scopes:
        for node in ast.walk(scope):
            if not isinstance(node, ast.Call) or id(node) in seen:
                continue
            f = node.func
            name = f.attr if isinstance(f, ast.Attribute) else f.id if isinstance(f, ast.Name) else None
            if name not in ("import_module", "__import__"):
                continue
            seen.add(id(node))
            if module == "warpose" and fn == "__getattr__":
                continue  # the lazy face (PEP 562), as its from-imports
            arg = node.args[0] if node.args else None
            if isinstance(arg, ast.Constant) and isinstance(arg.value, str):
                target = arg.value
                if target.startswith("."):
                    level = len(target) - len(target.lstrip("."))
                    parts = _package_of(module).split(".")
                    target = ".".join(parts[: len(parts) - (level - 1)] + [target.lstrip(".")])
                if target.split(".")[0] == "warpose":
                    edges.add(target)
            elif (module, fn) in DYNAMIC_IMPORTERS:
                edges.update(n.value for n in ast.walk(scope) if isinstance(n, ast.Constant)
                             and isinstance(n.value, str) and n.value in MODULES)
            else:
                unknown.append(f"{module}: {fn}() line {node.lineno} imports a computed name")
    return edges, unknown


def _imports(module: str):
    """(module-level warpose imports and importlib edges, function-level import statements as
    (function, statement), importlib calls that cannot be told)."""
    tree = ast.parse(MODULES[module].read_text())
    top, inner = set(), []
    for node in ast.walk(tree):
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
            for sub in ast.walk(node):
                if isinstance(sub, (ast.Import, ast.ImportFrom)):
                    inner.append((node.name, sub))
    inner_ids = {id(s) for _, s in inner}
    for node in ast.walk(tree):
        if isinstance(node, (ast.Import, ast.ImportFrom)) and id(node) not in inner_ids:
            top.update(m for m in _resolve(module, node) if m != module)
    dynamic, unknown = _dynamic(module, tree)
    top.update(m for m in dynamic if m != module)
    return top, inner, unknown


IMPORTS = {m: _imports(m) for m in MODULES}
GRAPH = {m: imp[0] for m, imp in IMPORTS.items()}


def test_every_module_is_named_by_the_docs_layer_table():
    """A module the table of docs/architecture.md does not name is an error (no catch-all), and
    every name of the table is a module."""
    assert "warpose.jobs" in MODULES and "warpose.kernels.fitness" in MODULES and "warpose.cli" in MODULES
    assert {"core", "kernels", "search", "api", "jobs", "cli"} <= set(MAY_IMPORT)
    unknown = sorted(m for m in MODULES if _layer(m) is None)
    assert not unknown, (f"modules in no layer of {DOC.name}'s table (add each to its layer's row): "
                         + ", ".join(unknown))
    missing = sorted(e for e in ENTRIES if e not in MODULES)
    assert not missing, f"{DOC.name}'s layer table names modules that do not exist: {', '.join(missing)}"


def test_a_module_outside_the_table_would_be_an_error():
    """The lookup has no catch-all: a made-up module of the package is in no layer, one inside a
    package entry is in the package's."""
    assert _layer("warpose.no_such_module") is None and _layer("warpose") == "core"
    assert _layer("warpose.jobs.no_such_module") == "jobs" and _layer("warpose.models.render") == "runtime"
    assert _layer("warpose.models.urdf") == "core" and _layer("warpose.trackx") is None


def test_importlib_edges_are_imports():
    """``importlib.import_module`` calls are edges (kernel_cache compiles the search's step
    module through one); a call whose module cannot be told is an error."""
    assert "warpose.search.step" in GRAPH["warpose.kernel_cache"]
    unknown = [u for imp in IMPORTS.values() for u in imp[2]]
    assert not unknown, ("importlib calls with computed names (name the function in DYNAMIC_IMPORTERS, "
                         "its modules as strings):\n" + "\n".join(unknown))
    # a made-up module's calls: a constant name, a relative one, a computed one outside the list
    tree = ast.parse("import importlib\nimportlib.import_module('warpose.cli')\n"
                     "def f(x):\n    importlib.import_module('.api', __name__)\n    importlib.import_module(x)\n")
    MODULES["warpose.search.fake"] = PKG / "search" / "fake.py"
    try:
        edges, unknown = _dynamic("warpose.search.fake", tree)
    finally:
        del MODULES["warpose.search.fake"]
    assert edges == {"warpose.cli", "warpose.search.api"} and len(unknown) == 1, (edges, unknown)


def test_no_module_passes_about_500_lines_unless_it_says_why():
    """Over :data:`LINE_BOUND` lines a module's docstring says it is "one cohesive thing", or the
    doc's table of oversized modules names it (to be split); a module of that table is still over."""
    listed = {_module_name(_names(row[0])[0]) for row in doc_table("oversized module")}
    long, cohesive = {}, set()
    for m, p in MODULES.items():
        text = p.read_text()
        n = len(text.splitlines())
        if n > LINE_BOUND:
            long[m] = n
            if COHESIVE in " ".join((ast.get_docstring(ast.parse(text)) or "").lower().split()):
                cohesive.add(m)
    bad = sorted(f"{m} ({long[m]} lines)" for m in long if m not in cohesive and m not in listed)
    assert not bad, (f"over {LINE_BOUND} lines without \"{COHESIVE}\" in the docstring (split it, say why it is "
                     f"one thing, or list it in {DOC.name}'s oversized table): " + ", ".join(bad))
    stale = sorted(m for m in listed if m not in long or m in cohesive)
    assert not stale, f"{DOC.name}'s oversized table lists modules no longer oversized: {', '.join(stale)}"


def test_warposes_own_modules_are_imported_at_module_top():
    """Inside a function only heavy optional packages are imported, never a module of warpose."""
    bad = []
    for m in MODULES:
        for fn, node in IMPORTS[m][1]:
            if m == "warpose" and fn == "__getattr__":
                continue  # the package's lazy face (PEP 562)
            names = [a.name for a in node.names] if isinstance(node, ast.Import) else [node.module or ""]
            own = node.level > 0 if isinstance(node, ast.ImportFrom) else False
            for n in names:
                if own or n.split(".")[0] == "warpose" or not (n.split(".")[0] in LAZY_OK or n.startswith(LAZY_OK_PREFIXES)):
                    bad.append(f"{m}: {fn}() imports {'.' * getattr(node, 'level', 0)}{n}")
    assert not bad, "imports inside functions:\n" + "\n".join(bad)


def test_imports_point_down_the_layers():
    bad = [f"{m} ({_layer(m)}) imports {d} ({_layer(d)})" for m, deps in GRAPH.items() for d in sorted(deps)
           if _layer(d) not in MAY_IMPORT.get(_layer(m), ())]
    assert not bad, "imports against the layers:\n" + "\n".join(bad)


def test_the_import_graph_has_no_cycle():
    state: dict[str, int] = {}
    stack: list[str] = []

    def visit(m):
        state[m] = 1
        stack.append(m)
        for d in sorted(GRAPH.get(m, ())):
            if state.get(d) == 1:
                raise AssertionError("import cycle: " + " -> ".join(stack[stack.index(d):] + [d]))
            if d not in state:
                visit(d)
        stack.pop()
        state[m] = 2

    for m in sorted(GRAPH):
        if m not in state:
            visit(m)


@pytest.mark.parametrize("module", sorted(m for m in MODULES if m not in ("warpose.blender_addon", "warpose.__main__")))
def test_every_module_imports(module):
    importlib.import_module(module)


def test_the_modules_below_warp_run_without_it():
    code = ("import sys; import " + ", ".join(WARP_FREE) + "\n"
            "print(sorted(m for m in sys.modules if m == 'warp' or m.startswith('warp.')))")
    out = scaled_run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300,
                     env={**os.environ, "PYTHONPATH": str(ROOT)}, cwd=ROOT)
    assert out.returncode == 0, out.stderr[-3000:]
    assert out.stdout.strip() == "[]", out.stdout


def test_the_kernels_are_an_ordinary_package_of_the_source_tree():
    code = ("import warpose, warpose.kernels, warpose.kernels.fitness as f\n"
            "print(len(warpose.__path__), warpose.kernels.__name__, f.__name__, warpose.kernels.__file__)")
    out = scaled_run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300,
                     env={**os.environ, "PYTHONPATH": str(ROOT)}, cwd=ROOT / "tests")
    assert out.returncode == 0, out.stderr[-3000:]
    n, name, fname, path = out.stdout.split()
    assert (n, name, fname) == ("1", "warpose.kernels", "warpose.kernels.fitness")
    assert Path(path).resolve() == (ROOT / "kernels" / "__init__.py").resolve()  # the top-level folder's files
    assert (PKG / "kernels").is_symlink() and (PKG / "kernels").resolve() == (ROOT / "kernels").resolve()


def test_every_kernel_module_declares_all():
    for m, p in MODULES.items():
        if not m.startswith("warpose.kernels.") or p.name == "__init__.py":
            continue
        mod = importlib.import_module(m)
        assert isinstance(getattr(mod, "__all__", None), (list, tuple)) and mod.__all__, f"{m} has no __all__"
        missing = [n for n in mod.__all__ if not hasattr(mod, n)]
        assert not missing, f"{m}.__all__ names what it lacks: {missing}"
