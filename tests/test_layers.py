"""The house's layers hold (docs/architecture.md): every module of warpose is named by the doc's
table of modules, imports only the layers its layer may import, and the import graph has no cycle.

The rules are read from docs/architecture.md itself (its table "layer | may import", its table
"module | layer | owns", the list of heavy optional packages, the search's runner, the table of
modules that run the search from above ``api`` and the table of oversized modules), so the doc
and this test are one table; the imports are read from the source (the AST of every file), so a
lazy import cannot hide an edge. The checker is :class:`House`, built from a package tree and
the doc's text, so the tests below also run it on a made-up tree with a made-up doc and see it
refuse what it must:

* every module of the package (every ``.py`` file, a package's ``__init__`` included) has a row
  of the table of modules, and every row is a module: a module the table does not name is an
  error, wherever it is (no package catch-all);
* the layers table lists the layers from the bottom up, and a layer may import only itself and
  layers of the rows above it (so "may import" points down; a layer may skip the layers between);
* warpose's own modules are imported at module top, never inside a function (the exceptions:
  the lazy faces, ``warpose.__getattr__`` and those of the doc's list "Lazy faces (...)", whose
  imports, the package's own aside, are edges of the graph); inside a function only the heavy optional
  packages are imported (and Warp's private modules, behind a version guard);
* ``importlib.import_module`` (and ``__import__``) calls are edges of the graph too: of the
  module they name, or, with a computed name, of every warpose module named in the function;
* each module imports only the layers its layer may import; the graph of warpose's own imports
  is acyclic, and every module imports;
* the search's runner is imported by the search layer and ``api`` only (api is the one door to
  running a search), but for the modules the doc's table of exceptions names;
* the modules of the core and outputs layers (and metrics) run where Warp is not even imported;
* ``warpose.kernels`` is an ordinary package of the source tree: the top-level ``kernels/``
  folder, through the ``warpose/kernels`` link, with no ``__path__`` trick; every kernel module
  declares ``__all__``;
* no module passes :data:`LINE_BOUND` lines unless its docstring says why it is one thing ("one
  cohesive thing", then a colon and what the one thing holds) or the doc's table of oversized
  modules names it (and a module named there is still over the bound).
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
DOC = ROOT / "docs" / "architecture.md"

#: Warp's private modules, read behind a guard against other Warp versions (warpose.device, .kernel_cache).
LAZY_OK_PREFIXES = ("warp._src",)
#: The layers whose modules must run without Warp (the doc's "no Warp" layers), and metrics and the
#: search's settings (``SearchConfig``, behind the search package's lazy face) beside them.
WARP_FREE_LAYERS = ("core", "outputs")
WARP_FREE_MORE = ("warpose.metrics", "warpose.search.config")
#: The line bound of the doc's "File size" rule (about 500 lines), and the words that lift it:
#: "one cohesive thing", then (in the same sentence) a colon and at least four words of what it holds.
LINE_BOUND = 550
COHESIVE = re.compile(r"one cohesive thing[^.:]*:\s*(\S+\s+){3,}\S")
#: The layers that may import the search's runner: the search itself and the one door, api.
DOOR = ("search", "api")
#: Functions that may compute the name they import (their warpose modules named as strings in them).
DYNAMIC_IMPORTERS = {("warpose.kernel_cache", "_kernel_modules")}


# --------------------------------------------------------------------------- the doc's tables


def _cells(line: str) -> list[str]:
    line = line.strip()
    return [c.strip() for c in line.strip("|").split("|")] if line.startswith("|") else []


def doc_table(text: str, *header: str, required: bool = True) -> list[list[str]]:
    """The rows (lists of cells) of the table of ``text`` whose header row begins with the cells
    ``header`` (none where ``required`` is false and there is no such table)."""
    lines = text.splitlines()
    for i, line in enumerate(lines[:-1]):
        if [c.lower() for c in _cells(line)[: len(header)]] == list(header) and set(lines[i + 1]) <= set("|-: "):
            rows = []
            for row in lines[i + 2:]:
                if not _cells(row):
                    break
                rows.append(_cells(row))
            assert rows or not required, f"the doc's table {header} is empty"
            return rows
    assert not required, f"the doc has no table headed {' | '.join(header)}"
    return []


def _names(cell: str) -> list[str]:
    """The comma-separated names of a cell, remarks in parentheses and backticks dropped."""
    plain = re.sub(r"\([^)]*\)", "", cell).replace("`", "")
    return [n.strip() for n in plain.split(",") if n.strip()]


def _module_name(entry: str, package: str = "warpose") -> str:
    """``warpose.x.y`` of a table entry ``x/y``; ``x/__init__`` is the package ``warpose.x`` and
    ``__init__`` the package itself."""
    parts = entry.replace("`", "").strip().split("/")
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join([package] + parts)


def _listed(text: str, label: str) -> set[str]:
    """The names of the doc's sentence ``label (a, b, c)``."""
    m = re.search(re.escape(label) + r" \(([^)]*)\)", text)
    assert m, f"the doc has no list \"{label} (...)\""
    return set(_names(" ".join(m.group(1).split())))


class House:
    """The house as the checker sees it: the package ``package`` under ``root`` (read from its
    files' ASTs, never imported) and the architecture doc ``doc`` that draws it. Each check is a
    method returning its problems, one line each (none: the rule holds)."""

    def __init__(self, root: Path, doc: str, package: str = "warpose"):
        self.root, self.package, self.doc = Path(root), package, doc
        self.modules = self._modules()
        self.order, self.may_import, self.table_problems = self._layers()
        self.entries = self._entries()
        self.heavy = _listed(doc, "Heavy optional packages")
        self.runner = {_module_name(e, package) for e in _listed(doc, "The search's runner")}
        # packages whose ``__getattr__`` loads their modules lazily (PEP 562): the package's own
        # face, and those of the doc's list "Lazy faces (...)"
        faces = _listed(doc, "Lazy faces") if "Lazy faces (" in doc else set()
        self.faces = {package} | {_module_name(e, package) for e in faces}
        self.imports = {m: self._imports(m) for m in self.modules}
        self.graph = {m: imp[0] for m, imp in self.imports.items()}

    # ------------------------------------------------------------------ reading

    def _modules(self) -> dict[str, Path]:
        """Module name -> file, for every module of the package (the kernels through their link)."""
        out = {}
        for dirpath, _, files in os.walk(self.root / self.package, followlinks=True):
            for f in files:
                if f.endswith(".py"):
                    p = Path(dirpath) / f
                    parts = p.relative_to(self.root).with_suffix("").parts
                    out[".".join(parts[:-1] if parts[-1] == "__init__" else parts)] = p
        return out

    def _layers(self) -> tuple[list, dict, list]:
        """(the layers from the bottom up, layer -> the layers it may import, the table's own
        problems: a layer allowed to import a layer of a later row, an unknown layer)."""
        rows = doc_table(self.doc, "layer", "may import")
        order = [r[0] for r in rows]
        may, bad = {}, []
        for i, (layer, words, *_) in enumerate(rows):
            words = re.sub(r"\([^)]*\)", "", words).replace("`", "").strip()
            if words == "all":
                got = set(order[: i + 1])
            elif words.startswith("all but "):
                but = {w.strip() for w in re.split(r",| and ", words[len("all but "):]) if w.strip()}
                bad += [f"layer {layer}: 'all but' names no layer {w}" for w in sorted(but - set(order))]
                got = set(order[: i + 1]) - but
            else:
                got = set(_names(words))
            bad += [f"layer {layer} may import {d}, which is not a layer below it" for d in sorted(got)
                    if d not in order[: i + 1]]
            may[layer] = got
        if len(set(order)) != len(order):
            bad.append(f"a layer has two rows: {order}")
        return order, may, bad

    def _entries(self) -> dict[str, str]:
        """Module name -> layer, from the table of modules."""
        out = {}
        for row in doc_table(self.doc, "module", "layer"):
            name, layer = _module_name(row[0], self.package), row[1].replace("`", "").strip()
            if name in out:
                self.table_problems.append(f"{row[0]} has two rows of the table of modules")
            if layer not in self.may_import:
                self.table_problems.append(f"{row[0]}: no layer {layer!r} in the layers table")
            if len(row) < 3 or not row[2].strip():
                self.table_problems.append(f"{row[0]}: the table of modules does not say what it owns")
            out[name] = layer
        return out

    def layer(self, name: str) -> str | None:
        """The layer of a module: its row of the table of modules; None where it has none."""
        return self.entries.get(name)

    def _package_of(self, module: str) -> str:
        return module if self.modules[module].name == "__init__.py" else module.rsplit(".", 1)[0]

    def _resolve(self, module: str, node: ast.ImportFrom | ast.Import) -> list[str]:
        """The package's modules an import statement of ``module`` names."""
        if isinstance(node, ast.Import):
            return [a.name for a in node.names if a.name.split(".")[0] == self.package]
        if node.level == 0:
            base = node.module or ""
            if base.split(".")[0] != self.package:
                return []
        else:
            parts = self._package_of(module).split(".")
            parts = parts[: len(parts) - (node.level - 1)]
            base = ".".join(parts + ([node.module] if node.module else []))
        out = []
        for a in node.names:  # ``from . import step`` names a module
            sub = f"{base}.{a.name}"
            out.append(sub if sub in self.modules else base)
        return out

    def _dynamic(self, module: str, tree: ast.Module) -> tuple[set, list]:
        """(the edges of ``module``'s ``importlib.import_module`` and ``__import__`` calls, the
        calls whose modules cannot be told) (the package's lazy face, ``__getattr__`` of the
        package's ``__init__``, aside). A call with a constant name is an edge to that module (a
        relative name resolved against the module's package); a call with a computed name, in a
        function of :data:`DYNAMIC_IMPORTERS`, is an edge to every module of the package that
        function names in a string; anywhere else it is a call that cannot be told."""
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
                if module in self.faces and fn == "__getattr__":
                    continue  # a lazy face (PEP 562), as its from-imports
                arg = node.args[0] if node.args else None
                if isinstance(arg, ast.Constant) and isinstance(arg.value, str):
                    target = arg.value
                    if target.startswith("."):
                        level = len(target) - len(target.lstrip("."))
                        parts = self._package_of(module).split(".")
                        target = ".".join(parts[: len(parts) - (level - 1)] + [target.lstrip(".")])
                    if target.split(".")[0] == self.package:
                        edges.add(target)
                elif (module, fn) in DYNAMIC_IMPORTERS:
                    edges.update(n.value for n in ast.walk(scope) if isinstance(n, ast.Constant)
                                 and isinstance(n.value, str) and n.value in self.modules)
                else:
                    unknown.append(f"{module}: {fn}() line {node.lineno} imports a computed name")
        return edges, unknown

    def _imports(self, module: str):
        """(module-level imports of the package's modules and importlib edges, function-level
        import statements as (function, statement), importlib calls that cannot be told)."""
        tree = ast.parse(self.modules[module].read_text())
        top, inner = set(), []
        for node in ast.walk(tree):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                for sub in ast.walk(node):
                    if isinstance(sub, (ast.Import, ast.ImportFrom)):
                        inner.append((node.name, sub))
        # a lazy face's imports are edges of the graph (the package's own face aside: it loads
        # the layers above it on purpose, ``warpose.infer`` and friends)
        lazy = module in self.faces and module != self.package
        inner_ids = {id(s) for fn, s in inner if not (lazy and fn == "__getattr__")}
        for node in ast.walk(tree):
            if isinstance(node, (ast.Import, ast.ImportFrom)) and id(node) not in inner_ids:
                top.update(m for m in self._resolve(module, node) if m != module)
        dynamic, unknown = self._dynamic(module, tree)
        top.update(m for m in dynamic if m != module)
        return top, inner, unknown

    # ------------------------------------------------------------------ the rules

    def unnamed(self) -> list[str]:
        """Modules the table of modules does not name, and names of the table that are no module."""
        return ([f"{m} is in no layer (give it a row of the table of modules)" for m in sorted(self.modules)
                 if self.layer(m) is None]
                + [f"the table of modules names {m}, which does not exist" for m in sorted(self.entries)
                   if m not in self.modules])

    def computed_imports(self) -> list[str]:
        return [u for imp in self.imports.values() for u in imp[2]]

    def imports_in_functions(self) -> list[str]:
        """Imports inside functions that are not heavy optional packages (the lazy face aside)."""
        bad = []
        for m in sorted(self.modules):
            for fn, node in self.imports[m][1]:
                if m in self.faces and fn == "__getattr__":
                    continue  # a lazy face (PEP 562)
                names = [a.name for a in node.names] if isinstance(node, ast.Import) else [node.module or ""]
                own = node.level > 0 if isinstance(node, ast.ImportFrom) else False
                for n in names:
                    top = n.split(".")[0]
                    if own or top == self.package or not (top in self.heavy or n.startswith(LAZY_OK_PREFIXES)):
                        bad.append(f"{m}: {fn}() imports {'.' * getattr(node, 'level', 0)}{n}")
        return bad

    def upward(self) -> list[str]:
        """Imports of a layer its module's layer may not import."""
        return [f"{m} ({self.layer(m)}) imports {d} ({self.layer(d)})" for m, deps in sorted(self.graph.items())
                for d in sorted(deps) if self.layer(d) not in self.may_import.get(self.layer(m), ())]

    def cycle(self) -> list[str]:
        """An import cycle (one, the first found), or none."""
        state: dict[str, int] = {}
        stack: list[str] = []

        def visit(m):
            state[m] = 1
            stack.append(m)
            for d in sorted(self.graph.get(m, ())):
                if state.get(d) == 1:
                    return stack[stack.index(d):] + [d]
                if d not in state:
                    found = visit(d)
                    if found:
                        return found
            stack.pop()
            state[m] = 2
            return None

        for m in sorted(self.graph):
            if m not in state:
                found = visit(m)
                if found:
                    return ["import cycle: " + " -> ".join(found)]
        return []

    def door(self) -> list[str]:
        """Modules outside the search layer and api that import the search's runner, but for the
        doc's table of exceptions; and rows of that table that no longer do."""
        listed = {_module_name(_names(r[0])[0], self.package)
                  for r in doc_table(self.doc, "runs the search from above api", required=False)}
        users = {m: sorted(d for d in deps if d in self.runner) for m, deps in self.graph.items()
                 if self.layer(m) not in DOOR}
        users = {m: d for m, d in users.items() if d}
        return ([f"{m} ({self.layer(m)}) imports the search's runner ({', '.join(d)}): run it through api"
                 for m, d in sorted(users.items()) if m not in listed]
                + [f"the table of exceptions names {m}, which no longer imports the search's runner"
                   for m in sorted(listed) if m not in users])

    def long_modules(self) -> dict[str, int]:
        return {m: n for m, p in self.modules.items() if (n := len(p.read_text().splitlines())) > LINE_BOUND}

    def oversized(self) -> list[str]:
        """Modules over :data:`LINE_BOUND` lines whose docstring does not say why they are one
        thing, and which the doc's table of oversized modules does not name; and rows of that
        table that are no longer over the bound (or now say why)."""
        listed = {_module_name(_names(r[0])[0], self.package)
                  for r in doc_table(self.doc, "oversized module", required=False)}
        long = self.long_modules()
        cohesive = {m for m in long if COHESIVE.search(
            " ".join((ast.get_docstring(ast.parse(self.modules[m].read_text())) or "").lower().split()))}
        return ([f"{m} has {long[m]} lines (over {LINE_BOUND}) and its docstring does not say why it is one "
                 "thing (\"one cohesive thing: ...\"): split it, say why, or list it in the oversized table"
                 for m in sorted(long) if m not in cohesive and m not in listed]
                + [f"the oversized table lists {m}, which is no longer over the bound or says why it is one thing"
                   for m in sorted(listed) if m not in long or m in cohesive])

    def problems(self) -> dict[str, list[str]]:
        """Every rule's problems (an empty list: the rule holds)."""
        return {"table": list(self.table_problems), "unnamed": self.unnamed(), "computed": self.computed_imports(),
                "in functions": self.imports_in_functions(), "upward": self.upward(), "cycle": self.cycle(),
                "door": self.door(), "oversized": self.oversized()}


HOUSE = House(ROOT, DOC.read_text())
MODULES = HOUSE.modules


def _ok(problems: list[str], what: str):
    assert not problems, f"{DOC.name}: {what}:\n" + "\n".join(problems)


# --------------------------------------------------------------------------- the house as it is


def test_the_layers_table_points_down():
    """The layers are listed from the bottom up and each may import only itself and layers below."""
    assert HOUSE.order[:5] == ["core", "kernels", "runtime", "search", "api"] and HOUSE.order[-1] == "cli"
    _ok(HOUSE.table_problems, "the layers table")


def test_every_module_is_named_by_the_docs_table_of_modules():
    """A module the table of docs/architecture.md does not name is an error (no catch-all, inside
    a package too), and every name of the table is a module."""
    assert "warpose.jobs" in MODULES and "warpose.kernels.fitness" in MODULES and "warpose.cli" in MODULES
    assert HOUSE.layer("warpose.models.render") == "runtime" and HOUSE.layer("warpose.models.urdf") == "core"
    assert HOUSE.layer("warpose.jobs.no_such_module") is None and HOUSE.layer("warpose.trackx") is None
    _ok(HOUSE.unnamed(), "modules and the table of modules")


def test_importlib_edges_are_imports():
    """``importlib.import_module`` calls are edges (kernel_cache compiles the search's step
    module through one); a call whose module cannot be told is an error."""
    assert "warpose.search.step" in HOUSE.graph["warpose.kernel_cache"]
    _ok(HOUSE.computed_imports(), "importlib calls with computed names (name the function in DYNAMIC_IMPORTERS, "
        "its modules as strings)")


def test_warposes_own_modules_are_imported_at_module_top():
    """Inside a function only heavy optional packages are imported, never a module of warpose."""
    _ok(HOUSE.imports_in_functions(), "imports inside functions")


def test_imports_point_down_the_layers():
    _ok(HOUSE.upward(), "imports against the layers")


def test_the_import_graph_has_no_cycle():
    _ok(HOUSE.cycle(), "the import graph")


def test_a_search_is_run_only_through_api():
    """Above the search, only api (the one door) imports the search's runner, but for the
    modules of the doc's table of exceptions, each of which still does."""
    assert {"warpose.search", "warpose.search.run", "warpose.search.step"} <= HOUSE.runner
    assert "warpose.search.config" not in HOUSE.runner  # the search's settings are named by every layer
    _ok(HOUSE.door(), "the search's runner")


def test_no_module_passes_about_500_lines_unless_it_says_why():
    """Over :data:`LINE_BOUND` lines a module's docstring says why it is one thing, or the doc's
    table of oversized modules names it; a module of that table is still over."""
    _ok(HOUSE.oversized(), "long modules")


@pytest.mark.parametrize("module", sorted(m for m in MODULES if m not in ("warpose.blender_addon", "warpose.__main__")))
def test_every_module_imports(module):
    importlib.import_module(module)


def test_the_modules_below_warp_run_without_it():
    free = sorted(m for m in MODULES if HOUSE.layer(m) in WARP_FREE_LAYERS
                  and m not in ("warpose.blender_addon",)) + list(WARP_FREE_MORE)
    assert "warpose.io.clouds" in free and "warpose.view" in free and "warpose.search.step" not in free
    code = ("import sys; import " + ", ".join(free) + "\nfrom warpose.search import SearchConfig, VARIANTS\n"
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
    pkg = ROOT / "warpose"
    assert (pkg / "kernels").is_symlink() and (pkg / "kernels").resolve() == (ROOT / "kernels").resolve()


def test_every_kernel_module_declares_all():
    for m, p in MODULES.items():
        if not m.startswith("warpose.kernels.") or p.name == "__init__.py":
            continue
        mod = importlib.import_module(m)
        assert isinstance(getattr(mod, "__all__", None), (list, tuple)) and mod.__all__, f"{m} has no __all__"
        missing = [n for n in mod.__all__ if not hasattr(mod, n)]
        assert not missing, f"{m}.__all__ names what it lacks: {missing}"


# --------------------------------------------------------------------------- the checker refuses


_TOY_DOC = """\
| layer | may import |
|---|---|
| core | core |
| search | core, search |
| api | core, search, api |
| jobs | all |

| module | layer | owns |
|---|---|---|
| `__init__` | core | the face |
| low | core | the bottom |
| `search/__init__` | search | the runner |
| `search/config` | search | settings |
| api | api | the door |
| jobs | jobs | many inputs |
{more}
Heavy optional packages (numpy) are imported in functions.
The search's runner (`search/__init__`) is imported by the search layer and api only.
{tables}
"""


def _toy(tmp_path: Path, files: dict, *, more: str = "", tables: str = "") -> House:
    """A made-up package ``warpose`` of ``files`` (name -> source) under ``tmp_path``, and its doc."""
    base = {"__init__.py": '"""The face."""\n', "low.py": '"""The bottom."""\n',
            "search/__init__.py": "from .config import X\n", "search/config.py": "X = 1\n",
            "api.py": "from .search import X\n", "jobs.py": "from .api import X\nfrom .search.config import X\n"}
    for name, src in {**base, **files}.items():
        p = tmp_path / "warpose" / name
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_text(src)
    return House(tmp_path, _TOY_DOC.format(more=more, tables=tables))


def test_the_checker_passes_a_clean_toy_house(tmp_path):
    """The made-up house the tests below break holds every rule as it is (so what they see is
    what they broke)."""
    house = _toy(tmp_path, {})
    assert house.graph["warpose.jobs"] == {"warpose.api", "warpose.search.config"}
    assert all(not v for v in house.problems().values()), house.problems()


def test_the_checker_refuses_a_module_in_no_layer(tmp_path):
    """A new module, top-level or inside a listed package, is an error until the table names it;
    a row for a module that does not exist is one too."""
    house = _toy(tmp_path, {"stray.py": "X = 1\n", "search/extra.py": "X = 2\n"},
                 more="| gone | core | nothing |\n| low | core | twice |\n| `api/x` | attic | |")
    assert house.table_problems == ["low has two rows of the table of modules", "`api/x`: no layer 'attic' in the "
                                    "layers table", "`api/x`: the table of modules does not say what it owns"]
    assert house.unnamed() == ["warpose.search.extra is in no layer (give it a row of the table of modules)",
                               "warpose.stray is in no layer (give it a row of the table of modules)",
                               "the table of modules names warpose.api.x, which does not exist",
                               "the table of modules names warpose.gone, which does not exist"]


def test_the_checker_sees_an_upward_import_through_importlib(tmp_path):
    """A core module reaching jobs through ``importlib.import_module`` (absolute or relative) is an
    upward edge, and a computed name outside :data:`DYNAMIC_IMPORTERS` cannot be told."""
    src = ('"""The bottom."""\nimport importlib\n\nJOBS = importlib.import_module("warpose.jobs")\n\n\n'
           "def f(name):\n    importlib.import_module('.api', __package__)\n    return importlib.import_module(name)\n")
    house = _toy(tmp_path, {"low.py": src})
    assert house.graph["warpose.low"] == {"warpose.jobs", "warpose.api"}
    assert house.upward() == ["warpose.low (core) imports warpose.api (api)",
                              "warpose.low (core) imports warpose.jobs (jobs)"]
    assert house.computed_imports() == ["warpose.low: f() line 9 imports a computed name"]
    assert house.cycle() == []  # low -> api -> search, low -> jobs -> api: no way back to low


def test_the_checker_refuses_imports_of_the_package_inside_functions(tmp_path):
    house = _toy(tmp_path, {"jobs.py": "from .search.config import X\n\n\ndef f():\n    from .api import X\n"
                            "    import numpy\n    import json\n    return X\n"})
    assert house.imports_in_functions() == ["warpose.jobs: f() imports .api", "warpose.jobs: f() imports json"]


def test_the_checker_refuses_a_cycle_and_a_layer_table_pointing_up(tmp_path):
    house = _toy(tmp_path, {"search/config.py": "from . import X\n"})  # config -> search -> config
    assert house.cycle() == ["import cycle: warpose.search -> warpose.search.config -> warpose.search"]
    bad = House(tmp_path, _TOY_DOC.replace("| core | core |", "| core | core, api |").format(more="", tables=""))
    assert bad.table_problems == ["layer core may import api, which is not a layer below it"]


def test_the_checker_keeps_the_runner_behind_api(tmp_path):
    """Above api, importing the search's runner is an error unless the table of exceptions names
    the module; a row of that table for a module that no longer does is an error too."""
    files = {"jobs.py": "from .search import X\n"}
    assert _toy(tmp_path, files).door() == [
        "warpose.jobs (jobs) imports the search's runner (warpose.search): run it through api"]
    table = "| runs the search from above api | why |\n|---|---|\n| jobs | a reason |\n"
    assert _toy(tmp_path, files, tables=table).door() == []
    assert _toy(tmp_path, {"jobs.py": "from .api import X\n"}, tables=table).door() == [
        "the table of exceptions names warpose.jobs, which no longer imports the search's runner"]


def test_the_checker_refuses_an_overlong_module_without_the_reason(tmp_path):
    """Over the bound, a module needs "one cohesive thing: <what it holds>" in its docstring (the
    bare words are not a reason) or a row of the oversized table; a row for a module back under
    the bound is an error."""
    body = "X = 1\n" * (LINE_BOUND + 1)  # over the bound by one line, with or without a docstring
    files = {"big.py": '"""Many things."""\n' + body,
             "bare.py": '"""One cohesive thing."""\n' + body,
             "said.py": '"""One cohesive thing, and so one file: the tree, its mapping and the inverse."""\n' + body,
             "listed.py": body}
    more = "| big | core | x |\n| bare | core | x |\n| said | core | x |\n| listed | core | x |\n| low2 | core | x |"
    table = "| oversized module | why |\n|---|---|\n| listed | to be split |\n| low2 | once long |\n"
    house = _toy(tmp_path, {**files, "low2.py": "X = 1\n"}, more=more, tables=table)
    assert set(house.long_modules()) == {"warpose.big", "warpose.bare", "warpose.said", "warpose.listed"}
    problems = house.oversized()
    assert [p.split(" has ")[0] for p in problems[:2]] == ["warpose.bare", "warpose.big"], problems
    assert problems[2:] == ["the oversized table lists warpose.low2, which is no longer over the bound or says "
                            "why it is one thing"]


def test_the_checker_counts_a_listed_lazy_face_s_imports_as_edges(tmp_path):
    """A package ``__getattr__`` that imports a module of its own (PEP 562) is allowed where the
    doc lists the package as a lazy face, and its import is an edge of the graph; unlisted, it
    is an import inside a function."""
    face = ('from .config import X\n\n\ndef __getattr__(name):\n    from . import run\n\n'
            '    return getattr(run, name)\n')
    files = {"search/__init__.py": face, "search/run.py": "from .config import X\n"}
    row = "| `search/run` | search | the loop |"
    listed = _toy(tmp_path / "a", files, more=row, tables="Lazy faces (`search/__init__`) load modules on use.")
    assert listed.graph["warpose.search"] == {"warpose.search.config", "warpose.search.run"}
    assert all(not v for v in listed.problems().values()), listed.problems()
    unlisted = _toy(tmp_path / "b", files, more=row)
    assert unlisted.imports_in_functions() == ["warpose.search: __getattr__() imports ."]
